"""The tables a page's ``<!-- table:KIND ... -->`` marker can ask for, each rendered from its rows' result folders."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from typing import Callable, Sequence

from gleam_ms.evaluation.paper_tables import paired_table, paper_main_table, paper_noise_table
from gleam_ms.evaluation.result_folder import ResultFolder
from gleam_ms.evaluation.scale_tables import SCALE_TABLE_KINDS
from gleam_ms.evaluation.summary import layout_coverage_mean
from gleam_ms.evaluation.tables import details_table, main_table

__all__ = ["TABLE_KINDS"]


def _fmt_pct(digits: int) -> Callable[[float], str]:
    return lambda v: "-" if not math.isfinite(v) else f"{100 * v:.{digits}f}%"


def _fmt_num(digits: int, unit: str = "") -> Callable[[float], str]:
    return lambda v: "-" if not math.isfinite(v) else f"{v:.{digits}f}{unit}"


@dataclasses.dataclass(frozen=True)
class _Column:
    header: str
    metric: str
    """A key of ``summary["overall"]``; ``episodes`` is the episode count."""
    fmt: Callable[[float], str]

    def cell(self, folder: ResultFolder) -> str:
        if self.metric == "episodes":
            return str(folder.summary["num_episodes"])
        if self.metric == "coverage_2d":
            return self.fmt(layout_coverage_mean(folder.summary))
        return self.fmt(folder.summary["overall"][self.metric]["mean"])


_SHORT_COLUMNS = (
    _Column("2D coverage", "coverage_2d", _fmt_pct(1)), _Column("3D coverage", "coverage_3d", _fmt_pct(1)),
    _Column("AUC (of the target)", "auc", _fmt_pct(1)), _Column("Chamfer (2D)", "chamfer", _fmt_num(2, " m")),
    _Column("keyframes", "keyframes", _fmt_num(1)), _Column("collisions / ep.", "collisions", _fmt_num(2)),
    _Column("success", "success", _fmt_pct(1)))
_NOISE_COLUMNS = (
    _Column("episodes", "episodes", str), _Column("Cov. 2D", "coverage_2d", _fmt_pct(1)),
    _Column("AUC", "auc", _fmt_pct(1)), _Column("CD", "chamfer", _fmt_num(2, "m")),
    _Column("Cov. 3D", "coverage_3d", _fmt_pct(1)), _Column("collisions / ep.", "collisions", _fmt_num(2)),
    _Column("success", "success", _fmt_pct(0)))
_END_REASONS = ("budget", "stalled", "collision", "success", "stagnation", "unviable_goal")


_Rows = Sequence[tuple[str, ResultFolder]]
"""(row label, folder) of a table, in order."""


def _column_table(columns: Sequence[_Column], default_head: str) -> Callable[[_Rows, str], str]:
    def table(rows: _Rows, head: str = "") -> str:
        lines = [_row([head or default_head] + [c.header for c in columns]), "|" + "---|" * (len(columns) + 1)]
        lines += [_row([label] + [c.cell(folder) for c in columns]) for label, folder in rows]
        return "\n".join(lines) + "\n"
    return table


def _endings_table(rows: _Rows, head: str = "") -> str:
    """How the episodes ended (counts per ``end_reason``), rejected goals, episodes without a move, and episodes
    whose budget ran out with reachable frontiers left (``frontiers_left`` > 0; "-" for runs from before that
    column): those still had somewhere to go, and the stalled ones among them had stopped going there."""
    lines = [_row([head or "policy", "episodes", *_END_REASONS, "rejected goals / ep.", "no move",
                   "budget spent, frontiers left"]), "|" + "---|" * (len(_END_REASONS) + 5)]
    for label, folder in rows:
        reasons = Counter(r["end_reason"] for r in folder.episodes)
        # Success ends most episodes with frontiers left; what tells a stall is a spent budget with frontiers left.
        spent = [r for r in folder.episodes if r["end_reason"] in ("budget", "stalled")]
        counted = [r["frontiers_left"] for r in spent if r["frontiers_left"] != ""]
        left = str(sum(n > 0 for n in counted)) if len(counted) == len(spent) else "-"
        lines.append(_row([label, str(len(folder.episodes)), *(str(reasons[k]) for k in _END_REASONS),
                           f"{folder.summary['overall']['rejected_goals']['mean']:.1f}",
                           str(sum(r["keyframes"] == 0 for r in folder.episodes)), left]))
    return "\n".join(lines) + "\n"


def _summary_table(render: Callable[[Sequence[tuple[str, dict]]], str]) -> Callable[..., str]:
    def table(rows: _Rows, head: str = "") -> str:
        text = render([(label, folder.summary) for label, folder in rows])
        return text.replace("Exploration policy", head, 1) if head else text
    return table


TABLE_KINDS: dict[str, Callable[..., str]] = {
    "main": _summary_table(main_table),
    "details": _summary_table(details_table),
    "short": _column_table(_SHORT_COLUMNS, "policy"),
    "noise": _column_table(_NOISE_COLUMNS, "noise"),
    "endings": _endings_table,
    "paper": paper_main_table,
    "paper_noise": paper_noise_table,
    "paired": paired_table,
    **SCALE_TABLE_KINDS,
}
"""Marker kind -> table: ``main`` (the paper's main table, per scene group), ``details`` (episodes, 3D metrics,
keyframes, trajectory, collisions, success, wall time), ``short`` (the README's one-line-per-method table),
``noise`` (the noise-robustness table), ``endings`` (end reasons, rejected goals, episodes without a move),
``paper`` / ``paper_noise`` (ours beside the paper's main / noise table) and ``paired`` (every row against the
first), with paired standard errors (:mod:`gleam_ms.evaluation.paper_tables`); ``scale``, ``scale_procedural``
and ``scale_awkward`` (the 131-scene evaluation, with the oracle's bound: :mod:`gleam_ms.evaluation.scale_tables`)."""


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"
