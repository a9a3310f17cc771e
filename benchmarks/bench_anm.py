"""Per-keyframe cost of the ANM baseline on this machine: field update and goal selection.

    python benchmarks/bench_anm.py [--keyframes 12] [--scenes procthor-4-room:test:1] [--width 256 --height 256]
                                   [--settings checkpoints/anm_cpu.json ...]

Runs ANM for ``--keyframes`` keyframes of one real episode per settings file and prints one table: median
wall and process-CPU milliseconds of the field update (ray sampling + optimiser steps) and of the goal
selection (weight-perturbed uncertainty map, candidate scoring, path), and their sum per keyframe. On a
shared machine the wall time also counts waiting for a core; the CPU time of this single-threaded process
is what a quiet core would take. The load average at start is printed with the table.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import torch

import gleam_ms
from gleam_ms.policies.anm import ANMPolicy, ANMSettings
from timing import Timer  # benchmarks/timing.py (the script's own folder is on sys.path)




def run(env, settings: ANMSettings, keyframes: int, seed: int) -> tuple[Timer, Timer, Timer, float]:
    """Times ANM's two halves over one episode; returns the timers and the final coverage."""
    base = env.unwrapped
    policy = ANMPolicy(settings, seed=seed)
    obs, _ = env.reset(seed=seed)
    policy.reset(base, seed=seed)
    update, select, total = Timer(), Timer(), Timer()
    info = {"coverage": base.coverage}
    for _ in range(keyframes):
        with total:
            with update:
                policy.update_fields(base.policy_view())
            with select:
                action = policy.select_goal(base.policy_view())
        obs, _, terminated, truncated, info = env.step(action)
        if bool(terminated[0]) or bool(truncated[0]):
            break
    return update, select, total, float(info["coverage"][0])


def describe(settings: ANMSettings) -> str:
    t, g, r = settings.trainer, settings.goal, settings.rays
    return (f"{t.steps_per_keyframe} steps x {t.batch_size}, {r.hit_rays}+{r.pass_rays} rays, "
            f"P={g.perturbations}, {g.view_rays} view rays")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--keyframes", type=int, default=12)
    parser.add_argument("--scenes", default="procthor-4-room:test:1")
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--settings", nargs="+", default=["checkpoints/anm_cpu.json"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()
    env = gym.make(gleam_ms.ENV_ID, obs_mode="state_dict", render_backend="cpu", scenes=args.scenes,
                   config=dict(camera_width=args.width, camera_height=args.height, scene_update_prob=0.0))
    rows = []
    for path in args.settings:
        settings = ANMSettings.from_json(path)
        update, select, total, coverage = run(env, settings, args.keyframes, args.seed)
        rows.append((os.path.basename(path), describe(settings), len(total.wall), update, select, total, coverage))
    env.close()
    print(f"ANM per-keyframe cost, {args.scenes}, cameras 4 x {args.width}x{args.height}, 1 torch thread, "
          f"{platform.machine()} {os.cpu_count()} cores, load average at start {load[0]:.2f}")
    print()
    print("| settings | field + goal settings | keyframes | field update ms (wall / CPU) | "
          "goal selection ms (wall / CPU) | per keyframe ms (wall / CPU) | coverage |")
    print("|---|---|---|---|---|---|---|")
    for name, text, n, update, select, total, coverage in rows:
        cells = [f"{t.median_ms('wall'):.0f} / {t.median_ms('cpu'):.0f}" for t in (update, select, total)]
        print(f"| {name} | {text} | {n} | " + " | ".join(cells) + f" | {100 * coverage:.1f}% |")


if __name__ == "__main__":
    main()
