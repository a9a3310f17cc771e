"""Tables of the evaluation at the paper's scale (the 131-scene set): means with standard errors, the curve's
milestones, how episodes ended, and how much of FBE's gap to the privileged oracle each row closes.

Table kinds ``scale`` (every scene), ``scale_procedural`` (the procedural houses: scene groups ``procthor-*``) and
``scale_awkward`` (the rest: the diverse families and the awkward meshes). Columns:

* the number of scenes and episodes the row holds;
* 3D coverage, 2D coverage and AUC as mean ± standard error;
* the task's coverage after 10, 20 and 30 keyframes (from ``curves.csv``) and the keyframes to the success
  coverage, as a mean over the episodes that got there, with how many did;
* the paired difference of 3D coverage and of AUC to the FBE row, with its standard error;
* **FBE's gap closed**: ``(row - FBE) / (oracle - FBE)`` of the mean 3D coverage and of the mean AUC, over the
  episodes all three ran (the oracle's row is the bound, 100 % by definition);
* the ending counts (success / stagnation / collision / unviable goal / budget).

The oracle reads ground truth: its row is labelled *privileged* (whatever the marker's label says) and is an upper
bound, never a method. The FBE and oracle rows are found by the policy each folder ran.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Optional, Sequence

import numpy as np

from gleam_ms.evaluation.paper_tables import paired_difference
from gleam_ms.evaluation.summary import stats
from gleam_ms.policies import is_privileged

__all__ = ["scale_table", "SCALE_TABLE_KINDS", "milestones", "gap_closed", "privileged_label", "ran_oracle"]

MILESTONES = (10, 20, 30)
_ENDINGS = ("success", "stagnation", "collision", "unviable_goal", "budget")

Rows = Sequence[tuple[str, Any]]


def _procedural(row: dict) -> bool:
    return str(row["group"]).startswith("procthor")


def _subset(folder: Any, keep: Optional[Callable[[dict], bool]]) -> Any:
    """The folder with only the episodes ``keep`` accepts (all when None)."""
    if keep is None:
        return folder
    episodes = [r for r in folder.episodes if keep(r)]
    keys = {(r["scene"], int(r["episode"])) for r in episodes}
    curves = {k: v for k, v in folder.curves.items() if k in keys}
    return type(folder)(folder.path, folder.summary, episodes, curves)


def _stat(values: Sequence[float]) -> tuple[float, float]:
    stat = stats(values)
    return stat["mean"], stat["se"]


def _pm(mean: float, se: float, scale: float = 100.0, digits: int = 1, sign: bool = False) -> str:
    if not math.isfinite(mean):
        return "-"
    text = f"{scale * mean:+.{digits}f}" if sign else f"{scale * mean:.{digits}f}"
    return text + (f" ± {scale * se:.{digits}f}" if math.isfinite(se) else "")


def milestones(folder: Any, success_coverage: float) -> tuple[list[float], float, int]:
    """Mean task coverage after each of :data:`MILESTONES` keyframes, the mean keyframes to ``success_coverage``
    over the episodes that reached it, and how many did (curves of the folder's episodes)."""
    curves = [folder.curves[(r["scene"], int(r["episode"]))] for r in folder.episodes
              if (r["scene"], int(r["episode"])) in folder.curves]
    at = [float(np.mean([c[min(k, len(c) - 1)] for c in curves])) if curves else float("nan") for k in MILESTONES]
    reached = [int(np.argmax(c >= success_coverage - 1e-9)) for c in curves if (c >= success_coverage - 1e-9).any()]
    return at, float(np.mean(reached)) if reached else float("nan"), len(reached)


def _policy(folder: Any) -> str:
    return str(folder.summary.get("settings", {}).get("policy", ""))


def _find(rows: Rows, predicate: Callable[[Any], bool]) -> Optional[Any]:
    return next((folder for _, folder in rows if predicate(folder)), None)


def ran_oracle(folder: Any) -> bool:
    """Whether the folder's policy is the (default, two-deep) privileged oracle."""
    return _policy(folder).lower() == "oracle"


def privileged_label(label: str, folder: Any) -> str:
    """``label``, marked privileged when the folder's policy reads ground truth (whatever the marker says)."""
    if is_privileged(_policy(folder)) and "privileged" not in label.lower():
        return f"{label} (privileged: reads ground truth; the bound, not a method)"
    return label


def gap_closed(folder: Any, fbe: Any, oracle: Any, metric: str) -> str:
    """``(row - FBE) / (oracle - FBE)`` of ``metric`` as a percentage, over the episodes the three rows share."""
    keys = set.intersection(*({(r["scene"], int(r["episode"])) for r in f.episodes} for f in (folder, fbe, oracle)))
    if not keys:
        return "-"

    def mean(f: Any) -> float:
        return float(np.mean([float(r[metric]) for r in f.episodes if (r["scene"], int(r["episode"])) in keys]))

    span = mean(oracle) - mean(fbe)
    if span <= 1e-9:
        return "-"
    return f"{100 * (mean(folder) - mean(fbe)) / span:.0f}%"


def scale_table(rows: Rows, head: str = "", keep: Optional[Callable[[dict], bool]] = None) -> str:
    """The table of the module doc for ``rows`` (label, result folder), restricted to the episodes ``keep``
    accepts (all when None)."""
    rows = [(label, _subset(folder, keep)) for label, folder in rows]
    fbe = _find(rows, lambda f: _policy(f).lower() == "fbe")
    oracle = _find(rows, ran_oracle)
    header = [head or "policy", "scenes", "episodes", "3D cov. ± SE", "2D cov. ± SE", "AUC ± SE",
              *(f"cov. @{k}" for k in MILESTONES), "keyframes to success (episodes)",
              "3D vs FBE (paired ± SE)", "AUC vs FBE (paired ± SE)", "FBE's gap to oracle closed: 3D / AUC",
              "success / stagnation / collision / unviable / budget ends"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, folder in rows:
        episodes = folder.episodes
        privileged = is_privileged(_policy(folder))
        label = privileged_label(label, folder)
        cfg = folder.summary.get("resolved_config", {})
        at, to_success, reached = milestones(folder, float(cfg.get("success_coverage", 0.9)))
        vs_fbe3 = vs_fbe_auc = closed = "-"
        if fbe is not None and folder is not fbe:
            vs_fbe3 = _pm(*paired_difference(folder, fbe, "coverage_3d")[:2], sign=True)
            vs_fbe_auc = _pm(*paired_difference(folder, fbe, "auc")[:2], sign=True)
        if fbe is not None and oracle is not None and not privileged:
            closed = f"{gap_closed(folder, fbe, oracle, 'coverage_3d')} / {gap_closed(folder, fbe, oracle, 'auc')}"
        elif privileged:
            closed = "(bound)"
        ends = [sum(r.get("end_reason") == e for r in episodes) for e in _ENDINGS]
        cells = [label, str(len({r["scene"] for r in episodes})), str(len(episodes)),
                 _pm(*_stat([float(r["coverage_3d"]) for r in episodes])),
                 _pm(*_stat([float(r["coverage_2d"]) for r in episodes])),
                 _pm(*_stat([float(r["auc"]) for r in episodes])),
                 *(f"{100 * v:.1f}" if math.isfinite(v) else "-" for v in at),
                 f"{to_success:.1f} ({reached})" if reached else f"- (0)",
                 vs_fbe3, vs_fbe_auc, closed, " / ".join(str(n) for n in ends)]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"


SCALE_TABLE_KINDS: dict[str, Callable[..., str]] = {
    "scale": lambda rows, head="": scale_table(rows, head),
    "scale_procedural": lambda rows, head="": scale_table(rows, head, _procedural),
    "scale_awkward": lambda rows, head="": scale_table(rows, head, lambda r: not _procedural(r)),
}
"""Marker kinds of the scale tables (module doc)."""
