"""Evaluation throughput in one process and on N Ray workers, and whether the per-episode results agree.

``python benchmarks/bench_eval_workers.py [--workers 1 2] [--scenes procthor-4-room:test:4] [--episodes 2]``

Each run is a whole ``evaluate()`` as the command line does it, wall time from the call to the summary: env
creation, scene builds, episodes, result files (and, on Ray, starting the local instance and the workers).
``--workers 1`` is the in-process path (no Ray). The table gives episodes/s and the time relative to the first
run; the last line says whether every run wrote the same rows (all columns but ``wall_time_s``) and curves.
Exit status 1 if they differ.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from gleam_ms.evaluate import EvalSettings, evaluate, read_curves, read_episodes


def run(workers: int, args: argparse.Namespace, out: Path) -> float:
    settings = EvalSettings(policy=args.policy, scenes=args.scenes, episodes_per_scene=args.episodes,
                            budget=args.budget, seed=0, out=str(out), progress=False, workers=workers,
                            config={"camera_width": args.camera, "camera_height": args.camera})
    t0 = time.perf_counter()
    evaluate(settings)
    return time.perf_counter() - t0


def results(out: Path) -> tuple[dict, dict]:
    rows = {(r["scene"], r["episode"]): {k: v for k, v in r.items() if k != "wall_time_s"}
            for r in read_episodes(out / "episodes.csv")}
    curves = {k: v.tolist() for k, v in read_curves(out / "curves.csv").items()}
    return rows, curves


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--scenes", default="procthor-4-room:test:4")
    ap.add_argument("--episodes", type=int, default=2, help="episodes per scene")
    ap.add_argument("--budget", type=int, default=10, help="keyframes per episode")
    ap.add_argument("--policy", default="fbe")
    ap.add_argument("--camera", type=int, default=64, help="camera width and height, pixels")
    args = ap.parse_args()
    print(f"{os.cpu_count()} logical cores, load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{args.policy} on {args.scenes}, {args.episodes} episodes per scene, {args.budget} keyframes, "
          f"{args.camera}x{args.camera} cameras")
    timings, outputs = [], []
    with tempfile.TemporaryDirectory(prefix="bench_eval_workers.") as tmp:
        for n in args.workers:
            out = Path(tmp) / f"workers{n}"
            timings.append(run(n, args, out))
            outputs.append(results(out))
        episodes = len(outputs[0][0])
        print("\n| workers | wall s | episodes/s | time / first run |\n|---:|---:|---:|---:|")
        for n, t in zip(args.workers, timings):
            print(f"| {n} | {t:.1f} | {episodes / t:.3f} | {t / timings[0]:.2f} |")
    same = all(o == outputs[0] for o in outputs[1:])
    print(f"\nload average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"identical per-episode results ({episodes} episodes, rows and curves): {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
