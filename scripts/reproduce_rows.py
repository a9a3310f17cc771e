"""Re-run the first scenes of committed result folders and check that their episode rows come out the same.

A refactor that keeps behaviour bit-identical must reproduce the published tables; re-running them whole takes
hours, so this re-runs each folder's own settings (its ``config.json``) on its first ``--scenes`` scenes and
compares every column of ``episodes.csv`` but the wall time, exactly::

    python scripts/reproduce_rows.py results/scale/paper/oracle results/noise_paper/fbe/pose0.3 --scenes 2

Exit 1 on any difference (each one printed); the re-runs go to a temporary folder.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
IGNORED = ("wall_time_s",)
"""Columns that measure the machine, not the episode."""

FLAGS = {"policy": "--policy", "scenes": "--scenes", "episodes_per_scene": "--episodes-per-scene",
         "budget": "--budget", "seed": "--seed", "starts": "--starts", "protocol_preset": "--protocol",
         "control_mode": "--control-mode", "pose_noise": "--pose-noise", "pose_noise_mode": "--pose-noise-mode",
         "pose_noise_model": "--pose-noise-model", "depth_noise": "--depth-noise",
         "stagnation_keyframes": "--stagnation-keyframes"}
SWITCHES = {"stochastic": "--stochastic", "goal_mask": "--goal-mask"}


def command_line(settings: dict, scenes: int, out: Path) -> list[str]:
    """The evaluation command that repeats ``settings`` on its first ``scenes`` scenes into ``out``."""
    args = [sys.executable, "-m", "gleam_ms.evaluate", "--out", str(out), "--max-scenes", str(scenes),
            "--no-progress", "--workers", "1"]
    for key, flag in FLAGS.items():
        if settings.get(key) is not None:
            args += [flag, str(settings[key])]
    args += [flag for key, flag in SWITCHES.items() if settings.get(key)]
    if "stagnation" in settings:
        args.append("--stagnation" if settings["stagnation"] else "--no-stagnation")
    for key, value in (settings.get("config") or {}).items():
        args += ["--set", f"{key}={json.dumps(value) if isinstance(value, (list, dict)) else value}"]
    return args


def rows(path: Path) -> dict[tuple, dict]:
    with open(path, newline="") as f:
        return {(r["scene"], r["episode"]): {k: v for k, v in r.items() if k not in IGNORED} for r in csv.DictReader(f)}


def differences(folder: Path, scenes: int, work: Path) -> list[str]:
    settings = json.loads((folder / "config.json").read_text())["settings"]
    out = work / folder.as_posix().replace("/", "_")
    run = subprocess.run(command_line(settings, scenes, out), cwd=REPO, capture_output=True, text=True)
    if run.returncode != 0:
        return [f"{folder}: the re-run failed: {run.stderr.strip().splitlines()[-1:]}"]
    published, again = rows(folder / "episodes.csv"), rows(out / "episodes.csv")
    if not again:
        return [f"{folder}: the re-run wrote no episodes"]
    problems = [f"{folder}: {key} missing from the published rows" for key in again if key not in published]
    for key, row in again.items():
        for column, value in row.items():
            if key in published and published[key].get(column) != value:
                problems.append(f"{folder}: {key} {column}: published {published[key].get(column)}, now {value}")
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="committed result folders (with config.json)")
    parser.add_argument("--scenes", type=int, default=2, help="how many of each folder's first scenes to re-run")
    args = parser.parse_args(argv)
    problems = []
    with tempfile.TemporaryDirectory() as work:
        for folder in args.folders:
            found = differences(folder, args.scenes, Path(work))
            print(f"{folder}: {'identical' if not found else f'{len(found)} differences'} (first {args.scenes} "
                  "scenes)", flush=True)
            problems += found
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
