"""From the ANS / OccAnt global policy's long-term goal to the task's action, and the maps that policy reads.

The global policy picks a cell of the G x G grid (:mod:`gleam_ms.policies.global_map`); the goal is the safely
reachable map cell of that block nearest its centre, or the one nearest the block where it has none
(:func:`~gleam_ms.policies.global_map.goal_cell_in_block`). The task's action reaches ``translation_range_m``
(6.4 m) and its planner ``max_path_length_m``, while a long-term goal may lie anywhere on the map, so a farther
goal is approached along the shortest safe path: the action is the farthest cell of that path within reach whose
task path stays safe. This is the analytic local planner ANS pairs its global policy with, re-planned every
keyframe. The evaluated policy (:class:`gleam_ms.policies.ans.ANSPolicy`) and the training env
(:class:`gleam_ms.rl.global_goal_env.GlobalGoalEnv`) both decode goals here.
"""

from __future__ import annotations

from typing import Any, Callable

import torch

from gleam_ms.ops.planning import shortest_path
from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import frontier_targets, world_goal_to_action
from gleam_ms.policies.global_map import GlobalGrid, goal_cell_in_block

__all__ = ["MapSource", "observed_map", "AnticipatedMap", "path_waypoints", "global_goal_action"]

MapSource = Callable[[Any], torch.Tensor]
"""``view -> (B, H, W) uint8`` map codes the global policy reads."""


def observed_map(view: ExplorerView) -> torch.Tensor:
    """ANS's map: the agent's own global map."""
    return view.map_state()


class AnticipatedMap:
    """OccAnt's map: the observed map with unknown cells near the agent filled by an anticipation model.

    Args:
        path: weights file for :func:`gleam_ms.predictors.occupancy_net.load_predictors` (the first model
            of the file is used).
        threshold: occupancy probability above which an anticipated cell is OCCUPIED.
    """

    def __init__(self, path: str, threshold: float = 0.5) -> None:
        from gleam_ms.predictors.occupancy_net import load_predictors

        self.path = str(path)
        self.threshold = float(threshold)
        self.model = load_predictors(self.path)[0]
        self.model.eval()

    def __call__(self, view: ExplorerView) -> torch.Tensor:
        from gleam_ms.predictors.occupancy_net import anticipate_global_map

        with torch.no_grad():
            return anticipate_global_map(view, self.model, threshold=self.threshold)


def path_waypoints(view: ExplorerView, goal: torch.Tensor, traversable: torch.Tensor, distance: torch.Tensor,
                   count: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    """Waypoint candidates on the shortest ``traversable`` path to ``goal`` (B, 2), farthest first.

    The first is the farthest path cell within the action's reach (``|forward|, |left| <=
    translation_range_m`` minus half a cell) and the path limit; the others are nearer cells of the same path,
    evenly spaced down to its first step. ``distance``: the geodesic distance from the agents on ``traversable``.

    Returns:
        (B, count, 2) long cells and (B, count) bool which exist (none where ``goal`` is unreachable).
    """
    cfg = view.cfg
    b, h, w = traversable.shape
    start = view.believed_cells()
    env_ix = torch.arange(b, device=goal.device)
    paths, lengths, _ = shortest_path(traversable, start, goal, connectivity=cfg.path_connectivity, distance=distance)
    if paths.shape[1] < 2:
        return start[:, None].expand(b, count, 2), torch.zeros(b, count, dtype=torch.bool, device=goal.device)
    on_path = (torch.arange(paths.shape[1], device=goal.device)[None] < lengths[:, None]) & (paths[..., 0] >= 0)
    cells = paths.clamp(min=0)
    delta = view.frame.origin_xy[:, None] + (cells.float() + 0.5) * cfg.map_cell_size_m - view.believed_xy[:, None]
    c, s = torch.cos(view.believed_yaw)[:, None], torch.sin(view.believed_yaw)[:, None]
    forward, left = c * delta[..., 0] + s * delta[..., 1], -s * delta[..., 0] + c * delta[..., 1]
    along = distance[env_ix[:, None], cells[..., 0], cells[..., 1]]
    limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
    within = on_path & (forward.abs() <= limit) & (left.abs() <= limit) & \
        (along <= cfg.max_path_length_m / cfg.map_cell_size_m - 1.0)
    leaves = on_path & ~within  # the path's prefix up to its first cell out of reach
    last_in = (torch.where(leaves.any(1), leaves.float().argmax(1), lengths) - 1).clamp(min=0)
    fraction = torch.linspace(1.0, 0.0, count, device=goal.device)
    index = (1 + torch.round(fraction[None] * (last_in[:, None] - 1).clamp(min=0).float())).long()
    return cells[env_ix[:, None], index], (last_in[:, None] >= 1).expand(b, count)


def global_goal_action(view: ExplorerView, action: torch.Tensor, grid: GlobalGrid,
                       extra_clearance_m: float = SAFE_EXTRA_CLEARANCE_M) -> torch.Tensor:
    """The inner env's action for grid cell ``action`` (B,).

    Safety follows FBE's rule: goals and waypoints live on known-free cells kept the planner's clearance
    plus ``extra_clearance_m`` (FBE's 0.1 m) from known obstacles *and* unknown cells (an unknown cell next to free space is often a wall the cameras
    have not seen; the task checks collisions against the real scene), relaxed to the planner's own cells
    where that leaves the agent boxed in, or where the safe cells reach no frontier (a doorway hemmed in by unknown
    cells: then the planner's cells, :meth:`~gleam_ms.explorer.planner.Planner.safe_reachable`). The goal is the reachable cell of the chosen block nearest its
    centre, or the reachable cell nearest the block (:func:`~gleam_ms.policies.global_map.goal_cell_in_block`);
    the action is the farthest waypoint towards it whose path, as the task will plan it, stays safe.
    """
    planner = view.planner()
    frontiers = frontier_targets(view, planner.inflation_cells(extra_clearance_m) + 1)
    safe, distance = planner.safe_reachable(extra_clearance_m, fall_back_to_planner=True, targets=frontiers)
    reachable = safe & torch.isfinite(distance)
    goal = goal_cell_in_block(torch.as_tensor(action, device=safe.device), reachable, grid)
    h, w = safe.shape[1:]
    inside = (goal[:, 0] >= 0) & (goal[:, 0] < h) & (goal[:, 1] >= 0) & (goal[:, 1] < w)
    clamped = torch.stack([goal[:, 0].clamp(0, h - 1), goal[:, 1].clamp(0, w - 1)], -1)
    candidates, valid = path_waypoints(view, clamped, safe, distance)
    waypoint, found, _ = planner.first_safe_goal(candidates, valid & inside[:, None], safe)
    # No safe waypoint: the farthest candidate if there is one, else the goal, for the task to judge.
    fallback = torch.where((valid[:, 0] & inside)[:, None], candidates[:, 0], goal)
    waypoint = torch.where(found[:, None], waypoint, fallback)
    goal_xy = view.frame.origin_xy + (waypoint.float() + 0.5) * view.cfg.map_cell_size_m
    return world_goal_to_action(view, goal_xy)
