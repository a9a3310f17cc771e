"""The explorer's planner: which cells the agent may fly through, which goals it reaches, and the paths.

One :class:`Planner` answers every planning question on the agents' own maps, from the cells they believe they
are in: the task's move (:meth:`Planner.plan`, what a step flies), the paths to many candidate goals at once
(:meth:`Planner.candidate_paths`, the same search with its distance fields kept), and the reachability queries
the baselines and the goal mask ask (:meth:`Planner.safe_reachable`). It is a snapshot: a new one is made after
every keyframe (:meth:`gleam_ms.explorer.core.Explorer.planner`).
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.ops.navigation import (
    MovePlan,
    free_cells_clear_of,
    narrow_inflation_cells,
    pad_path_steps,
    plan_moves,
    planner_cells_of,
    planner_inflation_cells,
    planner_options,
    traversable_cells,
    unknown_clearance_cells,
)
from gleam_ms.ops.planning import geodesic_distance, paths_stay_within, shortest_path

__all__ = ["Planner", "CandidatePaths", "SAFE_EXTRA_CLEARANCE_M"]

SAFE_EXTRA_CLEARANCE_M = 0.1
"""How much farther than the planner the heuristic baselines (and the goal mask) keep from obstacles and unknown
cells when they pick a goal (:meth:`Planner.safe_reachable`)."""

CandidatePaths = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]
"""``goal (B, 2) long cells -> (paths (B, L, 2), lengths (B,), accepted (B,))``: the task's path to each goal."""


