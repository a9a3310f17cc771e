"""Tables that put our result folders beside the paper's numbers: the main table (kind ``paper``) and the noise
table (kind ``paper_noise``), with paired standard errors of the differences that the paper's claims rest on.

Rows of one table share start poses (the publisher checks it), so episode ``(scene, episode)`` of one row and
of another start alike; a difference is taken per such pair and its standard error is ``std / sqrt(n)`` of
the paired differences. A gap smaller than two of its standard errors is called "within noise".
"""

from __future__ import annotations

import math
from typing import Any, Callable, Optional, Sequence

import numpy as np

from gleam_ms.evaluation.paper_numbers import PAPER_MAIN, paper_method, paper_noise_row
from gleam_ms.evaluation.settings import effective_config
from gleam_ms.evaluation.summary import layout_coverage_mean

__all__ = ["noise_setting", "paired_difference", "paired_table", "paper_main_table", "paper_noise_table", "WITHIN_NOISE_SE"]

WITHIN_NOISE_SE = 2.0
"""A paired gap below this many standard errors is "within noise"."""

Rows = Sequence[tuple[str, Any]]
"""(label, result folder with ``summary`` and ``episodes``), in table order."""


def _by_episode(folder: Any) -> dict[tuple[str, int], dict]:
    return {(r["scene"], int(r["episode"])): r for r in folder.episodes}


def paired_difference(a: Any, b: Any, metric: str,
                      subset: Optional[Callable[[dict], bool]] = None) -> tuple[float, float, int]:
    """Mean and standard error of ``a - b`` in ``metric`` over the episodes both folders ran, and their number.

    With ``subset`` (a predicate on ``a``'s row), the differences outside it count as zero: the part of the
    mean gap that those episodes carry (the parts of a split add up to the whole).
    """
    rows_a, rows_b = _by_episode(a), _by_episode(b)
    keys = sorted(set(rows_a) & set(rows_b))
    diffs = np.array([float(rows_a[k][metric]) - float(rows_b[k][metric]) for k in keys], np.float64)
    if subset is not None:
        diffs = np.where([subset(rows_a[k]) for k in keys], diffs, 0.0)
    n = len(diffs)
    if n == 0:
        return float("nan"), float("nan"), 0
    se = float(diffs.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    return float(diffs.mean()), se, n


def _pct(v: float, digits: int = 1) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.{digits}f}%"


def _gap(mean: float, se: float) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{100 * mean:+.1f} ± {100 * se:.1f}" if math.isfinite(se) else f"{100 * mean:+.1f}"


def _within_noise(mean: float, se: float) -> bool:
    return math.isfinite(se) and abs(mean) < WITHIN_NOISE_SE * se


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def _mean(folder: Any, metric: str) -> float:
    return folder.summary["overall"].get(metric, {}).get("mean", float("nan"))


def _ordering(ours: tuple[float, float], paper_gap: Optional[float]) -> str:
    """How the gap to the row above compares with the paper's: same sign, within our noise, or reversed."""
    mean, se = ours
    if paper_gap is None or not math.isfinite(mean):
        return "-"
    if _within_noise(mean, se):
        return "within noise" + (" (paper: ~)" if abs(paper_gap) < 0.01 else "")
    return "agrees" if (mean > 0) == (paper_gap > 0) else "reversed"


