"""Step-stage cost against scene size: planning on synthetic office floors (no simulator).

    python benchmarks/bench_scaling.py [--repeats 3] [--goals 30] [--threads 1] [--steps 10] [--out DIR]
                                       [--no-planning] [--no-stages]

Generates explored office floors (a map state of known-free, occupied and a few unknown cells: rows
of offices off corridors, doors, furniture) from 12 x 12 m up to 60 x 60 m at 0.1 m cells, including
the 25 x 57.5 m (250 x 575 cells) floor of the issue's hospital mesh, and times the task's planning
call per step (``plan_moves`` with the task's inflation and 20 m path limit) on goals drawn like the
task's actions (within the 6.4 m translation range of the agent). Two columns, interleaved goal by
goal so a busy machine slows both alike:

* bounded: ``plan_moves`` (search stops at the path limit, descent on the goal's box);
* whole field: the same plan from the whole geodesic field (``geodesic_distance`` +
  ``shortest_path``), which is what ``plan_moves`` computed before the search was bounded.

Both must give the same reasons and paths; the script checks it. Times are process CPU ms (median
and 90th percentile), one torch thread.

A second table (``--no-ops`` skips it) times the map-wide ops of a keyframe before and after they were made
cheap, interleaved call by call and checked equal: the map codes (``OccupancyGrid.state``), the tolerant
layout matching (``near_cells``) and the egocentric crop with its frontier rule (both variants).

The stage table (``--no-stages`` skips it; ``--no-planning`` skips the first table) times every stage of the task's step
against scene size, on the real env (CPU backend, 4 x 256^2 depth): the seven procedural programs
(``procthor-<program>:test:1``) and a large office floor the script writes as a mesh (about 60 x 60 m, six
bands of offices off corridors, loaded through the normal scene spec path). Per scene, median process-CPU ms
over ``--steps`` random goal_se2 steps of

* render only: the four depth captures (``gleam_ms.tasks.depth_rig.capture_depth``);
* map update: ``OccupancyGrid.integrate_depth`` of those images and the map codes (``state()``);
* 2D coverage: tolerant layout matching and the coverage ratio;
* 3D coverage: strided back-projection and ``SurfaceCoverage3D.update`` / ``coverage()``, replayed from the
  state before the step (its cost depends on how many voxels are new) and checked to reach the step's state;
* ego + frontiers: ``egocentric_map`` (frontier rule and the rotated 128^2 crop);
* planning: ``plan_moves`` to the step's goal, with the task's inflation and path limit;
* full step: ``env.step`` (which runs all of the above once, plus the flight and the observation).

It writes ``scaling.md`` (the table, the load average and the growth per stage) and ``scaling.png`` (ms per
stage against map cells and against mesh faces) into ``--out``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gleam_ms.tasks import depth_rig

from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.ops.navigation import plan_moves, traversable_cells
from gleam_ms.ops.planning import geodesic_distance, shortest_path

CELL_M = 0.1
INFLATE = 2  # ceil((drone radius 0.1 + margin 0.1) / 0.1)
MAX_PATH_CELLS = 200.0  # 20 m
TRANSLATION_CELLS = 64  # 6.4 m


def office_floor(h: int, w: int, seed: int = 0) -> np.ndarray:
    """(h, w) uint8 map codes of an explored office floor: corridors every ~9 m, offices 3-5 m wide."""
    rng = np.random.default_rng(seed)
    state = np.full((h, w), OCCUPIED, np.uint8)
    state[1:-1, 1:-1] = FREE
    for top in range(1, h - 1, 90):  # a band of offices, a 2 m corridor, offices
        corridor = min(top + 40, h - 22)
        if corridor < top + 2:
            break
        state[corridor - 1, :] = state[corridor + 20, :] = OCCUPIED
        if top > 1:
            state[top - 1, :] = OCCUPIED
        for row0, row1 in ((top, corridor - 1), (corridor + 21, min(top + 89, h - 1))):
            if row1 - row0 < 12:
                continue
            j = 1 + int(rng.integers(0, 20))
            while j < w - 30:
                state[row0:row1, j] = OCCUPIED  # office partition
                door = int(rng.integers(j + 3, j + 20))
                doorway_row = corridor - 1 if row1 == corridor - 1 else corridor + 20
                state[doorway_row, door : door + 9] = FREE
                j += int(rng.integers(30, 50))
        state[corridor : corridor + 20, :: 150] = FREE  # corridors run through
    for _ in range(h * w // 400):  # furniture
        i, j = int(rng.integers(2, h - 6)), int(rng.integers(2, w - 6))
        state[i : i + int(rng.integers(2, 6)), j : j + int(rng.integers(2, 6))] = OCCUPIED
    for _ in range(h * w // 2000):  # corners the cameras missed
        i, j = int(rng.integers(0, h - 8)), int(rng.integers(0, w - 8))
        state[i : i + int(rng.integers(2, 8)), j : j + int(rng.integers(2, 8))] = UNKNOWN
    return state


def whole_field_plan(state, start, goal):
    """The plan from the whole distance field: (reason, lengths, paths)."""
    traversable = traversable_cells(state, start, INFLATE)
    field = geodesic_distance(traversable, start)
    env = torch.arange(state.shape[0])
    distance = field[env, goal[:, 0], goal[:, 1]]
    reason = torch.zeros_like(goal[:, 0])
    reason = torch.where(state[env, goal[:, 0], goal[:, 1]] == OCCUPIED, 2, reason)
    reason = torch.where((reason == 0) & torch.isinf(distance), 3, reason)
    reason = torch.where((reason == 0) & (distance > MAX_PATH_CELLS), 4, reason)
    paths, lengths, _ = shortest_path(traversable, start, goal, distance=field)
    return reason, lengths, paths


def case(h: int, w: int, goals: int, seed: int):
    state = torch.tensor(office_floor(h, w, seed))[None]
    rng = np.random.default_rng(seed)
    open_cells = np.argwhere(traversable_cells(state, torch.zeros(1, 2, dtype=torch.long), INFLATE)[0].numpy()[1:])
    open_cells[:, 0] += 1
    pairs = []
    for _ in range(goals):
        start = open_cells[rng.integers(len(open_cells))]
        goal = start + rng.integers(-TRANSLATION_CELLS, TRANSLATION_CELLS + 1, 2)
        goal = np.clip(goal, 0, [h - 1, w - 1])
        pairs.append((torch.tensor(start[None]), torch.tensor(goal[None])))
    return state, pairs


def planning_table(args) -> None:
    """The planning table (bounded vs whole field) on synthetic office floors of growing size."""
    sizes = [(120, 120), (250, 250), (250, 575), (400, 400), (600, 600)]
    print(f"planning per step vs map size: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}, torch threads {torch.get_num_threads()}, {args.goals} goals x "
          f"{args.repeats}, inflation {INFLATE} cells, limit {MAX_PATH_CELLS:.0f} cells; process CPU ms")
    print(f"{'map cells':>14}{'floor (m)':>14}{'bounded med':>13}{'p90':>8}{'whole med':>11}{'p90':>8}"
          f"{'speed-up':>10}  reasons (ok/outside/obstacle/unreachable/too long)")
    for h, w in sizes:
        state, pairs = case(h, w, args.goals, seed=h + w)
        bounded, whole = [], []
        counts = np.zeros(5, int)
        for repeat in range(args.repeats):
            for start, goal in pairs:
                t = time.process_time()
                plan = plan_moves(state, start, goal, inflate_cells=INFLATE, max_path_cells=MAX_PATH_CELLS)
                bounded.append(time.process_time() - t)
                t = time.process_time()
                reason, lengths, paths = whole_field_plan(state, start, goal)
                whole.append(time.process_time() - t)
                if repeat == 0:
                    n = int(lengths[0]) if int(reason[0]) == 0 else 0
                    same = torch.equal(plan.reason, reason) and int(plan.lengths[0]) == n
                    if not (same and torch.equal(plan.paths[0, :n], paths[0, :n])):
                        raise SystemExit(f"bounded and whole-field plans differ on {h}x{w}, start {start.tolist()}")
                    counts[int(reason[0])] += 1
        b_med, w_med = 1000 * statistics.median(bounded), 1000 * statistics.median(whole)
        b_p90, w_p90 = 1000 * float(np.percentile(bounded, 90)), 1000 * float(np.percentile(whole, 90))
        print(f"{f'{h} x {w}':>14}{f'{h * CELL_M:.0f} x {w * CELL_M:.1f}':>14}{b_med:>13.1f}{b_p90:>8.1f}"
              f"{w_med:>11.1f}{w_p90:>8.1f}{w_med / b_med:>9.1f}x  {'/'.join(map(str, counts))}")



# ---------------------------------------------------------------------------------------------- map-wide ops
def _old_state(log_odds, free_threshold, occupied_threshold):
    """``OccupancyGrid.state`` as it was: masked writes."""
    codes = torch.full_like(log_odds, UNKNOWN, dtype=torch.uint8)
    codes[log_odds < free_threshold] = FREE
    codes[log_odds > occupied_threshold] = OCCUPIED
    return codes


def _old_near_cells(mask, radius):
    """``near_cells`` as it was: a float max-pool."""
    size = 2 * radius + 1
    return torch.nn.functional.max_pool2d(mask[:, None].float(), size, stride=1, padding=radius)[:, 0] > 0


def _old_ego(state, origin_xy, agent_xy, agent_yaw, variant):
    """``egocentric_map`` as it was: the frontier rule on the whole map, then the crop."""
    from gleam_ms.core.constants import FRONTIER
    from gleam_ms.ops.egocentric import ego_cell_to_world
    from gleam_ms.ops.frontier import frontier_mask

    B, H, W = state.shape
    codes = torch.where(frontier_mask(state, variant), FRONTIER, state).to(torch.uint8)
    steps = torch.arange(128, dtype=torch.float32)
    r, c = torch.meshgrid(steps, steps, indexing="ij")
    world = ego_cell_to_world(r.expand(B, 128, 128), c.expand(B, 128, 128), agent_xy, agent_yaw, 128, CELL_M)
    cell = torch.floor((world - origin_xy.view(B, 1, 1, 2)) / CELL_M).long()
    i, j = cell[..., 0], cell[..., 1]
    inside = (i >= 0) & (i < H) & (j >= 0) & (j < W)
    flat = (i.clamp(0, H - 1) * W + j.clamp(0, W - 1)).view(B, -1)
    sampled = torch.gather(codes.view(B, H * W), 1, flat).view(B, 128, 128)
    return torch.where(inside, sampled, torch.full_like(sampled, UNKNOWN))


def map_ops_table(args) -> None:
    """Map-wide per-keyframe ops before / after, interleaved call by call, results checked equal."""
    from gleam_ms.ops.egocentric import egocentric_map
    from gleam_ms.ops.mapping import OccupancyGrid
    from gleam_ms.ops.metrics import near_cells

    print(f"\nmap-wide ops per keyframe, old / new (checked equal), load average {os.getloadavg()[0]:.1f}, "
          f"process CPU ms, median of {args.ops_repeats}")
    print(f"{'map cells':>14}{'state()':>16}{'near_cells r=1':>18}{'ego yamauchi':>16}{'ego gleam_ref':>16}")
    for h, w in [(150, 150), (250, 575), (600, 600)]:
        state = torch.tensor(office_floor(h, w, seed=h + w))[None]
        grid = OccupancyGrid(1, (h, w))
        grid.log_odds.copy_(torch.where(state == FREE, -1.0, torch.where(state == OCCUPIED, 1.0, 0.0)))
        occupied = state == OCCUPIED
        origin, yaw = torch.zeros(1, 2), torch.tensor([0.4])
        agent = torch.tensor([[h * CELL_M / 2, w * CELL_M / 3]])
        pairs = {
            "state": (lambda: _old_state(grid.log_odds, grid.free_threshold, grid.occupied_threshold), grid.state),
            "near": (lambda: _old_near_cells(occupied, 1), lambda: near_cells(occupied, 1)),
        }
        for variant in ("yamauchi", "gleam_reference"):
            pairs[variant] = (lambda v=variant: _old_ego(state, origin, agent, yaw, v),
                              lambda v=variant: egocentric_map(state, origin, CELL_M, agent, yaw, size=128,
                                                               ego_cell_size_m=CELL_M, frontier_variant=v))
        cols = []
        for name, (old, new) in pairs.items():
            if not torch.equal(old(), new()):
                raise SystemExit(f"{name}: old and new differ on {h} x {w}")
            t_old, t_new = [], []
            for _ in range(args.ops_repeats):
                for fn, store in ((old, t_old), (new, t_new)):
                    t = time.process_time()
                    fn()
                    store.append(time.process_time() - t)
            cols.append(f"{1000 * statistics.median(t_old):.2f} / {1000 * statistics.median(t_new):.2f}")
        print(f"{f'{h} x {w}':>14}" + "".join(f"{c:>16}" if k != 1 else f"{c:>18}" for k, c in enumerate(cols)))


# ---------------------------------------------------------------------------------------------- env stages
STAGES = ("render only", "map update", "2D coverage", "3D coverage", "ego + frontiers", "planning", "full step")


def _box(lo, hi):
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    return mesh


def large_office_floor(size_m: float = 60.0, seed: int = 0):
    """A closed ``size_m`` x ``size_m`` office floor (trimesh, Z up, metres, floor at 0, ceiling at 3 m).

    Six 10 m bands, each: a row of offices (4.2 m deep, 3-5 m wide, 1 m doors), a 2 m corridor, a second
    row of offices; a 2.4 m spine corridor across all bands joins the corridors; a cabinet at flight
    height in every second office. Coordinates sit off the 0.1 m grid, as real exports do.
    """
    import trimesh

    rng = np.random.default_rng(seed)
    half, h, t = size_m / 2, 3.0, 0.15
    x0, x1 = -half + 0.013, half + 0.013
    parts = [_box((x0, x0, -0.1), (x1, x1, 0.0)), _box((x0, x0, h), (x1, x1, h + 0.1))]
    parts += [_box((x0, x0, 0), (x1, x0 + t, h)), _box((x0, x1 - t, 0), (x1, x1, h)),
              _box((x0, x0, 0), (x0 + t, x1, h)), _box((x1 - t, x0, 0), (x1, x1, h))]
    spine = (-1.2 + 0.037, 1.2 + 0.037)
    bands = int(size_m // 10)
    for k in range(bands):
        y = x0 + 10.0 * k
        if k:
            parts.append(_box((x0, y - t / 2, 0), (x1, y + t / 2, h)))  # wall between bands
        c0, c1 = y + 4.0, y + 6.0  # the band's corridor
        for wall_y, rows in ((c0, (y, c0)), (c1, (c1, y + 10.0))):
            for side in ((x0 + t, spine[0]), (spine[1], x1 - t)):
                xa = side[0]
                while xa < side[1] - 1.0:
                    xb = min(xa + float(rng.uniform(3.0, 5.0)), side[1])
                    door = xa + float(rng.uniform(0.4, max(0.5, xb - xa - 1.4)))
                    parts.append(_box((xa, wall_y - t / 2, 0), (door, wall_y + t / 2, h)))  # corridor wall
                    if xb - (door + 1.0) > 0.05:  # ... and its part beyond the 1 m door
                        parts.append(_box((door + 1.0, wall_y - t / 2, 0), (xb, wall_y + t / 2, h)))
                    if xb < side[1] - 0.01:
                        parts.append(_box((xb - t / 2, rows[0], 0), (xb + t / 2, rows[1], h)))  # partition
                    if xb - xa > 2.0 and rng.random() < 0.5:
                        cx = xa + 0.3 + float(rng.uniform(0, max(0.1, xb - xa - 1.6)))
                        cy = rows[0] + 0.4 if wall_y == c1 else rows[1] - 0.9
                        parts.append(_box((cx, cy, 0), (cx + 1.0, cy + 0.5, 2.0)))  # cabinet
                    xa = xb
    return trimesh.util.concatenate(parts)


def _scene_faces(scene) -> int:
    """Triangles the renderer draws for a loaded scene (12 per box, plus the mesh files)."""
    import trimesh

    geometry = scene.geometry
    faces = 12 * len(geometry.boxes)
    for path in (geometry.mesh_path, geometry.ceiling_mesh_path):
        if path:
            faces += len(trimesh.load(path, force="mesh", process=False).faces)
    return faces


def time_stages(spec, label: str, steps: int, seed: int) -> dict:
    """Median CPU ms per stage of the task's step on scene ``spec`` (one env, CPU backend)."""
    import gymnasium as gym

    import gleam_ms
    from gleam_ms.core.constants import OCCUPIED as OCC
    from gleam_ms.ops.depth import depth_to_points
    from gleam_ms.ops.egocentric import egocentric_map
    from gleam_ms.ops.metrics import layout_coverage, near_cells
    from gleam_ms.ops.navigation import decode_goal_se2, planner_options

    env = gym.make(gleam_ms.ENV_ID, scenes=spec, render_backend="cpu", max_episode_steps=10_000)
    base, cfg = env.unwrapped, env.unwrapped.cfg
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    times = {k: [] for k in STAGES}
    clock = time.process_time

    def timed(key, fn):
        t = clock()
        out = fn()
        times[key].append(clock() - t)
        return out

    for _ in range(steps + 1):  # the first step is warm-up
        action = rng.uniform(-0.5, 0.5, size=(1, 3)).astype(np.float32)
        coverage = base.surface_coverage  # the 3D stage replays the step's own keyframe on the state before it
        before = (coverage.hit.clone(), coverage._seen_surface.clone())
        _, _, term, trunc, _ = timed("full step", lambda: env.step(action))
        after = (coverage.hit.clone(), coverage._seen_surface.clone())
        data = timed("render only", lambda: depth_rig.capture_depth(base, base.CAMERA_NAMES))
        depth_m = torch.stack([data[n]["depth"][..., 0] for n in base.CAMERA_NAMES], 1).float() / 1000.0
        params = [base._sensors[n].get_params() for n in base.CAMERA_NAMES]
        intrinsic = torch.stack([p["intrinsic_cv"] for p in params], 1)
        cam2world = torch.stack([p["cam2world_gl"] for p in params], 1)
        every = torch.ones(base.num_envs, dtype=torch.bool)

        def map_update():  # re-fuses the same keyframe: the same work as the step's own update
            base.explorer.mapper.grid.integrate_depth(depth_m, intrinsic, cam2world, base.agent_xy, cfg.flight_height_m,
                                     band_m=cfg.map_height_band_m, env_mask=every, far_m=cfg.camera_far_m)
            return base.explorer.mapper.grid.state()

        state = timed("map update", map_update)
        timed("2D coverage", lambda: layout_coverage(
            near_cells(state == OCC, cfg.coverage_tolerance_cells) & base.gt.layout, base.gt.layout))

        def coverage_3d():
            points, valid = depth_to_points(depth_m, intrinsic, cam2world, far_m=cfg.camera_far_m,
                                            stride=cfg.coverage_3d_pixel_stride)
            coverage.update(points, valid, env_mask=every)
            return coverage.coverage()

        # Its cost depends on how many voxels are new, so it runs from the state before the step (the same
        # keyframe fused again would find nothing new) and must reach the step's own state.
        coverage.hit.copy_(before[0])
        coverage._seen_surface.copy_(before[1])
        timed("3D coverage", coverage_3d)
        if not (torch.equal(coverage.hit, after[0]) and torch.equal(coverage._seen_surface, after[1])):
            raise RuntimeError("the replayed 3D coverage update differs from the step's own")
        timed("ego + frontiers", lambda: egocentric_map(
            state, base.gt.origin_xy, cfg.map_cell_size_m, base.agent_xy, base.agent_yaw, size=cfg.ego_map_size,
            ego_cell_size_m=cfg.ego_cell_size_m, frontier_variant=cfg.frontier_variant))
        next_action = torch.as_tensor(rng.uniform(-0.5, 0.5, size=(1, 3)).astype(np.float32))
        goal_xy, _ = decode_goal_se2(next_action, base.agent_xy, base.agent_yaw, cfg.translation_range_m,
                                     cfg.rotation_range_rad)
        timed("planning", lambda: plan_moves(  # the task's own rule (its second search and unseen-space rule too)
            base.map_state(), base.agent_cells(), base.explorer.frame.cell_of(goal_xy, clip=False), **planner_options(cfg)))
        if bool((term | trunc).any()):
            env.reset()
    h, w = base.gt.shape
    row = dict(scene=label, h=int(h), w=int(w), faces=_scene_faces(base._scene(base.scene_idxs[0])))
    row.update({k: 1000.0 * statistics.median(v[1:]) for k, v in times.items()})
    env.close()
    return row


