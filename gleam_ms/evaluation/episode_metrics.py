"""The numbers of one episode: AUC of its coverage curve, 2D / 3D Chamfer distances, end reason."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import torch

from gleam_ms.ops.metrics import auc as metrics_auc

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv


def area_under_curve(curve: Sequence[float], budget: int, count_start_keyframe: bool = False,
                     drop_last_gain: bool = False) -> float:
    """AUC: mean coverage over the ``budget`` keyframes, the curve held after the episode ends.

    ``curve[k]`` is the coverage after k steps (``curve[0]`` after the start keyframe); a curve shorter than
    the budget (an episode that ended early) is extended with its last value.

    Args:
        curve: coverage after 0, 1, ... steps.
        budget: keyframes of the budget.
        count_start_keyframe: False (gleam-ms): the start is free, the mean runs over ``curve[1 .. budget]``;
            True (paper, reference): the start is the first of the budget's keyframes, the mean runs over
            ``curve[0 .. budget - 1]`` (the reference's ``(1/50) sum_k (50 - k) delta_k``).
        drop_last_gain: the last step's coverage gain does not count (the reference's AUC for an episode that
            ended in a collision).

    Uses ``gleam_ms.ops.metrics.auc`` so the benchmark and the training monitor agree.
    """
    values = np.asarray(curve, np.float64)
    if values.size == 0:
        raise ValueError("empty coverage curve")
    if drop_last_gain and values.size > 1:
        values = np.concatenate([values[:-1], values[-2:-1]])
    first = 0 if count_start_keyframe else 1
    held = np.full(budget + first, values[-1])
    held[: min(len(values), budget + first)] = values[: budget + first]
    return float(metrics_auc(torch.as_tensor(held[first:], dtype=torch.float64)[None], budget=budget)[0])


def episode_auc(curve: Sequence[float], budget: int, cfg: Any, end_reason: str) -> float:
    """The AUC of one episode as the env's ``ExploreConfig`` (``count_start_keyframe``, ``auc_definition``) defines it."""
    return area_under_curve(curve, budget, count_start_keyframe=cfg.count_start_keyframe,
                            drop_last_gain=cfg.auc_definition == "reference" and end_reason == "collision")


def _chamfer(reference: torch.Tensor, observed: torch.Tensor, kd_tree_above_pairs: int = 50_000_000) -> float:
    """Mono-directional Chamfer distance reference -> observed (mean nearest-neighbour distance, metres).

    :func:`gleam_ms.ops.metrics.chamfer_distance` (brute force, chunked) for small sets; for large ones (3D:
    100k GT points x tens of thousands of voxels) the same exact quantity from a KD-tree, which is
    seconds faster per episode on a CPU. NaN when nothing was observed (the reference code crashes there).
    """
    if reference.shape[0] == 0 or observed.shape[0] == 0:
        return float("nan")
    if reference.shape[0] * observed.shape[0] <= kd_tree_above_pairs:
        from gleam_ms.ops.metrics import chamfer_distance

        return float(chamfer_distance(reference.float(), observed.float().to(reference.device)))
    from scipy.spatial import cKDTree

    tree = cKDTree(observed.detach().cpu().double().numpy())
    distances, _ = tree.query(reference.detach().cpu().double().numpy(), k=1)
    return float(distances.mean())


def episode_chamfer(env: "GleamExploreEnv", b: int) -> tuple[float, float]:
    """(2D, 3D) Chamfer distances of env ``b``'s current maps (metres).

    2D: GT layout cell centres -> centres of the cells the agent's map holds as occupied.
    3D: GT surface points -> centres of the voxels the agent's (possibly noisy) images hit.
    """
    from gleam_ms.core.constants import OCCUPIED

    cell = env.cfg.map_cell_size_m
    origin = env.gt.origin_xy[b]
    layout = torch.nonzero(env.gt.layout[b]).float()
    occupied = torch.nonzero(env.observed_map_state()[b] == OCCUPIED).float()
    cd_2d = _chamfer(origin + (layout + 0.5) * cell, origin + (occupied + 0.5) * cell)
    gt_points = env.surface_coverage.surface_points(b)
    seen = env.surface_reconstruction.observed_voxel_centres(b)  # the noisy inputs' voxels under "observation"
    cd_3d = _chamfer(gt_points, seen)
    return cd_2d, cd_3d


def final_metrics(env: "GleamExploreEnv", info: dict, i: int, curve: list[float], collisions: int, rejected: int,
                   ended: bool, trajectory_lengths: Sequence[float] = ()) -> dict:
    """Env ``i``'s ``episodes.csv`` metrics at its end; ``trajectory_lengths`` (cumulative metres after each
    keyframe) tells a budget ending that parked with reachable frontiers left ("stalled",
    :mod:`gleam_ms.evaluation.stall`)."""
    from gleam_ms.evaluation.stall import reachable_frontier_cells, stall_reason

    cd_2d, cd_3d = episode_chamfer(env, i)
    frontiers_left = reachable_frontier_cells(env, i)
    success = bool(info["success"][i])
    if bool(info["collision"][i]) and bool(info["fail"][i]):
        reason = "collision"
    elif bool(info["unviable_goal"][i]):
        reason = "unviable_goal"
    elif bool(info.get("stagnated", torch.zeros(env.num_envs, dtype=torch.bool))[i]):
        reason = "stagnation"
    elif success:
        reason = "success"
    else:
        reason = stall_reason("budget", frontiers_left, trajectory_lengths)
    return dict(coverage=float(info["coverage"][i]), coverage_3d=float(info["coverage_3d"][i]),
                coverage_2d=float(info["coverage_2d"][i]), chamfer=cd_2d,
                chamfer_3d=cd_3d, keyframes=int(info["keyframes"][i]),
                trajectory_length=float(info["trajectory_length"][i]), collisions=int(collisions),
                rejected_goals=int(rejected), success=success, end_reason=reason, frontiers_left=frontiers_left,
                curve=np.asarray(curve))
