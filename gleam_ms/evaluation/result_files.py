"""Files of a result folder: ``episodes.csv`` / ``curves.csv`` (append, read, repair after a crash), atomic
JSON and text writes."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

import numpy as np

from gleam_ms.core.atomic import atomic_path

EPISODE_FIELDS = (
    "policy", "scene", "group", "scene_index", "episode", "episode_seed", "start_x", "start_y", "start_yaw",
    "coverage", "coverage_3d", "auc", "chamfer", "chamfer_3d", "keyframes", "trajectory_length", "collisions",
    "rejected_goals", "success", "end_reason", "wall_time_s", "frontiers_left", "coverage_2d",
)
"""Columns of ``episodes.csv``, in order (documented in docs/evaluation.md; append new ones at the end)."""


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


_OPTIONAL_FIELDS = ("end_reason", "frontiers_left", "coverage_2d")


def _parse_row(row: dict) -> Optional[dict]:
    """A CSV row with numeric fields converted, or None when it is incomplete (a crash mid-write)."""
    if row is None or any(row.get(k) in (None, "") and k not in _OPTIONAL_FIELDS for k in EPISODE_FIELDS):
        return None
    out: dict[str, Any] = dict(row)
    # Files written before a column existed lack it: empty, not an incomplete row.
    out["frontiers_left"] = int(float(row["frontiers_left"])) if row.get("frontiers_left") not in (None, "") else ""
    # The layout's coverage under every target (``coverage`` is the target's); NaN in files that predate it.
    out["coverage_2d"] = float(row["coverage_2d"]) if row.get("coverage_2d") not in (None, "") else float("nan")
    try:
        for key in ("scene_index", "episode", "episode_seed", "keyframes", "collisions", "rejected_goals"):
            out[key] = int(float(row[key]))
        for key in ("start_x", "start_y", "start_yaw", "coverage", "coverage_3d", "auc", "chamfer", "chamfer_3d",
                    "trajectory_length", "wall_time_s"):
            out[key] = float(row[key])
        out["success"] = str(row["success"]).strip().lower() in ("1", "true")
    except (TypeError, ValueError):
        return None
    return out


def read_episodes(path: str | os.PathLike) -> list[dict]:
    """Rows of an ``episodes.csv`` (numbers parsed); incomplete rows (an interrupted write) are dropped."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = [_parse_row(r) for r in reader]
    return [r for r in rows if r is not None]


_FRACTIONS = ("coverage", "coverage_3d", "auc")
_NON_NEGATIVE = ("episode", "keyframes", "trajectory_length", "collisions", "rejected_goals", "wall_time_s")


def row_problem(row: dict) -> Optional[str]:
    """Why a parsed ``episodes.csv`` row cannot be a result (a value out of its range), or None."""
    for key in _FRACTIONS:
        if not -1e-6 <= row[key] <= 1 + 1e-6:
            return f"{key} {row[key]} is outside [0, 1]"
    if math.isfinite(row["coverage_2d"]) and not -1e-6 <= row["coverage_2d"] <= 1 + 1e-6:
        return f"coverage_2d {row['coverage_2d']} is outside [0, 1]"
    for key in _NON_NEGATIVE:
        if not row[key] >= 0:
            return f"{key} {row[key]} is negative"
    return None


def split_episode_rows(path: str | os.PathLike) -> tuple[list[dict], list[tuple[str, str]]]:
    """The usable rows of an ``episodes.csv`` (parsed, in file order) and the others as (raw line, reason): rows that
    do not parse (a write cut short), values out of range, and repeats of an episode already read."""
    path = Path(path)
    if not path.exists():
        return [], []
    with open(path, newline="") as f:
        lines = f.read().splitlines()
    if not lines:
        return [], []
    header = next(csv.reader([lines[0]]))
    good, rejected, seen = [], [], set()
    for line in lines[1:]:
        if not line.strip():
            continue
        values = next(csv.reader([line]), [])
        row = _parse_row(dict(zip(header, values))) if len(values) == len(header) else None
        reason = "does not parse" if row is None else row_problem(row)
        if reason is None and (row["scene"], row["episode"]) in seen:
            reason = f"repeats episode {row['scene']}#{row['episode']}"
        if reason is not None:
            rejected.append((line, reason))
            continue
        seen.add((row["scene"], row["episode"]))
        good.append(row)
    return good, rejected


def append_rejected(path: Path, header: Sequence[str], lines: Sequence[str]) -> Path:
    """Append raw CSV ``lines`` to ``path.rejected`` (with ``header`` when the file is new); returns its path."""
    target = path.with_name(path.name + ".rejected")
    new = not target.exists()
    with open(target, "a", newline="") as f:
        if new:
            csv.writer(f).writerow(header)
        for line in lines:
            f.write(line + "\n")
    return target


def reject_curves(path: Path, header: Sequence[str], keep: set) -> None:
    """Append the lines of ``curves.csv`` whose (scene, episode) is not in ``keep`` to ``curves.csv.rejected`` (the
    file itself is rewritten by the caller)."""
    if not path.exists():
        return
    stale = [line for line in path.read_text().splitlines()[1:] if line.strip() and _curve_key(line) not in keep]
    if stale:
        append_rejected(path, header, stale)


def _curve_key(line: str) -> tuple[str, int]:
    """(scene, episode) of a ``curves.csv`` line, or ("", -1) when it does not parse."""
    values = next(csv.reader([line]), [])
    try:
        return values[1], int(values[2])
    except (IndexError, ValueError):
        return "", -1


def read_curves(path: str | os.PathLike) -> dict[tuple[str, int], np.ndarray]:
    """``curves.csv`` as {(scene, episode): coverage after each keyframe}; incomplete rows dropped."""
    path = Path(path)
    out: dict[tuple[str, int], np.ndarray] = {}
    if not path.exists():
        return out
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return out
        width = len(header)
        for row in reader:
            if len(row) != width:
                continue
            try:
                out[(row[1], int(row[2]))] = np.asarray([float(v) for v in row[3:]], np.float64)
            except ValueError:
                continue
    return out


class AppendCsv:
    """A CSV file that gets one row at a time, flushed and synced, header written once."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path, self.header = path, list(header)
        new = not path.exists() or path.stat().st_size == 0
        self.file = open(path, "a", newline="")
        self.writer = csv.writer(self.file)
        if new:
            self.writer.writerow(self.header)
            self._sync()

    def write(self, values: Sequence[Any]) -> None:
        self.writer.writerow(values)
        self._sync()

    def _sync(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


def rewrite_clean(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Rewrite a CSV without its broken rows (atomic), so appends start on a clean line."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow(row)


def format_number(value: Any) -> Any:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else "nan"
    return value