def _growth(rows, key, x) -> str:
    """Log-log slope of a stage's time against ``x`` (cells or faces), from a least-squares fit."""
    xs = np.log([r[x] for r in rows])
    ys = np.log([max(r[key], 1e-3) for r in rows])
    if np.ptp(xs) < 1e-9:
        return "n/a"
    return f"{np.polyfit(xs, ys, 1)[0]:.2f}"


def write_report(rows, out: Path, header: str) -> None:
    """``scaling.md`` (table + growth) and ``scaling.png`` into ``out`` (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gleam_ms.core.atomic import atomic_path

    out.mkdir(parents=True, exist_ok=True)
    for r in rows:
        r["cells"] = r["h"] * r["w"]
    lines = [header, "",
             "| scene | map cells | mesh faces | " + " | ".join(STAGES) + " | full / render |",
             "|---" * (len(STAGES) + 4) + "|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['h']} x {r['w']} | {r['faces']} | "
                     + " | ".join(f"{r[k]:.1f}" for k in STAGES) + f" | {r['full step'] / r['render only']:.2f} |")
    lines += ["", "Growth (log-log slope of CPU ms against map cells / against mesh faces; 1 = linear, 0 = flat):",
              "", "| stage | vs map cells | vs mesh faces |", "|---|---|---|"]
    lines += [f"| {k} | {_growth(rows, k, 'cells')} | {_growth(rows, k, 'faces')} |" for k in STAGES]
    with atomic_path(out / "scaling.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, x, name in ((axes[0], "cells", "map cells (H x W)"), (axes[1], "faces", "mesh faces")):
        order = sorted(rows, key=lambda r: r[x])
        for k in STAGES:
            ax.plot([r[x] for r in order], [r[k] for r in order], "o-", label=k, lw=2 if k == "full step" else 1)
        ax.set_xscale("log")
        ax.set_xlabel(name)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("CPU ms per step (median)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(STAGES), fontsize=9, frameon=False)
    fig.suptitle("GLEAM-Explore-v0 step stages vs scene size (one env, CPU, 4 x 256^2 depth)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    with atomic_path(out / "scaling.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def stages_table(args) -> None:
    from gleam_ms.scene_builders.room_programs import PROGRAMS

    specs = [(f"procthor-{p}:test:1", f"procthor-{p} test") for p in PROGRAMS]
    folder = Path(tempfile.mkdtemp(prefix="gleam_large_floor_"))
    path = folder / "large_office_floor_60m.ply"
    large_office_floor().export(path)
    specs.append((str(path), "large office floor 60 x 60 m"))
    if args.scenes:
        specs = [s for s in specs if any(k in s[1] for k in args.scenes.split(","))]
    rows = []
    loads = [os.getloadavg()[0]]
    for spec, label in specs:
        rows.append(time_stages(spec, label, args.steps, args.seed))
        loads.append(os.getloadavg()[0])
        r = rows[-1]
        print(f"{label:<32}{r['h']:>5} x {r['w']:<5}{r['faces']:>8}  " + " ".join(f"{r[k]:>7.1f}" for k in STAGES),
              flush=True)
    header = (f"Step stages vs scene size: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
              f"torch threads {torch.get_num_threads()}, {args.steps} steps per scene, process CPU ms (median); "
              f"load average {min(loads):.1f}-{max(loads):.1f} during the run.")
    write_report(rows, Path(args.out), header)
    print(header)
    print(f"wrote {Path(args.out) / 'scaling.md'} and {Path(args.out) / 'scaling.png'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--goals", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=10, help="env steps per scene for the stage table")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", default="", help="comma-separated label parts to keep (e.g. 4-room,large)")
    parser.add_argument("--out", default="benchmarks/results", help="folder for scaling.md and scaling.png")
    parser.add_argument("--no-planning", action="store_true", help="skip the planning table")
    parser.add_argument("--no-stages", action="store_true", help="skip the env stage table")
    parser.add_argument("--no-ops", action="store_true", help="skip the map-wide ops table")
    parser.add_argument("--ops-repeats", type=int, default=15)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if not args.no_planning:
        planning_table(args)
    if not args.no_ops:
        map_ops_table(args)
    if not args.no_stages:
        stages_table(args)

if __name__ == "__main__":
    main()
