"""Frontier-based exploration (Yamauchi 1997; the paper's "FBE"): fly to the nearest reachable frontier.

Everything is computed on the agent's *own* global map, batched over envs:

1. **Frontiers.** :func:`gleam_ms.frontier.frontier_mask` (free cells next to unknown ones), grouped with
   :func:`gleam_ms.frontier.frontier_clusters`; clusters smaller than ``min_cluster_cells`` are noise and
   ignored.
2. **Reachability.** The traversable cells are those the task's planner may use (known free, away from
   known obstacles by the drone radius) with ``margin_cells`` of extra clearance.
   :func:`gleam_ms.planning.geodesic_distance` from the agent gives the path length to every cell. A frontier
   cell is a *goal candidate* when it, or one of its 8 neighbours, is traversable and reachable (frontier
   cells hugging a wall are often inside the inflated obstacle while the cell next to them is not).
3. **Choice.** The goal is the candidate with the smallest geodesic distance, i.e. the nearest cell of the
   nearest reachable frontier cluster, skipping blacklisted cells and candidates closer than
   ``min_goal_distance_m`` (a frontier that close survived the keyframe just taken there: it cannot be seen
   from the navigable space, so it is blacklisted for good).
4. **Waypoint.** When the goal lies beyond the action range (``|forward|, |left| <= translation_range_m`` in
   the agent frame) or the path limit ``max_path_length_m``, the policy flies to the farthest cell of the
   geodesic path that is still within both.
5. **Blacklist.** When the task rejects a goal, a disc of ``blacklist_radius_m`` around the frontier cell
   aimed at is blacklisted for the rest of the episode.

With no candidate left the agent stays where it is (exploration of its own map is complete).
"""

from __future__ import annotations

import math
from typing import Any, Optional

import torch
import torch.nn.functional as F

from gleam_ms.frontier import frontier_clusters, frontier_mask
from gleam_ms.planning import geodesic_distance, shortest_path
from gleam_ms.policies.base import ExplorationPolicy, as_env_index, own_traversable, world_goal_to_action

__all__ = ["FrontierPolicy"]


def _disc(radius_cells: int, device) -> torch.Tensor:
    offsets = torch.arange(-radius_cells, radius_cells + 1, device=device)
    return (offsets[:, None] ** 2 + offsets[None, :] ** 2 <= radius_cells ** 2).float()