class Planner:
    """Path planning on the agents' maps ``state`` (B, H, W) uint8 codes from ``start`` (B, 2) cells.

    Args:
        cfg: the task configuration (clearances, path limit, connectivity, cell size).
        state: the maps the agents plan on (:meth:`gleam_ms.explorer.core.Explorer.map_state`).
        start: (B, 2) long cells of the poses the agents believe.
    """

    def __init__(self, cfg: ExploreConfig, state: torch.Tensor, start: torch.Tensor) -> None:
        self.cfg, self.state, self.start = cfg, state, start

    # ------------------------------------------------------------------ the move
    def plan(self, goal: torch.Tensor) -> MovePlan:
        """The task's move to ``goal`` (B, 2) long cells (unclipped): paths, costs and rejection reasons."""
        return plan_moves(self.state, self.start, goal, **planner_options(self.cfg))

    # ------------------------------------------------------------------ cells
    def inflation_cells(self, extra_clearance_m: float = 0.0) -> int:
        """The planner's obstacle inflation (drone radius + planning margin, cells) plus ``extra_clearance_m``
        rounded up to cells."""
        extra = int(np.ceil(max(float(extra_clearance_m), 0.0) / self.cfg.map_cell_size_m - 1e-9))
        return planner_inflation_cells(self.cfg) + extra

    def traversable(self, narrow: bool = False) -> torch.Tensor:
        """(B, H, W) bool the cells the task's planner routes through (with ``narrow``, those of its second
        search at the drone radius alone; the first's when that is off)."""
        return planner_cells_of(self.state, self.start, self.cfg, narrow)

    def own_traversable(self, extra_clearance_m: float = 0.0, unknown_is_obstacle: bool = False) -> torch.Tensor:
        """(B, H, W) bool cells of the agents' own maps a baseline considers safe to fly through.

        With the defaults these are the planner's cells (known-free cells farther than the planner's clearance
        from known obstacles) without its way out for a trapped agent (:func:`~gleam_ms.ops.navigation.
        traversable_cells`; :meth:`traversable` has it). ``extra_clearance_m`` keeps that much more distance;
        ``unknown_is_obstacle`` keeps the same clearance from unknown cells too (an unknown cell next to free
        space is often an obstacle the cameras have not seen). Each agent's own cell always counts.
        """
        hazard = self.state == OCCUPIED
        if unknown_is_obstacle:
            hazard = hazard | (self.state == UNKNOWN)
        traversable = free_cells_clear_of(self.state, hazard, self.inflation_cells(extra_clearance_m))
        traversable[torch.arange(self.state.shape[0], device=self.state.device), self.start[:, 0],
                    self.start[:, 1]] = True
        return traversable

    def safe_reachable(self, extra_clearance_m: float, fall_back_to_planner: bool = False,
                       targets: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The cells a baseline aims through, and the geodesic distance (cells) to them from each agent.

        The safe set keeps ``extra_clearance_m`` more than the planner from known obstacles *and* from unknown
        cells (:meth:`own_traversable`). Where that leaves an agent boxed in (no cell but its own reachable),
        that env falls back to the planner's own rule: ``own_traversable`` with its defaults, or with
        ``fall_back_to_planner`` :meth:`traversable` (which also lets a trapped agent out).

        The extra clearance is a preference, never a wall: with ``targets`` (B, H, W) bool (the cells the policy
        wants to reach), an env whose safe set reaches none of them takes the planner's cells instead, and where
        those reach none either, its narrow-passage cells. So a doorway the drone fits through, hemmed in by
        unknown cells, never hides what lies behind it.

        Returns:
            (B, H, W) bool safe cells and (B, H, W) float distance (inf where unreachable).
        """
        connectivity = self.cfg.path_connectivity
        safe = self.own_traversable(extra_clearance_m, unknown_is_obstacle=True)
        distance = geodesic_distance(safe, self.start, connectivity=connectivity)
        boxed = torch.isfinite(distance).flatten(1).sum(1) <= 1
        if bool(boxed.any()):
            loose = self.traversable() if fall_back_to_planner else self.own_traversable()
            safe = torch.where(boxed[:, None, None], loose, safe)
            distance = geodesic_distance(safe, self.start, connectivity=connectivity)
        if targets is None:
            return safe, distance
        for narrow in (False, True):
            missed = _reaches_none(distance, targets)
            if not bool(missed.any()):
                break
            which = torch.nonzero(missed)[:, 0]
            loose = self.traversable(narrow)[which]
            safe[which] = loose
            distance[which] = geodesic_distance(loose, self.start[which], connectivity=connectivity)
        return safe, distance

    def goals_flown_clear(self, extra_clearance_m: float = 0.0) -> torch.Tensor:
        """(B, H, W) bool: the known-free goals the task accepts and flies to along a path that keeps the planner's
        clearance plus ``extra_clearance_m`` from unknown cells as well as from obstacles (the start cell
        excepted): :meth:`first_safe_goal`'s test, for every cell at once.

        The task's path to a goal its first search reaches is the descent of that search's distance field
        (:meth:`candidate_paths`), so one field and one tree of predecessors answer for all goals
        (:func:`~gleam_ms.ops.planning.paths_stay_within`). A goal only the narrow second search reaches (a
        doorway the drone fits through at its radius alone) counts as clear: that search's cells have the drone's
        whole square known free. Known-free goals that the first search's unknown-cell rule closes are left out.
        """
        cfg, state, start = self.cfg, self.state, self.start
        connectivity, max_cells = cfg.path_connectivity, cfg.max_path_length_m / cfg.map_cell_size_m
        inflate = planner_inflation_cells(cfg)
        first_cells = traversable_cells(state, start, inflate, unknown_clearance_cells=unknown_clearance_cells(cfg))
        first_distance = geodesic_distance(first_cells, start, connectivity=connectivity)
        first = first_distance <= max_cells
        clear = self.own_traversable(extra_clearance_m, unknown_is_obstacle=True)
        flown_clear = first & paths_stay_within(first_cells, start, clear, first_distance, connectivity)
        narrow = narrow_inflation_cells(cfg)
        if narrow is not None and narrow < inflate:
            narrow_distance = geodesic_distance(traversable_cells(state, start, narrow, narrow=True), start,
                                                connectivity=connectivity)
            flown_clear |= ~first & (state == FREE) & (narrow_distance <= max_cells)
        return flown_clear

    # ------------------------------------------------------------------ many goals
    def candidate_paths(self) -> CandidatePaths:
        """A function ``goal (B, 2) -> (paths, lengths, accepted)`` giving :meth:`plan`'s path to a goal.

        The same traversable cells, distance field and path extraction as :meth:`plan` (so the same
        tie-breaking, and the same second search at the drone radius for goals the first does not reach within
        the limit), but with the distance fields from the agents computed once, so many candidate goals are
        checked cheaply. A goal next to unknown cells, which the first search's unknown-cell rule spares, gets
        that search's field again with the goal open. ``tests/test_policies.py`` checks that both agree.
        """
        cfg, state, start = self.cfg, self.state, self.start
        max_cells = cfg.max_path_length_m / cfg.map_cell_size_m
        tiers = [(planner_inflation_cells(cfg), False, unknown_clearance_cells(cfg))]
        narrow = narrow_inflation_cells(cfg)
        if narrow is not None and narrow < tiers[0][0]:
            tiers.append((narrow, True, 0))
        fields = []
        for inflate, narrow_rule, unknown_clearance in tiers:
            traversable = traversable_cells(state, start, inflate, narrow=narrow_rule,
                                            unknown_clearance_cells=unknown_clearance)
            fields.append((traversable, geodesic_distance(traversable, start, connectivity=cfg.path_connectivity),
                           inflate, unknown_clearance))
        b, h, w = state.shape
        env_ix = torch.arange(b, device=state.device)

        def with_goal_open(field: tuple, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            traversable, distance, inflate, unknown_clearance = field
            # Only a known-free goal outside the cells can be one the unseen-space rule closed.
            closed = (state[env_ix, goal[:, 0], goal[:, 1]] == FREE) & ~traversable[env_ix, goal[:, 0], goal[:, 1]]
            if unknown_clearance == 0 or not bool(closed.any()):
                return traversable, distance
            which = torch.nonzero(closed)[:, 0]
            reopened = traversable_cells(state[which], start[which], inflate,
                                         unknown_clearance_cells=unknown_clearance, open_cells=goal[which])
            which_open = torch.arange(len(which), device=state.device)
            opened = reopened[which_open, goal[which, 0], goal[which, 1]]  # elsewhere nothing changed
            if not bool(opened.any()):
                return traversable, distance
            which, reopened = which[opened], reopened[opened]
            traversable, distance = traversable.clone(), distance.clone()
            traversable[which] = reopened
            distance[which] = geodesic_distance(reopened, start[which], connectivity=cfg.path_connectivity)
            return traversable, distance

        def plan(goal: torch.Tensor):
            inside = (goal[:, 0] >= 0) & (goal[:, 0] < h) & (goal[:, 1] >= 0) & (goal[:, 1] < w)
            goal = torch.stack([goal[:, 0].clamp(0, h - 1), goal[:, 1].clamp(0, w - 1)], -1)
            free_goal = inside & (state[env_ix, goal[:, 0], goal[:, 1]] != OCCUPIED)
            paths, lengths, accepted = None, None, torch.zeros(b, dtype=torch.bool, device=state.device)
            for field in fields:
                traversable, distance = with_goal_open(field, goal)
                d = distance[env_ix, goal[:, 0], goal[:, 1]]
                ok = free_goal & ~accepted & torch.isfinite(d) & (d <= max_cells)
                tier_paths, tier_lengths, _ = shortest_path(traversable, start, goal,
                                                            connectivity=cfg.path_connectivity, distance=distance)
                if paths is None:
                    paths, lengths = tier_paths, torch.where(ok, tier_lengths, torch.zeros_like(tier_lengths))
                elif bool(ok.any()):
                    steps = max(paths.shape[1], tier_paths.shape[1])
                    paths = torch.where(ok[:, None, None], pad_path_steps(tier_paths, steps),
                                        pad_path_steps(paths, steps))
                    lengths = torch.where(ok, tier_lengths, lengths)
                accepted |= ok
            return paths, lengths, accepted

        return plan

    def first_safe_goal(self, candidates: torch.Tensor, valid: torch.Tensor,
                        safe: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The first candidate goal per env whose path, *as the task will plan it*, stays inside ``safe``.

        The task re-plans every goal on the current map with its own tie-breaking, so its path to a goal on a
        safe route may still hug unseen space. Each candidate's path is replayed with :meth:`candidate_paths`,
        in order, until one per env qualifies.

        Args:
            candidates: (B, K, 2) long goal cells, most preferred first.
            valid: (B, K) bool which candidates exist.
            safe: (B, H, W) bool cells the path may use (the start cell is always allowed).

        Returns:
            (B, 2) long chosen cell (the agent's cell where none qualifies), (B,) bool found and (B,) long index
            of the chosen candidate (-1 where none).
        """
        start = self.start
        b, h, w = safe.shape
        device = safe.device
        env_ix = torch.arange(b, device=device)
        chosen, found = start.clone(), torch.zeros(b, dtype=torch.bool, device=device)
        index = torch.full((b,), -1, dtype=torch.long, device=device)
        plan = None
        for k in range(candidates.shape[1]):
            todo = valid[:, k] & ~found
            if not bool(todo.any()):
                continue
            plan = plan or self.candidate_paths()
            goal = torch.where(todo[:, None], candidates[:, k], start)
            paths, lengths, accepted = plan(goal)
            steps = paths.shape[1]
            if steps:
                on_path = torch.arange(steps, device=device)[None] < lengths[:, None]
                ok = safe[env_ix[:, None].expand(b, steps), paths[..., 0].clamp(0, h - 1),
                          paths[..., 1].clamp(0, w - 1)]
                ok = ok | ~on_path
                ok[:, 0] = True  # the start cell
                path_safe = ok.all(1)
            else:
                path_safe = torch.ones(b, dtype=torch.bool, device=device)
            good = todo & accepted & path_safe
            chosen = torch.where(good[:, None], goal, chosen)
            index = torch.where(good, torch.full_like(index, k), index)
            found |= good
            if bool(found.all()):
                break
        return chosen, found, index


def _reaches_none(distance: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """(B,) bool: no cell of ``targets`` (B, H, W) has a finite ``distance``, while some target exists."""
    reached = (torch.isfinite(distance) & targets).flatten(1).any(1)
    return targets.flatten(1).any(1) & ~reached
