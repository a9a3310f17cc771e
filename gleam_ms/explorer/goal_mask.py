"""Which cells of the egocentric action map a goal-cell policy may choose: the goals it can fly to safely.

A policy acting in ``goal_cell`` scores every cell of its 12.8 m egocentric map. Many of those goals are ones the
task's planner refuses (unknown or occupied cells, cells beyond the 20 m path limit), which under the paper's
protocol ends the episode, or ones it accepts along a path that grazes an obstacle the map has not resolved.
:func:`reachable_goal_mask` keeps the cells a frontier explorer would call safe to aim at
(:meth:`gleam_ms.explorer.planner.Planner.safe_reachable`: known free, the planner's clearance plus ``extra_clearance_m``
from obstacles and unknown cells, reachable within the path limit; the planner's own cells where that leaves
nothing), so a masked policy chooses only among goals it can reach. Of those it keeps, where any is left, the
goals whose path, as the task plans it, keeps the planner's clearance from unknown cells as well as from obstacles,
which keeps a far goal's path off geometry the map has not resolved; and of those, the goals that are not revisits
(:func:`revisits`: within 1 m of the agent or of a keyframe pose it has flown). It reads the agent's own map and pose
history only.
"""

from __future__ import annotations

from typing import Callable, Optional

import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.explorer.frame import EnvMapFrame
from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M, Planner
from gleam_ms.ops.egocentric import ego_cell_to_agent_offset
from gleam_ms.ops.frontier import approach_cells, frontier_mask
from gleam_ms.ops.navigation import decode_goal_cell

__all__ = ["ego_goal_cells", "reachable_goal_mask", "revisits", "REVISIT_RADIUS_M"]

REVISIT_RADIUS_M = 1.0
"""A goal closer than this to the agent or to a keyframe pose of its history is a revisit: the four cameras see
all round, so its views are ones the map already has."""


def ego_goal_cells(cfg: ExploreConfig, frame: EnvMapFrame, believed_xy: torch.Tensor,
                   believed_yaw: torch.Tensor) -> torch.Tensor:
    """(B, S * S, 2) long global-map cells of the goal each egocentric cell stands for (the task's decoding)."""
    b, n = believed_xy.shape[0], cfg.ego_map_size ** 2
    actions = torch.arange(n, device=believed_xy.device).repeat(b)
    xy = believed_xy.repeat_interleave(n, 0)
    yaw = believed_yaw.repeat_interleave(n, 0)
    goal_xy, _ = decode_goal_cell(actions, xy, yaw, cfg.ego_map_size, cfg.ego_cell_size_m)
    cells = torch.floor((goal_xy - frame.origin_xy.repeat_interleave(n, 0)) / cfg.map_cell_size_m).long()
    return cells.reshape(b, n, 2)


def revisits(cfg: ExploreConfig, relative_history: torch.Tensor, filled: torch.Tensor,
             radius_m: float = REVISIT_RADIUS_M) -> torch.Tensor:
    """(B, S * S) bool: the egocentric cells within ``radius_m`` of the agent or of one of its past keyframe poses,
    ``relative_history`` (B, K, 3) in the agent's frame (forward, left, yaw) with ``filled`` (B,) rows real."""
    size = cfg.ego_map_size
    index = torch.arange(size, device=relative_history.device, dtype=torch.float32)
    forward, left = ego_cell_to_agent_offset(index[:, None].expand(size, size), index[None].expand(size, size), size,
                                             cfg.ego_cell_size_m)
    cells = torch.stack([forward.reshape(-1), left.reshape(-1)], -1)  # (S * S, 2)
    k = relative_history.shape[1]
    real = torch.arange(k, device=relative_history.device)[None] < filled[:, None]
    poses = torch.cat([torch.zeros_like(relative_history[:, :1, :2]), relative_history[..., :2]], 1)  # the agent too
    real = torch.cat([torch.ones_like(real[:, :1]), real], 1)
    near = torch.cdist(cells[None].expand(len(poses), -1, -1), poses) < radius_m  # (B, S * S, K + 1)
    return (near & real[:, None]).any(-1)