def paper_main_table(rows: Rows, head: str = "") -> str:
    """The paper's main table beside ours: per row our 3D and 2D coverage, AUC, 3D Chamfer, keyframes and
    success; the paper's coverage, AUC and CD for the method the label names (its first word, e.g. "FBE");
    the 3D coverage gap to the row above, paired, with its standard error; the paper's gap between the same
    two methods; and whether the ordering agrees. List the rows in the paper's order (Random first)."""
    header = [head or "policy", "episodes", "3D cov.", "2D cov.", "AUC", "CD 3D", "keyframes", "success",
              "paper cov.", "paper AUC", "paper CD", "3D gap to row above (paired ± SE)", "paper gap", "ordering"]
    lines = [_row(header), "|" + "---|" * len(header)]
    above: Optional[tuple[str, Any]] = None
    for label, folder in rows:
        method = paper_method(label)
        paper = PAPER_MAIN.get(method) if method else None
        gap, paper_gap = (float("nan"), float("nan")), None
        if above is not None:
            mean, se, _ = paired_difference(folder, above[1], "coverage_3d")
            gap = (mean, se)
            above_method = paper_method(above[0])
            if paper is not None and above_method in PAPER_MAIN:
                paper_gap = paper.coverage - PAPER_MAIN[above_method].coverage
        lines.append(_row([
            label, str(folder.summary["num_episodes"]), _pct(_mean(folder, "coverage_3d")),
            _pct(layout_coverage_mean(folder.summary)), _pct(_mean(folder, "auc")),
            f"{_mean(folder, 'chamfer_3d'):.2f} m", f"{_mean(folder, 'keyframes'):.1f}",
            _pct(_mean(folder, "success"), 0),
            _pct(paper.coverage) if paper else "-", _pct(paper.auc) if paper else "-",
            f"{paper.chamfer_m:.2f} m" if paper else "-",
            _gap(*gap), "-" if paper_gap is None else f"{100 * paper_gap:+.1f}", _ordering(gap, paper_gap),
        ]))
        above = (label, folder)
    return "\n".join(lines) + "\n"


def noise_setting(settings: dict) -> tuple[float, bool, float, str]:
    """(pose sigma m, per-step, depth sigma m, noise model) of a run's ``summary["settings"]``
    (:func:`gleam_ms.evaluation.settings.effective_config`)."""
    cfg = effective_config(settings)
    return (float(cfg["pose_noise_std_m"]), cfg["pose_noise_mode"] == "per-step", float(cfg["depth_noise_std_m"]),
            cfg["pose_noise_model"])


def _noise_setting(folder: Any) -> tuple[float, bool, float, str]:
    return noise_setting(folder.summary["settings"])


def _noiseless_partner(folder: Any, rows: Rows) -> Optional[Any]:
    """The row of the same policy (and action sampling and goal masking) without noise."""
    s = folder.summary["settings"]
    for _, other in rows:
        o = other.summary["settings"]
        pose, _, depth, _ = _noise_setting(other)
        same_policy = all(o.get(k) == s.get(k) for k in ("policy", "stochastic", "goal_mask"))
        if pose == 0 and depth == 0 and same_policy:
            return other
    return None


def paper_noise_table(rows: Rows, head: str = "") -> str:
    """The noise table: per row its setting (pose sigma, cumulative or per-step "*", depth sigma, model), 3D
    and 2D coverage, CD, keyframes, trajectory length, the episodes a collision ended; the 3D coverage lost
    against the same policy without noise (a row of the table), paired with its standard error, split into
    the part carried by the episodes that a collision ended and the rest (worse decisions, earlier
    stagnation); and the paper's GLEAM row for the same setting with its loss."""
    header = [head or "policy", "pose σ (m)", "depth σ (m)", "model", "episodes", "3D cov.", "2D cov.", "CD 3D",
              "keyframes", "traj. (m)", "collision ends", "3D loss (paired ± SE)", "of it: collision ends",
              "of it: the rest", "paper cov. (GLEAM)", "paper loss"]
    lines = [_row(header), "|" + "---|" * len(header)]
    paper_clean = paper_noise_row(0.0, False, 0.0)
    for label, folder in rows:
        pose, per_step, depth, model = _noise_setting(folder)
        noisy = pose > 0 or depth > 0
        collisions = sum(r.get("end_reason") == "collision" for r in folder.episodes)
        loss = collision_part = rest = "-"
        clean = _noiseless_partner(folder, rows) if noisy else None
        if clean is not None:
            mean, se, _ = paired_difference(clean, folder, "coverage_3d")
            by_collision = _subset_loss(clean, folder, lambda r: r.get("end_reason") == "collision")
            loss, collision_part, rest = _gap(mean, se), _gap(*by_collision), _gap(mean - by_collision[0], float("nan"))
        paper = paper_noise_row(pose, per_step, depth)
        lines.append(_row([
            label, f"{pose:g}{'*' if per_step and pose > 0 else ''}", f"{depth:g}", model if noisy else "-",
            str(folder.summary["num_episodes"]), _pct(_mean(folder, "coverage_3d")), _pct(layout_coverage_mean(folder.summary)),
            f"{_mean(folder, 'chamfer_3d'):.2f} m", f"{_mean(folder, 'keyframes'):.1f}",
            f"{_mean(folder, 'trajectory_length'):.1f}", str(collisions), loss, collision_part, rest,
            _pct(paper.coverage) if paper else "-",
            f"{100 * (paper_clean.coverage - paper.coverage):+.1f}" if paper and noisy else "-",
        ]))
    return "\n".join(lines) + "\n"


