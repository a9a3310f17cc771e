"""Scene check for users: does a scene load, where can the drone fly, and can its coverage target be reached?

``python -m gleam_ms.tools.scene_check SPEC [--json FILE] [--png FILE] [--spacing 1.0]``

For each scene of ``SPEC`` (any scene spec the task accepts) it reports the bounds, the areas of ``inside``,
``fence`` (the building the task keeps navigation in), ``navigable`` and ``start_area`` (m^2), the number of layout cells, ``observable_share`` (the share of the
naive outline, occupied cells next to any free cell over the floor, that the drone can see from where it can
fly: the rest are outer faces, sealed pockets, gaps narrower than the drone), ``oracle_coverage``, and in 3D the
surface and observable voxels, ``observable_share_3d`` (the share of surface voxels the rig can see from the
navigable space: the 3D target, :mod:`gleam_ms.scene_builders.observable_surface`) and ``oracle_coverage_3d``.

``oracle_coverage`` is the coverage of the map fused from depth rendered by the task itself at viewpoints
spread over the whole navigable area: in every ``spacing`` x ``spacing`` block of the map that holds
navigable cells, the navigable cell nearest the block centre (the four cameras already look along four
headings). It is the upper bound a policy can reach, and a check that the ground truth agrees with the
renderer: a scene whose oracle coverage is far below 1 has targets the cameras cannot see. ``oracle_coverage_3d``
is the same sweep's 3D coverage of the observable voxels: rendered depth, at 1 m spacing against the target's
0.5 m lattice of traced lines of sight, so the sweep measures the target without defining it.

The sweep has unlimited viewpoints: it bounds the target, not an episode. ``oracle_50_coverage_3d`` is what the
privileged oracle explorer (:mod:`gleam_ms.policies.oracle`) reaches in one episode of 50 keyframes (the start
keyframe and 49 moves, from the scene's first start pose of seed 0, through the task's planner, not stopped by the
success end), with ``oracle_50_keyframes_to_90`` the keyframes it took to 90 % of the 3D target (-1: never): the
bound a 50-keyframe policy can be read against.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from gleam_ms.core.atomic import atomic_path
from gleam_ms.cli_common import add_overrides, configure_logging, overrides
from gleam_ms.cli_errors import add_debug_flag, run_cli
from gleam_ms.scene_builders.catalog import resolve_scenes
from gleam_ms.scene_builders.ground_truth import (budget_spacing, compute_maps_2d, observable_layout,
                                                sweep_viewpoints)

log = logging.getLogger(__name__)

__all__ = ["sweep_viewpoints", "oracle_coverage", "oracle_episode", "check_scene", "main"]

ORACLE_KEYFRAMES = 50
"""Keyframes of the oracle episode, the start one included (the paper's budget)."""


MAX_VIEWPOINTS = 1500
"""The sweep's default viewpoint budget: a bigger floor gets a wider spacing (about a minute of renders at 128^2)."""


def sweep_spacing(navigable, cell_size_m: float, spacing_m: float, max_viewpoints: int = MAX_VIEWPOINTS) -> float:
    """The smallest spacing >= ``spacing_m`` (in whole cells) whose sweep has at most ``max_viewpoints`` viewpoints."""
    return budget_spacing(navigable, cell_size_m, spacing_m, max_viewpoints)


def oracle_coverage(env, spacing_m: float = 1.0, max_viewpoints: int = MAX_VIEWPOINTS, progress: bool = False) -> dict:
    """Sweep the viewpoints of env 0's scene with a reset ``GLEAM-Explore-v0`` env (num_envs=1).

    The spacing grows from ``spacing_m`` until the sweep has at most ``max_viewpoints`` viewpoints (a logged
    warning says when it does). Returns ``oracle_coverage`` (0..1), ``oracle_coverage_exact`` (tolerance 0), the
    number of viewpoints, the spacing used and the (H, W) bool maps ``layout`` and ``covered``.
    """
    import torch

    from gleam_ms.core.constants import OCCUPIED
    from gleam_ms.ops.metrics import layout_coverage

    task = env.unwrapped
    scene = task._scene(task.scene_idxs[0])
    gt = scene.ground_truth
    spacing = sweep_spacing(gt.navigable, gt.cell_size_m, spacing_m, max_viewpoints)
    if spacing > spacing_m + 1e-9:
        log.warning("[scene_check] %s: sweep spacing %.1f m instead of %g m, to keep to %d viewpoints "
                    "(--max-viewpoints, --spacing)", scene.name, spacing, spacing_m, max_viewpoints)
    views = sweep_viewpoints(gt.navigable, gt.cell_size_m, spacing)
    ever_occupied = torch.zeros(1, *task.gt.shape, dtype=torch.bool, device=task.device)
    if progress:
        from tqdm.auto import tqdm

        views = tqdm(views, desc=f"sweep {scene.name}", unit="view", dynamic_ncols=True)
    for cell in views:
        xy = torch.as_tensor(gt.cell_centre(cell), dtype=torch.float32)[None]
        task.observe_from(xy, torch.zeros(1))
        ever_occupied |= task.observed_map_state() == OCCUPIED
    layout = task.gt.layout
    return {
        "oracle_coverage": float(task.coverage[0]),
        "oracle_coverage_3d": float(task.coverage_3d[0]),
        "oracle_coverage_exact": float(layout_coverage(ever_occupied, layout, tolerance_cells=0)[0]),
        "viewpoints": int(len(views)),
        "spacing_m": spacing,
        "layout": layout[0].cpu().numpy(),
        "covered": task.covered[0].cpu().numpy(),
    }


def oracle_episode(env, keyframes: int = ORACLE_KEYFRAMES) -> dict:
    """Run the privileged oracle for ``keyframes`` keyframes (start included) from a fresh reset of env 0 (seed 0).

    Only a collision ends it early (the oracle avoids them); success does not. Returns ``oracle_50_coverage_3d``,
    ``oracle_50_keyframes_to_90`` (-1 when 90 % is never reached) and the 3D coverage curve.
    """
    from gleam_ms.policies import load_policy

    obs, _ = env.reset(seed=0)
    task = env.unwrapped
    policy = load_policy("oracle", task, seed=0)
    policy.reset(task)
    curve = [float(task.coverage_3d[0])]
    for _ in range(keyframes - 1):
        obs, _, _, _, info = env.step(policy.act(obs, task))
        curve.append(float(info["coverage_3d"][0]))
        if bool(info["collision"][0]):
            break
    reached = [k for k, c in enumerate(curve) if c >= 0.9]
    return {"oracle_50_coverage_3d": curve[-1], "oracle_50_keyframes_to_90": reached[0] if reached else -1,
            "oracle_50_curve": curve}


def _observable_share(maps: dict) -> float:
    # The naive outline borders any free cell over the floor, or one the drone reaches (which at a wall's foot
    # may have no floor sampled under it): the layout is a part of it, so the share is at most 1.
    naive = observable_layout(maps["occupancy"], (maps["floor"] & ~maps["occupancy"]) | maps["reachable_free"])
    return float(maps["layout"].sum() / max(int(naive.sum()), 1))


def check_scene(source, env_kwargs: Optional[dict] = None, spacing_m: float = 1.0,
                max_viewpoints: int = MAX_VIEWPOINTS, progress: bool = False,
                oracle_keyframes: int = ORACLE_KEYFRAMES) -> dict:
    """Load one scene source, report its maps, run the oracle sweep and the oracle's episode of
    ``oracle_keyframes`` keyframes (0: none; its fields are then None) (see the module doc)."""
    import gymnasium as gym

    import gleam_ms  # noqa: F401  (registers the task)
    from gleam_ms.registration import ENV_ID

    kwargs = dict(camera_width=128, camera_height=128, obs_mode="none", render_backend="cpu")
    kwargs.update(env_kwargs or {})
    env = gym.make(ENV_ID, scenes=[source], num_envs=1, **kwargs)
    try:
        env.reset(seed=0)
        task = env.unwrapped
        scene = task._scene(task.scene_idxs[0])
        gt = scene.ground_truth
        cfg = task.gt_config
        maps = compute_maps_2d(scene.geometry, cfg)
        cell_area = cfg.cell_size_m ** 2
        sweep = oracle_coverage(env, spacing_m, max_viewpoints, progress)
        episode = oracle_episode(env, oracle_keyframes) if oracle_keyframes else \
            {"oracle_50_coverage_3d": None, "oracle_50_keyframes_to_90": None}
    finally:
        env.close()
    report = {
        "name": scene.name,
        "bounds": np.round(np.asarray(scene.geometry.bounds, np.float64), 3).tolist(),
        "inside_m2": round(float(maps["inside"].sum() * cell_area), 2),
        "fence_m2": round(float(maps["fence"].sum() * cell_area), 2),
        "fenced": bool(task.cfg.fence_to_interior),
        "navigable_m2": round(float(maps["navigable"].sum() * cell_area), 2),
        "start_area_m2": round(float(maps["start_area"].sum() * cell_area), 2),
        "layout_cells": int(maps["layout"].sum()),
        "observable_share": round(_observable_share(maps), 4),
        "surface_voxels": int(len(gt.surface_voxels)),
        "observable_voxels": int(len(gt.observable_voxels)),
        "observable_share_3d": round(len(gt.observable_voxels) / max(len(gt.surface_voxels), 1), 4),
        "oracle_coverage": round(sweep["oracle_coverage"], 4),
        "oracle_coverage_3d": round(sweep["oracle_coverage_3d"], 4),
        "oracle_coverage_exact": round(sweep["oracle_coverage_exact"], 4),
        "oracle_50_coverage_3d": None if episode["oracle_50_coverage_3d"] is None else
        round(episode["oracle_50_coverage_3d"], 4),
        "oracle_50_keyframes_to_90": episode["oracle_50_keyframes_to_90"],
        "viewpoints": sweep["viewpoints"],
        "spacing_m": round(sweep["spacing_m"], 2),
    }
    return {"report": report, "maps": maps, "sweep": sweep, "cell_size_m": cfg.cell_size_m}


def draw_check(result: dict, path: Path) -> None:
    """Top-down PNG: navigable and start area, covered and missed layout cells, the sweep's viewpoints and the
    outline of the navigation fence (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps, sweep = result["maps"], result["sweep"]
    h, w = maps["occupancy"].shape
    rgb = np.ones((h, w, 3))
    rgb[maps["inside"]] = (0.93, 0.93, 0.88)
    rgb[maps["navigable"]] = (0.80, 0.90, 0.80)
    rgb[maps["start_area"]] = (0.65, 0.85, 0.65)
    rgb[maps["occupancy"]] = (0.55, 0.55, 0.55)
    layout, covered = sweep["layout"][:h, :w], sweep["covered"][:h, :w]
    rgb[layout & covered] = (0.10, 0.35, 0.85)
    rgb[layout & ~covered] = (0.90, 0.15, 0.10)
    report = result["report"]
    fig, ax = plt.subplots(figsize=(8, 8 * h / max(w, 1) + 0.6))
    ax.imshow(rgb, origin="lower", interpolation="nearest")
    views = sweep_viewpoints(maps["navigable"], result["cell_size_m"])
    ax.plot(views[:, 1], views[:, 0], "k.", ms=3)
    ax.contour(maps["fence"].astype(float), levels=[0.5], colors=["#b5651d"], linewidths=1.2, linestyles="--")
    ax.set_title(f"{report['name']}: oracle coverage {report['oracle_coverage']:.3f}, "
                 f"{report['layout_cells']} layout cells (red = missed); dashed: fence", fontsize=9)
    ax.set_xlabel("j (+y)")
    ax.set_ylabel("i (+x)")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)


def _png_path(base: Path, name: str, many: bool) -> Path:
    return base.with_name(f"{base.stem}-{name}{base.suffix or '.png'}") if many else base


def main(argv: Optional[Sequence[str]] = None) -> int:
    configure_logging()
    parser = argparse.ArgumentParser(prog="python -m gleam_ms.tools.scene_check", description=__doc__.split("\n")[0])
    parser.add_argument("spec", help="scene spec: 'procthor-4-room:test:2', a mesh file or folder, a ProcTHOR .json ...")
    parser.add_argument("--json", type=Path, help="write the reports (a list, one per scene) to this file")
    parser.add_argument("--png", type=Path, help="write a top-down picture (one per scene: NAME is appended)")
    parser.add_argument("--spacing", type=float, default=1.0, help="distance between sweep viewpoints, metres")
    parser.add_argument("--max-viewpoints", type=int, default=MAX_VIEWPOINTS,
                        help="viewpoint budget of the sweep: a bigger floor gets a wider spacing (said on stderr)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar over the sweep's viewpoints")
    parser.add_argument("--camera-size", type=int, default=128, help="depth image size of the sweep's cameras")
    parser.add_argument("--max-scenes", type=int, default=None, help="check only the first N scenes")
    add_overrides(parser, help="ExploreConfig override (JSON value), repeatable, e.g. --set interior_point_xy=[1,2]")
    args = add_debug_flag(parser).parse_args(argv)
    if args.spacing <= 0:
        raise ValueError(f"--spacing must be > 0 metres, got {args.spacing}")
    if args.max_viewpoints < 1:
        raise ValueError(f"--max-viewpoints must be >= 1, got {args.max_viewpoints}")
    sources = resolve_scenes(args.spec)[: args.max_scenes]
    reports = []
    for source in sources:
        result = check_scene(source, dict(camera_width=args.camera_size, camera_height=args.camera_size,
                                          **overrides(args.set)),
                             spacing_m=args.spacing, max_viewpoints=args.max_viewpoints,
                             progress=not args.no_progress)
        report = result["report"]
        reports.append(report)
        print(json.dumps(report))
        if args.png:
            draw_check(result, _png_path(args.png, report["name"], len(sources) > 1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(args.json) as tmp:
            Path(tmp).write_text(json.dumps(reports, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
