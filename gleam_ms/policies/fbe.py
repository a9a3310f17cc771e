"""Frontier-based exploration (Yamauchi 1997; the paper's "FBE"): fly to the nearest reachable frontier.

Everything is computed on the agent's *own* global map, batched over envs:

1. **Frontiers.** :func:`gleam_ms.ops.frontier.frontier_mask` (free cells next to unknown ones), grouped with
   :func:`gleam_ms.ops.frontier.frontier_clusters`; clusters smaller than ``min_cluster_cells`` are noise and
   ignored.
2. **Safe cells.** Known-free cells farther than the task planner's clearance (drone radius + planning
   margin) plus ``extra_clearance_m`` (0.1 m) from known obstacles *and from unknown cells*. The task's
   planner only keeps clear of known obstacles, but the unknown cells a frontier borders are often
   obstacles the cameras have not seen yet, and the collision check uses the real scene: flying onto a
   frontier cell would end many episodes. The extra clearance keeps the agent from ending a move so
   close to a wall seen only afterwards that the planner's inflation boxes it in. (When these rules
   leave the agent no room at all, the planner's own rule is used for that step.)
3. **Choice.** :func:`gleam_ms.ops.planning.geodesic_distance` over the safe cells; a frontier cell's cost is
   the distance of the nearest safe cell within ``radius`` cells of it (the clearance + 1), and the goal
   is the frontier of least cost, i.e. the nearest reachable frontier cluster. Blacklisted cells and
   frontiers whose approach is closer than ``min_goal_distance_m`` are skipped (a frontier that close
   survived the keyframe just taken next to it: it cannot be seen from the navigable space, so it is
   blacklisted for good).
4. **Waypoint.** The policy flies along the geodesic path to the farthest cell still within the action
   range (``|forward|, |left| <= translation_range_m`` in the agent frame) and the 20 m path limit. The task
   re-plans that goal with its own rules, so the candidates (that cell, then nearer cells of the same path
   down to its first step) are replayed through the task's planner
   (:meth:`gleam_ms.explorer.planner.Planner.candidate_paths`) and the first whose task path stays on safe cells is flown to.
   The policy keeps its target frontier while it stays a candidate no more than 25 % + 1 m farther than
   the nearest one (commitment, so that it does not swing between two frontiers).
5. **Blacklist.** When the task rejects a goal, or no candidate is safe, a disc of ``blacklist_radius_m``
   (plus the approach radius) around the frontier cell aimed at is blacklisted for the episode (a rejected goal
   for the close approach of step 6 too).

6. **Close approach.** When these rules leave no candidate, the frontiers they gave up or cannot reach (and the
   close approach has not given up) are tried: approached to a neighbour cell along the task planner's own cells
   (with its margin where they reach, else its narrow-passage cells), with a blacklist of their own. A frontier
   seen only through a doorway survives a keyframe taken in front of the door: what lies behind it is seen from
   inside. Only then: the map's free cells next to an obstacle at flight height are sometimes wrong (floor
   returns that passed under a shelf), and the safe rule's clearance is what keeps FBE off them.

With no candidate left the agent stays where it is (exploration of its own map is complete).
"""

from __future__ import annotations

import math
from typing import Any, Optional

import torch
import torch.nn.functional as F

from gleam_ms.ops.frontier import frontier_clusters, frontier_mask
from gleam_ms.ops.planning import geodesic_distance, shortest_path
from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import ExplorationPolicy, approach_cells, as_env_index, world_goal_to_action

__all__ = ["FrontierPolicy"]


def _disc(radius_cells: int, device) -> torch.Tensor:
    offsets = torch.arange(-radius_cells, radius_cells + 1, device=device)
    return (offsets[:, None] ** 2 + offsets[None, :] ** 2 <= radius_cells ** 2).float()