def _subset_loss(clean: Any, noisy: Any, predicate: Callable[[dict], bool]) -> tuple[float, float]:
    """The part of the mean loss ``clean - noisy`` that the noisy episodes matching ``predicate`` carry."""
    noisy_rows = _by_episode(noisy)

    def in_subset(clean_row: dict) -> bool:
        return predicate(noisy_rows[(clean_row["scene"], int(clean_row["episode"]))])

    mean, se, _ = paired_difference(clean, noisy, "coverage_3d", subset=in_subset)
    return mean, se


def paired_table(rows: Rows, head: str = "") -> str:
    """Every row against the first (the reference, e.g. FBE): 3D and 2D coverage, the paired gaps to the reference
    with their standard errors, whether each 3D gap is within noise, and how the episodes ended. When a row ran the
    privileged oracle, a last column gives the share of the reference's 3D gap to the oracle that each row closes,
    ``(row - reference) / (oracle - reference)`` (:mod:`gleam_ms.evaluation.scale_tables`), and the oracle's label
    says it is privileged."""
    from gleam_ms.evaluation.scale_tables import gap_closed, privileged_label, ran_oracle

    oracle = next((folder for _, folder in rows if ran_oracle(folder)), None)
    header = [head or "policy", "episodes", "3D cov.", "2D cov.", "3D gap (paired ± SE)", "2D gap (paired ± SE)",
              "3D gap within noise", "success / collision / stagnation / rejected-goal ends"]
    if oracle is not None:
        header.append("share of the 3D gap to the oracle closed")
    lines = [_row(header), "|" + "---|" * len(header)]
    reference = rows[0][1] if rows else None
    for k, (label, folder) in enumerate(rows):
        gap3 = gap2 = "-"
        noise = "-"
        if k > 0:
            m3, se3, _ = paired_difference(folder, reference, "coverage_3d")
            m2, se2, _ = paired_difference(folder, reference, "coverage_2d")
            gap3, gap2 = _gap(m3, se3), _gap(m2, se2)
            noise = "yes" if _within_noise(m3, se3) else "no"
        ends = [sum(r.get("end_reason") == e for r in folder.episodes)
                for e in ("success", "collision", "stagnation", "unviable_goal")]
        cells = [privileged_label(label, folder), str(folder.summary["num_episodes"]),
                 _pct(_mean(folder, "coverage_3d")), _pct(layout_coverage_mean(folder.summary)), gap3, gap2, noise,
                 " / ".join(str(n) for n in ends)]
        if oracle is not None:
            cells.append("(bound)" if folder is oracle else "-" if k == 0 else
                         gap_closed(folder, reference, oracle, "coverage_3d"))
        lines.append(_row(cells))
    return "\n".join(lines) + "\n"
