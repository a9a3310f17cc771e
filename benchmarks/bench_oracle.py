"""The privileged oracle's cost: its time per keyframe against FBE's, and the 131-scene evaluation's throughput.

    python benchmarks/bench_oracle.py [--scene procthor-4-room-1000000] [--episodes 3]
                                      [--throughput-scenes "procthor:test:1,awkward:test:1"] [--workers 1 2]
                                      [--policies fbe oracle] [--skip-throughput]

Table 1, on one 4-room house under ``--protocol paper`` with the evaluation's 4 x 256^2 cameras: per policy, the
median wall and process-CPU milliseconds per keyframe of ``policy.act`` and of ``env.step``, their sum, and the sum
relative to FBE's; for the oracle also the one-time cost of its view set (one render per lattice viewpoint, cold:
an empty cache; warm: read back from the cache). The issue's bound is at most 2x FBE's keyframe with a warm cache.

Table 2: evaluation throughput (``gleam_ms.evaluate`` as the command line runs it, one episode per scene, paper
protocol, 50 keyframes) on a sample of the 131-scene set (by default the first scene of every category and family
plus the three awkward meshes: 14 scenes), for each policy and number of workers: episodes per minute and the
projected time of the 131 scenes. The oracle's view sets start from an empty cache in every run
(``$GLEAM_MS_VIEW_CACHE`` points at a fresh folder), as in a first evaluation; ground truths come from the usual
cache. Timings are comparable only within one sitting.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import gleam_ms
from gleam_ms.core.presets import episode_steps
from gleam_ms.policies import load_policy
from timing import Timer  # benchmarks/timing.py (the script's own folder is on sys.path)

SCALE_SCENES = 131
"""Scenes of the paper-scale set (procthor:test and awkward:test:13)."""


def keyframe_times(scene: str, policy_name: str, episodes: int, view_cache: Path) -> dict:
    """Median act / step milliseconds per keyframe over ``episodes`` episodes, and the oracle's view-set times."""
    env = gym.make(gleam_ms.ENV_ID, scenes=scene, protocol="paper", render_backend="cpu", obs_mode="state_dict",
                   max_episode_steps=episode_steps(50, True))
    base = env.unwrapped
    act, step, cpu = Timer(), Timer(), Timer()
    setup: list[float] = []
    keyframes = 0
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=episode)
            kwargs = {"cache_dir": str(view_cache)} if policy_name.startswith("oracle") else {}
            policy = load_policy(policy_name, base, seed=episode, **kwargs)
            t0 = time.perf_counter()
            policy.reset(base, seed=episode)
            setup.append(time.perf_counter() - t0)
            while True:
                with cpu:
                    with act:
                        action = policy.act(obs, base)
                    with step:
                        obs, _, terminated, truncated, _ = env.step(action)
                keyframes += 1
                if bool(terminated[0]) or bool(truncated[0]):
                    break
    finally:
        env.close()
    return dict(keyframes=keyframes, act=act.median_ms("wall"), step=step.median_ms("wall"),
                total=statistics.median(np.add(act.wall, step.wall)) * 1000, cpu=cpu.median_ms("cpu"),
                cold=setup[0], warm=statistics.median(setup[1:]) if len(setup) > 1 else float("nan"))


def throughput(policy: str, scenes: str, workers: int) -> tuple[float, int]:
    """(wall seconds, episodes) of one evaluation with a fresh view cache."""
    from gleam_ms.evaluate import EvalSettings, evaluate

    with tempfile.TemporaryDirectory(prefix="bench_oracle.") as tmp:
        os.environ["GLEAM_MS_VIEW_CACHE"] = str(Path(tmp) / "views_root")
        settings = EvalSettings(policy=policy, scenes=scenes, episodes_per_scene=1, protocol_preset="paper",
                                out=str(Path(tmp) / "out"), progress=False, workers=workers)
        t0 = time.perf_counter()
        summary = evaluate(settings)
        return time.perf_counter() - t0, int(summary["num_episodes"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="procthor-4-room-1000000", help="the house of table 1")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per policy in table 1 (different starts)")
    ap.add_argument("--throughput-scenes", default="procthor:test:1,awkward:test:1")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--policies", nargs="+", default=["fbe", "oracle"])
    ap.add_argument("--skip-throughput", action="store_true")
    args = ap.parse_args()
    if args.episodes < 2:
        ap.error("--episodes must be >= 2 (the first builds the oracle's view set, the next read it back)")
    print(f"{os.cpu_count()} logical cores, load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    times = {}
    for name in args.policies:  # each policy's view sets from an empty cache of its own
        with tempfile.TemporaryDirectory(prefix="bench_oracle_views.") as tmp:
            times[name] = keyframe_times(args.scene, name, args.episodes, Path(tmp))
    base = times.get("fbe", next(iter(times.values())))["total"]
    print(f"\n{args.scene}, --protocol paper, 4 x 256^2 cameras, {args.episodes} episodes per policy\n")
    print("| policy | keyframes | act ms | step ms | keyframe ms (wall) | keyframe ms (CPU) | vs FBE | "
          "view set, cold s | view set, warm s |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, t in times.items():
        cold = f"{t['cold']:.2f}" if name.startswith("oracle") else "-"
        warm = f"{t['warm']:.3f}" if name.startswith("oracle") else "-"
        print(f"| {name} | {t['keyframes']} | {t['act']:.1f} | {t['step']:.1f} | {t['total']:.1f} | {t['cpu']:.1f} | "
              f"{t['total'] / base:.2f}x | {cold} | {warm} |")
    if args.skip_throughput:
        return 0
    print(f"\nthroughput on {args.throughput_scenes}, one episode per scene, --protocol paper, cold view cache\n")
    print("| policy | workers | episodes | wall s | episodes / min | 131 scenes, projected min |\n"
          "|---|---:|---:|---:|---:|---:|")
    for name in args.policies:
        for n in args.workers:
            wall, episodes = throughput(name, args.throughput_scenes, n)
            rate = 60.0 * episodes / wall
            print(f"| {name} | {n} | {episodes} | {wall:.0f} | {rate:.2f} | {SCALE_SCENES / rate:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