class FrontierPolicy(ExplorationPolicy):
    """Nearest-reachable-frontier exploration (see module doc for the algorithm)."""

    name = "fbe"

    def __init__(self, min_cluster_cells: int = 3, min_goal_distance_m: float = 0.5,
                 blacklist_radius_m: float = 0.5, extra_clearance_m: float = SAFE_EXTRA_CLEARANCE_M,
                 frontier_variant: str = "yamauchi", seed: Optional[int] = None) -> None:
        super().__init__(seed)
        self.min_cluster_cells = int(min_cluster_cells)
        self.min_goal_distance_m = float(min_goal_distance_m)
        self.blacklist_radius_m = float(blacklist_radius_m)
        self.extra_clearance_m = float(extra_clearance_m)
        self.frontier_variant = frontier_variant
        self._approach_radius = 3
        self.max_candidates = 17
        """Waypoints tried along the path, evenly from the farthest in-range cell back to the first step."""
        self.commitment_ratio = 1.25
        self.commitment_slack_m = 1.0
        """The previous frontier is kept while its cost <= ratio * nearest cost + slack."""
        self.blacklist: Optional[torch.Tensor] = None
        """(B, H, W) bool frontier cells never to aim at again in this episode (by the safe rule)."""
        self.close_blacklist: Optional[torch.Tensor] = None
        """(B, H, W) bool frontier cells never to approach closely again (step 6 of the module doc)."""
        self.target_is_close: Optional[torch.Tensor] = None
        """(B,) bool the last target came from the close approach (step 6)."""
        self.target_cell: Optional[torch.Tensor] = None
        """(B, 2) long frontier cell aimed at by the last action, -1 when none."""
        self.waypoint_cell: Optional[torch.Tensor] = None
        """(B, 2) long cell the last action flew to, -1 when none (for inspection and tests)."""

    # ------------------------------------------------------------------ episodes
    def _reset(self, view: ExplorerView, env_idx=None, seed: Optional[int] = None) -> None:
        b, (h, w), device = view.num_envs, view.frame.shape, view.device
        if self.blacklist is None or env_idx is None or self.blacklist.shape != (b, h, w):
            self.blacklist = torch.zeros(b, h, w, dtype=torch.bool, device=device)
            self.close_blacklist = torch.zeros(b, h, w, dtype=torch.bool, device=device)
            self.target_cell = torch.full((b, 2), -1, dtype=torch.long, device=device)
            self.target_is_close = torch.zeros(b, dtype=torch.bool, device=device)
            self.waypoint_cell = torch.full((b, 2), -1, dtype=torch.long, device=device)
            return
        idx = as_env_index(env_idx, b, device)
        self.blacklist[idx] = False
        self.close_blacklist[idx] = False
        self.target_is_close[idx] = False
        self.target_cell[idx] = -1
        self.waypoint_cell[idx] = -1

    # ------------------------------------------------------------------ acting
    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        cfg, device = view.cfg, view.device
        state = view.map_state()
        b, h, w = state.shape
        if self.blacklist is None or self.blacklist.shape != (b, h, w):
            self._reset(view, None, None)
        cell_m = cfg.map_cell_size_m

        # A goal the task refused (unreachable / too long / obstacle): never aim at that frontier again, by either
        # approach.
        rejected = (view.rejected_goal != 0) & (self.target_cell[:, 0] >= 0)
        if rejected.any():
            self._blacklist_around(self.target_cell, rejected, cell_m, self.blacklist, self._approach_radius)
            self._blacklist_around(self.target_cell, rejected, cell_m, self.close_blacklist, self._approach_radius)

        start = view.believed_cells()
        frontier = frontier_mask(state, self.frontier_variant)
        clusters = frontier_clusters(frontier, connectivity=8, min_size=self.min_cluster_cells)
        in_cluster = clusters.labels > 0
        # Frontier cells border unknown space, so they are never safe themselves: a frontier is approached
        # to a safe cell within `radius` cells; its cost is the geodesic distance of that cell.
        planner = view.planner()  # the maps only change at keyframes: one planner per step
        radius = planner.inflation_cells(self.extra_clearance_m) + 1
        self._approach_radius = radius
        approach = approach_cells(in_cluster & ~self.blacklist, radius)
        safe, distance = planner.safe_reachable(self.extra_clearance_m, targets=approach)  # distance: cells
        cost = self._frontier_cost(view, in_cluster, start, distance, radius, self.blacklist,
                                   self.min_goal_distance_m / cell_m)
        close = torch.zeros(b, dtype=torch.bool, device=device)
        given_up = in_cluster & ~torch.isfinite(cost.view(b, h, w)) & ~self.close_blacklist
        nothing_safe = ~torch.isfinite(cost.min(1).values)
        if bool((nothing_safe & given_up.flatten(1).any(1)).any()):
            # Step 6, for envs the safe rule leaves nothing: the frontiers it gave up or cannot reach, approached
            # to a neighbour along the planner's cells (with its margin, else the narrow ones).
            for narrow in (False, True):
                todo = nothing_safe & ~close
                if not bool(todo.any()):
                    break
                loose = planner.traversable(narrow=narrow)
                loose_distance = geodesic_distance(loose, start, connectivity=cfg.path_connectivity)
                close_cost = self._frontier_cost(view, given_up & todo[:, None, None], start, loose_distance, 1,
                                                 self.close_blacklist, 1.0)
                found = todo & torch.isfinite(close_cost.min(1).values)
                cost = torch.where(found[:, None], close_cost, cost)
                safe = torch.where(found[:, None, None], loose, safe)
                distance = torch.where(found[:, None, None], loose_distance, distance)
                close |= found

        env_ix = torch.arange(b, device=device)
        best = cost.argmin(1)
        best_cost = cost[env_ix, best]
        has_goal = torch.isfinite(best_cost)
        target = torch.stack([best // w, best % w], -1)
        # Commitment: keep flying to the previous frontier while it is still a candidate and not much
        # farther than the nearest one (without it the agent swings between two equally near frontiers).
        previous = self.target_cell
        had = (previous[:, 0] >= 0) & (self.target_is_close == close)
        previous_cost = cost.view(b, h, w)[env_ix, previous[:, 0].clamp(0, h - 1), previous[:, 1].clamp(0, w - 1)]
        keep = had & torch.isfinite(previous_cost) & \
            (previous_cost <= best_cost * self.commitment_ratio + self.commitment_slack_m / cell_m)
        target = torch.where(keep[:, None], previous, target)

        goal_cell = torch.where(close[:, None], self._nearest_reachable_around(target, distance, 1),
                                self._nearest_reachable_around(target, distance, radius))
        goal_cell = torch.where(has_goal[:, None], goal_cell, start)
        candidates, valid = self._path_candidates(view, safe, distance, start, goal_cell)
        waypoint, found, _ = planner.first_safe_goal(candidates, valid & has_goal[:, None], safe)
        unusable = has_goal & ~found  # no safe way even one cell towards it
        if bool(unusable.any()):
            self._blacklist_around(target, unusable & ~close, cell_m, self.blacklist, radius)
            self._blacklist_around(target, unusable & close, cell_m, self.close_blacklist, 1)
        moving = has_goal & found
        self.target_is_close = close & moving
        self.target_cell = torch.where(moving[:, None], target, torch.full_like(target, -1))
        self.waypoint_cell = torch.where(moving[:, None], waypoint, start)

        goal_xy = view.frame.origin_xy + (waypoint.float() + 0.5) * cell_m
        goal_xy = torch.where(moving[:, None], goal_xy, view.believed_xy)  # nothing to do: stay exactly
        return world_goal_to_action(view, goal_xy)

    def _frontier_cost(self, view: ExplorerView, frontier: torch.Tensor, start: torch.Tensor, distance: torch.Tensor,
                       radius: int, blacklist: torch.Tensor, too_close_cells: float) -> torch.Tensor:
        """(B, H * W) cost of aiming at each cell of ``frontier``: the geodesic ``distance`` of the nearest cell
        within ``radius`` of it (inf for blacklisted or unreachable ones). Frontiers that survived a keyframe
        taken closer than ``too_close_cells`` to that cell join ``blacklist`` (updated in place): the safe rule
        gives up within ``min_goal_distance_m``, the close approach only once the agent stood at the frontier."""
        b, h, w = distance.shape
        device = distance.device
        finite = distance.masked_fill(torch.isinf(distance), 1e9)[:, None]
        reach = -F.max_pool2d(-finite, kernel_size=2 * radius + 1, stride=1, padding=radius)[:, 0]
        reach = torch.where(reach >= 1e9, torch.full_like(reach, math.inf), reach)

        too_close = frontier & (reach < too_close_cells)
        blacklist |= too_close  # survived the keyframe taken right next to it: unobservable
        candidate = frontier & ~blacklist & torch.isfinite(reach)
        # Ties (every frontier cell near one approach cell) go to the frontier cell nearest the agent.
        ii = torch.arange(h, device=device, dtype=torch.float32)[None, :, None] - start[:, 0, None, None].float()
        jj = torch.arange(w, device=device, dtype=torch.float32)[None, None, :] - start[:, 1, None, None].float()
        tie_break = 1e-3 * torch.sqrt(ii ** 2 + jj ** 2) / (h + w)
        return torch.where(candidate, reach + tie_break, torch.full_like(reach, math.inf)).view(b, -1)

    # ------------------------------------------------------------------ helpers
    def _blacklist_around(self, cells: torch.Tensor, which: torch.Tensor, cell_m: float, blacklist: torch.Tensor,
                          approach_radius: int) -> None:
        if not bool(which.any()):
            return
        b, h, w = blacklist.shape
        # The disc also covers the cells from which the frontier would be approached again.
        r = max(int(round(self.blacklist_radius_m / cell_m)), 0) + approach_radius
        seeds = torch.zeros(b, 1, h, w, device=cells.device)
        ix = which.nonzero().flatten()
        seeds[ix, 0, cells[ix, 0].clamp(0, h - 1), cells[ix, 1].clamp(0, w - 1)] = 1.0
        if r > 0:
            seeds = F.conv2d(seeds, _disc(r, cells.device)[None, None], padding=r)
        blacklist |= seeds[:, 0] > 0.5

    @staticmethod
    def _nearest_reachable_around(target: torch.Tensor, distance: torch.Tensor, radius: int) -> torch.Tensor:
        """The reachable cell within ``radius`` (Chebyshev) of ``target`` with the smallest distance (B, 2)."""
        b, h, w = distance.shape
        steps = torch.arange(-radius, radius + 1, device=distance.device)
        offsets = torch.stack(torch.meshgrid(steps, steps, indexing="ij"), -1).reshape(-1, 2)
        cells = target[:, None, :] + offsets[None]  # (B, K, 2)
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        env = torch.arange(b, device=distance.device)[:, None]
        d = distance[env, cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)]
        d = torch.where(inside, d, torch.full_like(d, math.inf))
        # Among equally near cells prefer the one closest to the frontier cell itself.
        d = d + 1e-3 * offsets.abs().sum(-1).float()[None]
        return cells[torch.arange(b, device=d.device), d.argmin(1)]

    def _path_candidates(self, view: ExplorerView, safe: torch.Tensor, distance: torch.Tensor, start: torch.Tensor,
                         goal_cell: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Waypoint candidates along the safe geodesic path to ``goal_cell``, farthest first (B, K, 2), valid.

        The first is the farthest path cell within the action range (``|forward|, |left| <=
        translation_range_m``) and the path limit; the others are nearer cells of the same path, down to
        its first step (a one-cell move the task cannot plan differently).
        """
        cfg = view.cfg
        b, h, w = safe.shape
        paths, lengths, _ = shortest_path(safe, start, goal_cell, connectivity=cfg.path_connectivity,
                                          distance=distance)
        steps = paths.shape[1]
        env_ix = torch.arange(b, device=paths.device)
        if steps < 2:
            return start[:, None], torch.zeros(b, 1, dtype=torch.bool, device=paths.device)
        valid = (torch.arange(steps, device=paths.device)[None] < lengths[:, None]) & (paths[..., 0] >= 0)
        centre = view.frame.origin_xy[:, None] + (paths.float() + 0.5) * cfg.map_cell_size_m  # (B, L, 2)
        delta = centre - view.believed_xy[:, None]
        c, s = torch.cos(view.believed_yaw)[:, None], torch.sin(view.believed_yaw)[:, None]
        forward = c * delta[..., 0] + s * delta[..., 1]
        left = -s * delta[..., 0] + c * delta[..., 1]
        along = distance[env_ix[:, None], paths[..., 0].clamp(0, h - 1), paths[..., 1].clamp(0, w - 1)]
        limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
        within = (forward.abs() <= limit) & (left.abs() <= limit) & \
            (along <= cfg.max_path_length_m / cfg.map_cell_size_m - 1.0) & valid
        leaves = ~within
        first_out = torch.where(leaves.any(1), leaves.float().argmax(1), torch.full_like(lengths, steps))
        last_in = (first_out - 1).clamp(min=0)
        # From the farthest in-range cell back to the first step, at most `max_candidates` of them.
        n = self.max_candidates - 1
        stride = torch.div(last_in + n - 1, n, rounding_mode="floor").clamp(min=1)
        k = torch.arange(n, device=paths.device)
        index = (last_in[:, None] - k[None] * stride[:, None]).clamp(min=1)
        index = torch.cat([index, torch.ones_like(index[:, :1])], 1)
        cells = paths[env_ix[:, None], index]
        ok = (last_in[:, None] >= 1) & (index < lengths[:, None])
        return cells, ok
