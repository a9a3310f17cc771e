"""Per-step cost of GLEAM-Explore-v0 on this machine: render-only vs full ``env.step``.

    python benchmarks/bench_step.py [--steps 60] [--scenes procthor-4-room:test] [--width 256 --height 256]

Prints one table: median milliseconds of the four depth captures alone (render-only), of each
non-render stage (map update, egocentric map, planning), of a full ``env.step``, and the peak RSS.
Both wall time and this process's CPU time are shown: on a shared machine the wall time also counts
waiting for a core, while the CPU time of a single-threaded process is what a quiet core would take
(the renderer runs in this process too).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.tasks import depth_rig

import gleam_ms  # noqa: F401  (registers the task)
from gleam_ms.ops.egocentric import egocentric_map
from gleam_ms.ops.navigation import plan_moves, planner_options
from timing import Timer  # benchmarks/timing.py (the script's own folder is on sys.path)


def _median_ms(samples: list[float]) -> float:
    return 1000.0 * statistics.median(samples)




def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--scenes", default="procthor-4-room:test")
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is best for one env per core)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    env = gym.make("GLEAM-Explore-v0", scenes=args.scenes, camera_width=args.width, camera_height=args.height,
                   render_backend="cpu", max_episode_steps=10_000)
    base = env.unwrapped
    env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    render, step, mapping, ego, planning = Timer(), Timer(), Timer(), Timer(), Timer()
    for i in range(args.steps):
        action = rng.uniform(-0.5, 0.5, size=(3,)).astype(np.float32)
        with step:
            _, _, terminated, truncated, _ = env.step(action)
        with render:
            depth_rig.capture_depth(base, base.CAMERA_NAMES)
        state = base.map_state()
        with ego:
            egocentric_map(state, base.gt.origin_xy, base.cfg.map_cell_size_m, base.agent_xy, base.agent_yaw,
                           size=base.cfg.ego_map_size, ego_cell_size_m=base.cfg.ego_cell_size_m)
        with planning:
            cells = base.agent_cells()
            plan_moves(state, cells, cells + 20, **planner_options(base.cfg))
        with mapping:  # re-fuses the same keyframe: costs the same as the real one
            base.episode.dirty[:] = True
            base.explorer.integrate(*base._render_rays())
        mapping.wall[-1] -= render.wall[-1]  # integrate renders once itself
        mapping.cpu[-1] -= render.cpu[-1]
        if bool(terminated.any() or truncated.any()):
            env.reset()
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rows = [
        ("render only (4 depth captures)", render),
        ("map update (points, rays, coverage)", mapping),
        ("egocentric map + frontiers", ego),
        ("planning (geodesic + path)", planning),
        ("full env.step", step),
    ]
    print(f"GLEAM-Explore-v0 step benchmark: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}, torch threads {torch.get_num_threads()}, {args.steps} steps, "
          f"scenes={args.scenes}, 4 x {args.width}x{args.height}, map {tuple(base.gt.shape)}")
    print(f"{'stage':<40}{'wall ms':>10}{'CPU ms':>10}")
    for name, timer in rows:
        print(f"{name:<40}{max(_median_ms(timer.wall), 0):>10.1f}{max(_median_ms(timer.cpu), 0):>10.1f}")
    wall_ratio = _median_ms(step.wall) / _median_ms(render.wall)
    cpu_ratio = _median_ms(step.cpu) / _median_ms(render.cpu)
    print(f"{'full step / render only':<40}{wall_ratio:>10.2f}{cpu_ratio:>10.2f}")
    print(f"{'peak RSS (MB)':<40}{rss_mb:>10.0f}")
    env.close()


if __name__ == "__main__":
    main()