def reachable_goal_mask(planner: Planner, frame: EnvMapFrame, believed_xy: torch.Tensor, believed_yaw: torch.Tensor,
                        extra_clearance_m: float = SAFE_EXTRA_CLEARANCE_M,
                        path_extra_clearance_m: float = 0.0,
                        revisited: Optional[torch.Tensor] = None) -> torch.Tensor:
    """(B, S * S) bool: the egocentric cells a goal-cell policy may choose (the module's rules, in this order).

    The safe goals, reachable within the path limit and not the agent's own cell; where none of them approaches a
    frontier the agent has not hovered by, also the safe cells near frontiers that the planner reaches along a clear
    path (beyond doorways too narrow for the safe rule). Of those, where any is left, the ones whose task path keeps the planner's clearance
    plus ``path_extra_clearance_m`` from obstacles and unknown cells; of those, where any is left, the ones outside
    ``revisited`` (B, S * S) bool (:func:`revisits`). An env with no such cell gets all True (its policy's choice
    is left alone)."""
    cfg = planner.cfg
    _, distance = planner.safe_reachable(extra_clearance_m, fall_back_to_planner=True)
    safe_goals = torch.isfinite(distance) & (distance > 0) & (distance <= cfg.max_path_length_m / cfg.map_cell_size_m)
    flown_clear = planner.goals_flown_clear(path_extra_clearance_m)
    near_frontier = approach_cells(frontier_mask(planner.state, cfg.frontier_variant),
                                   planner.inflation_cells(extra_clearance_m) + 1)
    at_goals = _goal_cell_reader(cfg, frame, planner.start, believed_xy, believed_yaw)
    mask = at_goals(safe_goals)
    fresh = ~revisited if revisited is not None else torch.ones_like(mask)
    approaches = (mask & at_goals(near_frontier) & fresh).any(1, keepdim=True)
    doorway_goals = planner.own_traversable(extra_clearance_m, unknown_is_obstacle=True) & flown_clear & near_frontier
    mask = mask | (~approaches & at_goals(doorway_goals))
    # A safe goal can still be flown to along a path that hugs unseen space, where unresolved geometry waits: prefer
    # the goals whose path, as the task plans it, keeps the planner's clearance from unknown cells as well as from
    # obstacles. (The goal set's extra clearance on the whole path too, FBE's rule, leaves a goal-cell policy
    # mostly near goals that add nothing: on the awkward set it ended most episodes by stagnation.)
    mask = _where_any_left(mask & at_goals(flown_clear), mask)
    if revisited is not None:
        # An arg-max whose best goal is a pose it has flown already loops there until the stagnation rule ends the
        # episode (seen on procedural houses: two poses several metres apart, alternated keyframe after keyframe).
        mask = _where_any_left(mask & ~revisited, mask)
    return mask | ~mask.any(1, keepdim=True)


def _goal_cell_reader(cfg: ExploreConfig, frame: EnvMapFrame, start: torch.Tensor, believed_xy: torch.Tensor,
                      believed_yaw: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """A function ``grid (B, H, W) bool -> (B, S * S) bool``: each egocentric cell's goal read on the global grid,
    False for goals off the grid and at the agent's own cell ``start`` (B, 2)."""
    cells = ego_goal_cells(cfg, frame, believed_xy, believed_yaw)
    h, w = frame.shape
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    rows, cols = cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)
    env_idx = torch.arange(believed_xy.shape[0], device=believed_xy.device)[:, None]
    elsewhere = inside & ((rows != start[:, None, 0]) | (cols != start[:, None, 1]))
    return lambda grid: elsewhere & grid[env_idx, rows, cols]


def _where_any_left(preferred: torch.Tensor, fallback: torch.Tensor) -> torch.Tensor:
    """``preferred`` (B, N) bool for the envs where it allows any cell, ``fallback`` for the others."""
    return torch.where(preferred.any(1, keepdim=True), preferred, fallback)
