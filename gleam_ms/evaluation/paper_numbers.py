"""The GLEAM paper's published numbers (ICCV 2025), for the tables that put ours beside them.

Main table ("overall" column, 128 test scenes of GLEAM-Bench, 10 episodes each): coverage, AUC of coverage
and Chamfer distance per method. Noise table ("noise_infer"): GLEAM under pose and depth noise, keyed by
(pose sigma, per-step, depth sigma) as the table lists them (read as standard deviations in metres:
docs/evaluation.md, "Noise units").
"""

from __future__ import annotations

from typing import NamedTuple, Optional

__all__ = ["PaperRow", "PAPER_MAIN", "PAPER_ORDER", "PAPER_NOISE", "paper_method", "paper_noise_row"]


class PaperRow(NamedTuple):
    coverage: float
    auc: float
    chamfer_m: float
    keyframes: Optional[float] = None
    trajectory_m: Optional[float] = None


PAPER_MAIN: dict[str, PaperRow] = {
    "Random": PaperRow(0.3141, 0.2758, 2.15),
    "Vacuum": PaperRow(0.4296, 0.3589, 1.67),
    "FBE": PaperRow(0.5680, 0.4507, 0.94),
    "UPEN": PaperRow(0.4965, 0.4298, 1.38),
    "ANM": PaperRow(0.5701, 0.4956, 1.02),
    "ANS": PaperRow(0.4886, 0.4198, 1.39),
    "OccAnt": PaperRow(0.5361, 0.4603, 1.16),
    "GLEAM": PaperRow(0.6650, 0.5763, 0.80),
}
"""Main table, overall: method -> (coverage, AUC, CD)."""

PAPER_ORDER = ("Random", "Vacuum", "ANS", "UPEN", "OccAnt", "FBE", "ANM", "GLEAM")
"""The paper's ranking by coverage, lowest first (ANS ~ UPEN and FBE ~ ANM are within 1 point)."""

PAPER_NOISE: dict[tuple[float, bool, float], PaperRow] = {
    (0.0, False, 0.0): PaperRow(0.6650, 0.5763, 0.80, 29.57, 54.51),
    (0.1, False, 0.0): PaperRow(0.6327, 0.5441, 0.86, 28.27, 41.63),
    (0.3, False, 0.0): PaperRow(0.6073, 0.5211, 0.92, 24.95, 35.71),
    (0.5, False, 0.0): PaperRow(0.5559, 0.4824, 0.99, 20.31, 22.79),
    (0.1, True, 0.0): PaperRow(0.6618, 0.5662, 0.76, 30.69, 49.36),
    (0.5, True, 0.0): PaperRow(0.5854, 0.5053, 0.95, 23.61, 38.51),
    (0.0, False, 0.05): PaperRow(0.6494, 0.5531, 0.82, 30.44, 45.05),
    (0.0, False, 0.1): PaperRow(0.6021, 0.5109, 0.96, 29.21, 36.78),
    (0.0, False, 0.2): PaperRow(0.5477, 0.4630, 1.13, 27.51, 27.21),
    (0.1, False, 0.05): PaperRow(0.6044, 0.5176, 0.91, 28.20, 36.62),
    (0.3, False, 0.1): PaperRow(0.5403, 0.4721, 1.09, 24.74, 24.33),
    (0.5, False, 0.1): PaperRow(0.5136, 0.4432, 1.17, 20.94, 20.56),
}
"""Noise table, GLEAM: (pose sigma m, per-step, depth sigma m) -> (Cov., AUC, CD, KF, TL)."""


def paper_method(label: str) -> Optional[str]:
    """The paper's method a table row stands for: the first word of its label ("GLEAM, sampled" -> "GLEAM")."""
    word = label.replace(",", " ").split()[0] if label.strip() else ""
    return word if word in PAPER_MAIN else None


def paper_noise_row(pose_sigma: float, per_step: bool, depth_sigma: float) -> Optional[PaperRow]:
    """The paper's GLEAM row for a noise setting; None where the paper has none (e.g. per-step at 0.3)."""
    key = (round(float(pose_sigma), 3), bool(per_step) and pose_sigma > 0, round(float(depth_sigma), 3))
    return PAPER_NOISE.get(key)
