"""Per-step cost of GLEAM-Explore-v0 on this machine: render-only vs full ``env.step``.

    python benchmarks/bench_step.py [--steps 60] [--scenes procthor-4-room:test] [--width 256 --height 256]

Prints one table: median milliseconds of the four depth captures alone (render-only), of each
non-render stage (map update, egocentric map, planning), of a full ``env.step``, and the peak RSS.
"""

from __future__ import annotations

import argparse
import math
import platform
import resource
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

import gleam_ms  # noqa: F401  (registers the task)
from gleam_ms.egocentric import egocentric_map
from gleam_ms.navigation import plan_moves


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
    render, step, mapping, ego, planning = [], [], [], [], []
    for i in range(args.steps):
        action = rng.uniform(-0.5, 0.5, size=(3,)).astype(np.float32)
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        step.append(time.perf_counter() - t0)

        t0 = time.perf_counter()
        base._capture_depth()
        render.append(time.perf_counter() - t0)

        state = base.map.state()
        t0 = time.perf_counter()
        egocentric_map(state, base.gt.origin_xy, base.cfg.map_cell_size_m, base.agent_xy, base.agent_yaw,
                       size=base.cfg.ego_map_size, ego_cell_size_m=base.cfg.ego_cell_size_m)
        ego.append(time.perf_counter() - t0)

        t0 = time.perf_counter()
        cells = base.agent_cells()
        plan_moves(state, cells, cells + 20, inflate_cells=1, max_path_cells=200.0)
        planning.append(time.perf_counter() - t0)

        t0 = time.perf_counter()
        base._dirty[:] = True
        base._integrate_keyframe()
        mapping.append(time.perf_counter() - t0 - render[-1])  # integrate re-renders once; subtract it
        if bool(terminated.any() or truncated.any()):
            env.reset()
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rows = [
        ("render only (4 depth captures)", _median_ms(render)),
        ("map update (back-projection + ray casting)", max(_median_ms(mapping), 0.0)),
        ("egocentric map + frontiers", _median_ms(ego)),
        ("planning (geodesic + path)", _median_ms(planning)),
        ("full env.step", _median_ms(step)),
    ]
    print(f"GLEAM-Explore-v0 step benchmark: {platform.processor() or platform.machine()}, torch threads "
          f"{torch.get_num_threads()}, {args.steps} steps, scenes={args.scenes}, 4 x {args.width}x{args.height}, "
          f"map {tuple(base.gt.shape)}")
    print(f"{'stage':<46}{'median ms':>10}")
    for name, ms in rows:
        print(f"{name:<46}{ms:>10.1f}")
    ratio = rows[-1][1] / rows[0][1]
    print(f"{'full step / render only':<46}{ratio:>10.2f}")
    print(f"{'peak RSS (MB)':<46}{rss_mb:>10.0f}")
    env.close()


if __name__ == "__main__":
    main()
