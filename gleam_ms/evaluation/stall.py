"""The "stalled" ending: an episode that spent its budget parked while the building still had reachable frontiers.

A policy that stays where it is while frontiers it could reach remain is a defect, not a finished exploration. The
evaluator counts such an episode as ``end_reason = "stalled"`` when all three hold at the end of the budget:

1. the budget, at least :data:`STALL_WINDOW_KEYFRAMES` keyframes, was spent (no success, collision or other
   termination);
2. it flew less than :data:`STALL_FLIGHT_M` in its last :data:`STALL_WINDOW_KEYFRAMES` keyframes;
3. the agent's map has a reachable frontier (``episodes.csv``'s ``frontiers_left`` counts its cells at every ending): a frontier cluster (free cells next to unknown ones, by the task's
   rule, at least :data:`MIN_FRONTIER_CELLS`) one of whose unknown neighbours is a ground-truth navigable cell
   of the component the agent is in. Such a cell is space the drone can fly to (the ground truth says so) and
   has not seen, so the frontier is neither an artefact inside furniture nor beyond the building's fence.

The ground truth is read here for scoring only; no policy sees it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np
from scipy import ndimage

from gleam_ms.core.constants import UNKNOWN
from gleam_ms.ops.frontier import frontier_clusters, frontier_mask

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

STALL_WINDOW_KEYFRAMES = 20
"""Keyframes at the end of the budget over which the flight is measured."""
STALL_FLIGHT_M = 2.0
"""Less flight than this over the window counts as parked."""
MIN_FRONTIER_CELLS = 3
"""Frontier clusters smaller than this are mapping noise (FBE's ``min_cluster_cells``)."""

_N4 = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool)


def reachable_frontier_cells(env: "GleamExploreEnv", b: int) -> int:
    """Number of frontier cells of env ``b``'s map that border unseen navigable space of the agent's component."""
    gt = env.scene_ground_truths()[b]
    h, w = gt.shape
    state = env.map_state()[b : b + 1, :h, :w]
    clusters = frontier_clusters(frontier_mask(state, env.cfg.frontier_variant), connectivity=8,
                                 min_size=MIN_FRONTIER_CELLS)
    frontier = (clusters.labels[0] > 0).cpu().numpy()
    if not frontier.any():
        return 0
    component = _agent_component(gt.navigable, env.agent_cells()[b].cpu().numpy())
    unseen = component & (state[0] == UNKNOWN).cpu().numpy()
    return int((frontier & ndimage.binary_dilation(unseen, structure=_N4)).sum())


def _agent_component(navigable: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """(H, W) bool the navigable component holding ``cell`` (or the nearest navigable cell to it)."""
    labels, count = ndimage.label(navigable)
    if count == 0:
        return np.zeros_like(navigable)
    i, j = (int(np.clip(cell[0], 0, navigable.shape[0] - 1)), int(np.clip(cell[1], 0, navigable.shape[1] - 1)))
    if labels[i, j] == 0:
        cells = np.argwhere(labels > 0)
        i, j = cells[np.argmin(((cells - [i, j]) ** 2).sum(1))]
    return labels == labels[i, j]


def flown_in_window(trajectory_lengths: Sequence[float], window: int = STALL_WINDOW_KEYFRAMES) -> float:
    """Metres flown over the last ``window`` keyframes of a per-keyframe cumulative trajectory length."""
    values = list(trajectory_lengths)
    if not values:
        return 0.0
    return float(values[-1] - values[max(len(values) - 1 - window, 0)])


def stall_reason(reason: str, frontiers_left: int, trajectory_lengths: Sequence[float]) -> str:
    """``"stalled"`` for a ``"budget"`` ending that flew less than :data:`STALL_FLIGHT_M` over the window with
    ``frontiers_left`` (:func:`reachable_frontier_cells`) > 0; else ``reason`` unchanged."""
    long_enough = len(trajectory_lengths) > STALL_WINDOW_KEYFRAMES  # a budget shorter than the window never stalls
    if reason == "budget" and long_enough and frontiers_left > 0 and flown_in_window(trajectory_lengths) < STALL_FLIGHT_M:
        return "stalled"
    return reason


__all__ = ["STALL_WINDOW_KEYFRAMES", "STALL_FLIGHT_M", "MIN_FRONTIER_CELLS", "reachable_frontier_cells",
           "flown_in_window", "stall_reason"]
