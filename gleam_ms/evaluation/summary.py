"""Means, standard deviations and standard errors (``std(ddof=1) / sqrt(n)``) of episode rows, overall and per scene group (the numbers of ``summary.json``)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

SUMMARY_METRICS = ("coverage", "coverage_2d", "coverage_3d", "auc", "chamfer", "chamfer_3d", "keyframes", "trajectory_length",
                   "collisions", "rejected_goals", "success", "wall_time_s")
"""Per-episode numbers averaged in ``summary.json``."""


def stats(values: Sequence[float]) -> dict:
    """``{"mean", "std", "se", "n"}`` of the finite ``values`` (NaN mean, std and se when there are none)."""
    arr = np.asarray([v for v in values], np.float64)
    finite = arr[np.isfinite(arr)]
    return {"mean": float(finite.mean()) if len(finite) else float("nan"),
            "std": float(finite.std()) if len(finite) else float("nan"),
            "se": float(finite.std(ddof=1) / math.sqrt(len(finite))) if len(finite) > 1 else float("nan"),
            "n": int(len(finite))}


def summarize(rows: Sequence[dict]) -> dict:
    """Means and standard deviations over episodes, overall and per scene group.

    Returns ``{"overall": {metric: {"mean", "std", "se", "n"}}, "groups": {group: {...}}, "num_episodes",
    "num_scenes", "scenes_per_group"}``. NaNs (e.g. a Chamfer distance with nothing observed) are left out
    of the mean and ``n`` says how many values counted.
    """
    def block(subset: Sequence[dict]) -> dict:
        return {m: stats([float(r.get(m, float("nan"))) for r in subset]) for m in SUMMARY_METRICS}

    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["group"], []).append(r)
    return {
        "num_episodes": len(rows),
        "num_scenes": len({r["scene"] for r in rows}),
        "overall": block(rows),
        "groups": {g: block(v) for g, v in groups.items()},
        "scenes_per_group": {g: len({r["scene"] for r in v}) for g, v in groups.items()},
    }


def layout_coverage_mean(summary: dict) -> float:
    """The mean 2D (layout) coverage of a run: its ``coverage_2d``, or, in runs that predate that column, its
    ``coverage`` where the target was the layout (NaN otherwise)."""
    value = summary["overall"].get("coverage_2d", {}).get("mean", float("nan"))
    if math.isfinite(value):
        return value
    target = summary.get("resolved_config", {}).get("coverage_target", "layout")
    return summary["overall"]["coverage"]["mean"] if target == "layout" else float("nan")