class FrontierPolicy(ExplorationPolicy):
    """Nearest-reachable-frontier exploration (see module doc for the algorithm)."""

    name = "fbe"

    def __init__(self, min_cluster_cells: int = 3, min_goal_distance_m: float = 0.5,
                 blacklist_radius_m: float = 0.5, margin_cells: int = 1, frontier_variant: str = "yamauchi",
                 seed: Optional[int] = None) -> None:
        super().__init__(seed)
        self.min_cluster_cells = int(min_cluster_cells)
        self.min_goal_distance_m = float(min_goal_distance_m)
        self.blacklist_radius_m = float(blacklist_radius_m)
        self.margin_cells = int(margin_cells)
        self.frontier_variant = frontier_variant
        self.blacklist: Optional[torch.Tensor] = None
        """(B, H, W) bool frontier cells never to aim at again in this episode."""
        self.target_cell: Optional[torch.Tensor] = None
        """(B, 2) long frontier cell aimed at by the last action, -1 when none."""
        self.waypoint_cell: Optional[torch.Tensor] = None
        """(B, 2) long cell the last action flew to, -1 when none (for inspection and tests)."""

    # ------------------------------------------------------------------ episodes
    def reset(self, env: Any, env_idx=None, seed: Optional[int] = None) -> None:
        super().reset(env, env_idx, seed)
        b, (h, w), device = env.num_envs, env.gt.shape, env.device
        if self.blacklist is None or env_idx is None or self.blacklist.shape != (b, h, w):
            self.blacklist = torch.zeros(b, h, w, dtype=torch.bool, device=device)
            self.target_cell = torch.full((b, 2), -1, dtype=torch.long, device=device)
            self.waypoint_cell = torch.full((b, 2), -1, dtype=torch.long, device=device)
            return
        idx = as_env_index(env_idx, b, device)
        self.blacklist[idx] = False
        self.target_cell[idx] = -1
        self.waypoint_cell[idx] = -1

    # ------------------------------------------------------------------ acting
    def act(self, obs: Any, env: Any) -> torch.Tensor:
        cfg, device = env.cfg, env.device
        state = env.map_state()
        b, h, w = state.shape
        if self.blacklist is None or self.blacklist.shape != (b, h, w):
            self.reset(env)
        env_ix = torch.arange(b, device=device)
        cell_m = cfg.map_cell_size_m

        # A goal the task refused (unreachable / too long / obstacle): never aim at that frontier again.
        rejected = (env.rejected_goal != 0) & (self.target_cell[:, 0] >= 0)
        if rejected.any():
            self._blacklist_around(self.target_cell, rejected, cell_m)

        traversable = own_traversable(env, self.margin_cells)
        start = env.agent_cells()
        distance = geodesic_distance(traversable, start, connectivity=cfg.path_connectivity)  # (B, H, W) cells

        frontier = frontier_mask(state, self.frontier_variant)
        clusters = frontier_clusters(frontier, connectivity=8, min_size=self.min_cluster_cells)
        in_cluster = clusters.labels > 0
        # Distance to a frontier cell = distance to it or to its nearest reachable 8-neighbour (+1 step).
        via_neighbour = -F.max_pool2d(-distance[:, None].masked_fill(torch.isinf(distance[:, None]), 1e9),
                                      kernel_size=3, stride=1, padding=1)[:, 0]
        via_neighbour = torch.where(via_neighbour >= 1e9, torch.full_like(via_neighbour, math.inf), via_neighbour + 1)
        reach = torch.minimum(distance, via_neighbour)

        too_close = in_cluster & (reach < self.min_goal_distance_m / cell_m)
        self.blacklist |= too_close  # survived the keyframe taken right next to it: unobservable
        candidate = in_cluster & ~self.blacklist & torch.isfinite(reach)
        cost = torch.where(candidate, reach, torch.full_like(reach, math.inf)).view(b, -1)
        best = cost.argmin(1)
        has_goal = torch.isfinite(cost[env_ix, best])
        target = torch.stack([best // w, best % w], -1)

        # The path is planned to the target itself when traversable, else to its best neighbour.
        goal_cell = self._reachable_cell_at(target, distance)
        waypoint = self._waypoint(env, traversable, distance, start, goal_cell, has_goal)
        waypoint = torch.where(has_goal[:, None], waypoint, start)
        self.target_cell = torch.where(has_goal[:, None], target, torch.full_like(target, -1))
        self.waypoint_cell = waypoint

        goal_xy = env.gt.origin_xy + (waypoint.float() + 0.5) * cell_m
        goal_xy = torch.where(has_goal[:, None], goal_xy, env.agent_xy)  # nothing left: stay exactly
        return world_goal_to_action(env, goal_xy)

    # ------------------------------------------------------------------ helpers
    def _blacklist_around(self, cells: torch.Tensor, which: torch.Tensor, cell_m: float) -> None:
        b, h, w = self.blacklist.shape
        r = max(int(round(self.blacklist_radius_m / cell_m)), 0)
        seeds = torch.zeros(b, 1, h, w, device=cells.device)
        ix = which.nonzero().flatten()
        seeds[ix, 0, cells[ix, 0].clamp(0, h - 1), cells[ix, 1].clamp(0, w - 1)] = 1.0
        if r > 0:
            seeds = F.conv2d(seeds, _disc(r, cells.device)[None, None], padding=r)
        self.blacklist |= seeds[:, 0] > 0.5

    @staticmethod
    def _reachable_cell_at(target: torch.Tensor, distance: torch.Tensor) -> torch.Tensor:
        """The reachable cell among ``target`` and its 8 neighbours with the smallest distance (B, 2)."""
        b, h, w = distance.shape
        offsets = torch.tensor([[0, 0], [-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]],
                               device=distance.device)
        cells = target[:, None, :] + offsets[None]  # (B, 9, 2)
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        env = torch.arange(b, device=distance.device)[:, None]
        d = distance[env, cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)]
        d = torch.where(inside, d, torch.full_like(d, math.inf))
        # Prefer the target itself on ties (offset 0 comes first; argmin returns the first minimum).
        d = torch.where(torch.arange(9, device=d.device)[None] == 0, d - 1e-3, d)
        return cells[torch.arange(b, device=d.device), d.argmin(1)]

    def _waypoint(self, env: Any, traversable: torch.Tensor, distance: torch.Tensor, start: torch.Tensor,
                  goal_cell: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """Farthest cell of the geodesic path to ``goal_cell`` within the action range and path limit (B, 2)."""
        cfg = env.cfg
        b, h, w = traversable.shape
        goal = torch.where(active[:, None], goal_cell, start)
        paths, lengths, _ = shortest_path(traversable, start, goal, connectivity=cfg.path_connectivity,
                                          distance=distance)
        if paths.shape[1] == 0:
            return start
        steps = paths.shape[1]
        valid = (torch.arange(steps, device=paths.device)[None] < lengths[:, None]) & (paths[..., 0] >= 0)
        centre = env.gt.origin_xy[:, None] + (paths.float() + 0.5) * cfg.map_cell_size_m  # (B, L, 2)
        delta = centre - env.agent_xy[:, None]
        c, s = torch.cos(env.agent_yaw)[:, None], torch.sin(env.agent_yaw)[:, None]
        forward = c * delta[..., 0] + s * delta[..., 1]
        left = -s * delta[..., 0] + c * delta[..., 1]
        env_ix = torch.arange(b, device=paths.device)[:, None]
        along = distance[env_ix, paths[..., 0].clamp(0, h - 1), paths[..., 1].clamp(0, w - 1)]
        limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
        within = (forward.abs() <= limit) & (left.abs() <= limit) & \
            (along <= cfg.max_path_length_m / cfg.map_cell_size_m - 1.0) & valid
        # First cell that leaves the range (or the end of the path), minus one.
        leaves = ~within
        first_out = torch.where(leaves.any(1), leaves.float().argmax(1), torch.full_like(lengths, steps))
        last_in = (first_out - 1).clamp(min=0)
        return paths[torch.arange(b, device=paths.device), last_in]
