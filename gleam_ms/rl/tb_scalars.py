"""Export a training run's TensorBoard scalars to one CSV, so its diagnostics can be committed and read.

    python -m gleam_ms.rl.tb_scalars runs/ans results/training/ans/train_scalars.csv [--tags train/ time/]

The CSV has one row per logged step and one column per tag (``step`` first); a tag not logged at a step
is left empty. Event files of a resumed run (several ``tb/PPO_*`` folders) are merged by step, the later
file winning where two logged the same step. TensorBoard's own reader does the parsing.
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path
from typing import Optional, Sequence

from gleam_ms.core.atomic import atomic_path

DEFAULT_TAG_PREFIXES = ("train/", "time/", "rollout/", "episode/")


def event_files(run_dir: Path) -> list[Path]:
    """The run's TensorBoard event files, oldest first (by modification time, then path: a resumed run's
    ``tb/PPO_<n>`` folder is written after the ones before it)."""
    files = sorted(run_dir.rglob("events.out.tfevents.*"), key=lambda p: (p.stat().st_mtime, str(p)))
    if not files:
        raise FileNotFoundError(f"no TensorBoard event files under {run_dir}; pass the run's --out folder "
                                "(it holds tb/)")
    return files


def read_scalars(run_dir: Path, prefixes: Sequence[str] = DEFAULT_TAG_PREFIXES) -> dict[int, dict[str, float]]:
    """``{step: {tag: value}}`` of every scalar whose tag starts with one of ``prefixes``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    table: dict[int, dict[str, float]] = {}
    for path in event_files(run_dir):
        events = EventAccumulator(str(path), size_guidance={"scalars": 0})
        events.Reload()
        for tag in events.Tags()["scalars"]:
            if tag.startswith(tuple(prefixes)):
                for event in events.Scalars(tag):
                    table.setdefault(int(event.step), {})[tag] = float(event.value)
    return table


def scalars_csv(table: dict[int, dict[str, float]]) -> str:
    """The table as CSV text: ``step`` then the tags in alphabetical order."""
    tags = sorted({tag for row in table.values() for tag in row})
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["step", *tags])
    for step in sorted(table):
        writer.writerow([step, *(f"{table[step][t]:.6g}" if t in table[step] else "" for t in tags)])
    return out.getvalue()


def main(argv: Optional[Sequence[str]] = None) -> int:
    from gleam_ms.cli_errors import add_debug_flag

    parser = add_debug_flag(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]))
    parser.add_argument("run_dir", type=Path, help="the training run's --out folder")
    parser.add_argument("out_csv", type=Path, help="CSV to write (atomically)")
    parser.add_argument("--tags", nargs="+", default=list(DEFAULT_TAG_PREFIXES),
                        help="tag prefixes to keep (default: %(default)s)")
    args = parser.parse_args(argv)
    table = read_scalars(args.run_dir, args.tags)
    if not table:
        raise ValueError(f"{args.run_dir} has no scalars under the tags {args.tags}")
    with atomic_path(args.out_csv) as tmp:
        tmp.write_text(scalars_csv(table))
    tags = {tag for row in table.values() for tag in row}
    print(f"{len(table)} steps x {len(tags)} tags -> {args.out_csv}")
    return 0


if __name__ == "__main__":
    from gleam_ms.cli_errors import run_cli

    raise SystemExit(run_cli(main))
