"""Long-term goals -> validated, planned moves (batched, simulator-free).

The task's step runs: decode the action into a world goal, plan on the agent's own map through
known-free cells (obstacles inflated by the drone radius), reject goals that are known obstacles,
unreachable or too far, and check the accepted path against the privileged collision map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.ops.egocentric import ego_cell_to_agent_offset
from gleam_ms.ops.masks import code_equals, code_not_equals
from gleam_ms.ops.metrics import near_cells
from gleam_ms.ops.planning import BoundedPaths, bounded_shortest_path, inflate_obstacles


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Wrap radians to [-pi, pi)."""
    return torch.remainder(angle + torch.pi, 2 * torch.pi) - torch.pi


def agent_to_world(agent_xy: torch.Tensor, agent_yaw: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """Agent-frame offsets (B, 2) (forward, left) -> world xy (B, 2)."""
    c, s = torch.cos(agent_yaw), torch.sin(agent_yaw)
    dx = c * offset[:, 0] - s * offset[:, 1]
    dy = s * offset[:, 0] + c * offset[:, 1]
    return agent_xy + torch.stack([dx, dy], dim=-1)


def decode_goal_se2(action: torch.Tensor, agent_xy: torch.Tensor, agent_yaw: torch.Tensor,
                    translation_range_m: float, rotation_range_rad: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Box(-1, 1, (3,)) actions (B, 3) -> world goal xy (B, 2) and yaw (B,).

    ``(a0, a1)`` scale to a displacement in the agent's frame (forward, left), ``a2`` to a turn.
    """
    offset = action[:, :2] * translation_range_m
    goal_xy = agent_to_world(agent_xy, agent_yaw, offset)
    goal_yaw = wrap_angle(agent_yaw + action[:, 2] * rotation_range_rad)
    return goal_xy, goal_yaw


def decode_goal_cell(action: torch.Tensor, agent_xy: torch.Tensor, agent_yaw: torch.Tensor,
                     ego_map_size: int, ego_cell_size_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Discrete ego-map cell indices (B,) in [0, size^2) -> world goal xy (B, 2); the heading is kept."""
    rows = torch.div(action, ego_map_size, rounding_mode="floor")
    cols = action % ego_map_size
    forward, left = ego_cell_to_agent_offset(rows.float(), cols.float(), ego_map_size, ego_cell_size_m)
    return agent_to_world(agent_xy, agent_yaw, torch.stack([forward, left], -1)), agent_yaw.clone()


@dataclass
class MovePlan:
    """Result of planning one move per env."""

    accepted: torch.Tensor
    """(B,) bool: the goal is known-free, reachable and within the path-length limit."""
    reason: torch.Tensor
    """(B,) long: 0 accepted, 1 goal outside the map, 2 goal on a known obstacle, 3 unreachable, 4 too long."""
    paths: torch.Tensor
    """(B, L, 2) long cells from start to goal, padded with -1 (all -1 where not accepted)."""
    lengths: torch.Tensor
    """(B,) long number of valid cells in ``paths`` (0 where not accepted)."""
    path_cost_cells: torch.Tensor
    """(B,) float planned path length in cells (0 where not accepted)."""


def free_cells_clear_of(state: torch.Tensor, hazard: torch.Tensor, inflate_cells: int) -> torch.Tensor:
    """(B, H, W) bool: known-free cells of ``state`` outside the disc of ``inflate_cells`` around every ``hazard``
    cell (:func:`inflate_obstacles`): the planner's rule, and the baselines' with unknown cells as hazards too."""
    blocked = inflate_obstacles(hazard, inflate_cells) if inflate_cells > 0 else hazard
    return code_equals(state, FREE) & ~blocked


def unseen_space(state: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: unknown cells that are not a gap between rays.

    Far from the cameras neighbouring rays land more than a cell apart, so seen space is speckled with unknown
    cells one or two wide. Those close under a 3 x 3 morphological closing of the known cells; what stays unknown
    is space the map has not seen.
    """
    known = code_not_equals(state, UNKNOWN)
    closed = ~near_cells(~near_cells(known, 1), 1)  # the closing; outside the map neither grows nor erodes
    return ~known & ~closed


def traversable_cells(state: torch.Tensor, start_cell: torch.Tensor, inflate_cells: int,
                      narrow: bool = False, unknown_clearance_cells: int = 0,
                      open_cells: torch.Tensor | None = None) -> torch.Tensor:
    """(B, H, W) bool: known-free cells farther than ``inflate_cells`` from known obstacles.

    Farther means outside the disc of ``inflate_cells`` around every obstacle cell (:func:`inflate_obstacles`).
    With ``unknown_clearance_cells`` = k > 0, no cell of the (2k+1)^2 square around the cell may be unseen space
    (:func:`unseen_space`): a path then never grazes space the map has not seen, where an unseen obstacle may stand.
    ``open_cells`` (B, 2) are spared that rule (the goal: a frontier goal borders unseen space by definition, and
    only the way to it keeps off).
    The ``narrow`` rule of the planner's second search is stricter per cell of clearance: every cell of the
    (2k+1)^2 square around the cell is known free. The drone's disc then lies in space the map has seen empty,
    measured between cell squares as the ground truth's collision map measures it; at a doorway seen at a
    grazing angle, an unseen door frame next to the path is never taken for free space.

    Each agent's own cell ``start_cell`` (B, 2) always counts as traversable (the agent is there). An
    agent whose cell has no traversable 4-neighbour (an obstacle seen only on arrival inflated all of
    them) would be stuck for the rest of the episode, so for it the way out is added as well
    (:func:`_escape_cells`); every other env's cells are exactly the definition above.
    """
    if inflate_cells > 0 and narrow:
        traversable = code_equals(state, FREE) & ~near_cells(code_not_equals(state, FREE), inflate_cells)
    else:
        traversable = free_cells_clear_of(state, code_equals(state, OCCUPIED), inflate_cells)
        if unknown_clearance_cells > 0:
            near_unknown = near_cells(unseen_space(state), unknown_clearance_cells)
            if open_cells is not None:
                near_unknown[torch.arange(state.shape[0], device=state.device), open_cells[:, 0], open_cells[:, 1]] = False
            traversable &= ~near_unknown
    env = torch.arange(state.shape[0], device=state.device)
    traversable[env, start_cell[:, 0], start_cell[:, 1]] = True
    if inflate_cells > 0:
        trapped = ~_has_traversable_neighbour(traversable, start_cell)
        if bool(trapped.any()):  # the one host sync; the escape search runs for trapped agents only
            which = torch.nonzero(trapped)[:, 0]
            traversable[which] |= _escape_cells(state[which], traversable[which], start_cell[which], inflate_cells)
    return traversable


def _has_traversable_neighbour(traversable: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
    """(B,) bool: one of the four side neighbours of ``cell`` (B, 2) is traversable.

    With either connectivity this is whether any move leaves the cell: a diagonal move needs both of
    its side cells.
    """
    padded = F.pad(traversable, (1, 1, 1, 1), value=False)
    env = torch.arange(traversable.shape[0], device=traversable.device)
    i, j = cell[:, 0] + 1, cell[:, 1] + 1
    return padded[env, i - 1, j] | padded[env, i + 1, j] | padded[env, i, j - 1] | padded[env, i, j + 1]


def _escape_cells(state: torch.Tensor, traversable: torch.Tensor, start_cell: torch.Tensor,
                  inflate_cells: int) -> torch.Tensor:
    """(B, H, W) bool: the least-inflated way from each trapped agent's cell to its traversable cells.

    For the largest clearance k < ``inflate_cells`` that works, the cells of the way out are the known-free
    cells farther than k from every known obstacle that are at most n 4-steps from the agent through
    such cells, with n the fewest steps after which one of them touches a traversable cell (a
    breadth-first ball, so only the way out, not every wall-hugging cell, is opened). 4-steps keep
    every move of the ball a move the planner may take under either connectivity. All False for an
    env that no clearance connects (boxed in by unknown space or obstacles).
    """
    B, H, W = state.shape
    occupied = code_equals(state, OCCUPIED)
    env = torch.arange(B, device=state.device)
    target = traversable.clone()
    target[env, start_cell[:, 0], start_cell[:, 1]] = False
    escape = torch.zeros_like(traversable)
    pending = torch.ones(B, dtype=torch.bool, device=state.device)
    for clearance in range(inflate_cells - 1, -1, -1):
        band = free_cells_clear_of(state, occupied, clearance) & ~target
        ball = torch.zeros_like(traversable)
        ball[env, start_cell[:, 0], start_cell[:, 1]] = True
        ball &= pending[:, None, None]
        for _ in range(H * W):
            padded = F.pad(ball, (1, 1, 1, 1), value=False)
            reach = (padded[:, :-2, 1:-1] | padded[:, 2:, 1:-1] | padded[:, 1:-1, :-2] | padded[:, 1:-1, 2:])
            out = (reach & target).flatten(1).any(1) & pending
            grown = ball | (reach & band)
            stuck = (grown == ball).flatten(1).all(1)
            escape |= ball & out[:, None, None]
            pending &= ~out
            ball = grown & pending[:, None, None]
            if not bool((pending & ~stuck).any()):
                break
        if not bool(pending.any()):
            break
    return escape


def clearance_cells(clearance_m: float, cell_size_m: float) -> int:
    """A clearance in metres as whole map cells of obstacle inflation (rounded up)."""
    return int(math.ceil(clearance_m / cell_size_m - 1e-9))


def planner_inflation_cells(cfg) -> int:
    """Obstacle inflation (cells) of the task planner for an :class:`~gleam_ms.core.config.ExploreConfig`: the
    drone radius plus the planning margin."""
    return clearance_cells(cfg.drone_radius_m + cfg.planning_margin_m, cfg.map_cell_size_m)


def narrow_inflation_cells(cfg) -> int | None:
    """Obstacle inflation (cells) of the planner's second search, the drone radius alone; None when
    ``cfg.narrow_passage_fallback`` is off (see :func:`plan_moves`)."""
    if not cfg.narrow_passage_fallback:
        return None
    return clearance_cells(cfg.drone_radius_m, cfg.map_cell_size_m)


def unknown_clearance_cells(cfg) -> int:
    """Clearance (cells) the planner's first search keeps from unknown cells: the drone radius when
    ``cfg.plan_clear_of_unknown``, else 0 (see :func:`traversable_cells`)."""
    return clearance_cells(cfg.drone_radius_m, cfg.map_cell_size_m) if cfg.plan_clear_of_unknown else 0


def planner_options(cfg) -> dict:
    """The keyword arguments of :func:`plan_moves` that an ``ExploreConfig`` sets: the task planner's whole rule,
    for the task and for anyone who re-plans as it does."""
    return dict(inflate_cells=planner_inflation_cells(cfg), max_path_cells=cfg.max_path_length_m / cfg.map_cell_size_m,
                connectivity=cfg.path_connectivity, narrow_inflate_cells=narrow_inflation_cells(cfg),
                unknown_clearance_cells=unknown_clearance_cells(cfg))


def planner_cells_of(state: torch.Tensor, start_cell: torch.Tensor, cfg, narrow: bool = False) -> torch.Tensor:
    """(B, H, W) bool the task planner's traversable cells for an ``ExploreConfig`` (with ``narrow``, those of its
    second search; the first's when that is off): one rule for the task and the policies."""
    if narrow and narrow_inflation_cells(cfg) is not None:
        return traversable_cells(state, start_cell, narrow_inflation_cells(cfg), narrow=True)
    return traversable_cells(state, start_cell, planner_inflation_cells(cfg),
                             unknown_clearance_cells=unknown_clearance_cells(cfg))


def pad_path_steps(paths: torch.Tensor, steps: int) -> torch.Tensor:
    """(B, L, 2) padded cell paths extended with -1 to ``steps`` cells."""
    return F.pad(paths, (0, 0, 0, steps - paths.shape[1]), value=-1)


REJECT_OUTSIDE, REJECT_OBSTACLE, REJECT_UNREACHABLE, REJECT_TOO_LONG = 1, 2, 3, 4


def plan_moves(state: torch.Tensor, start_cell: torch.Tensor, goal_cell: torch.Tensor, *, inflate_cells: int,
               max_path_cells: float, connectivity: int = 8, active: torch.Tensor | None = None,
               narrow_inflate_cells: int | None = None, unknown_clearance_cells: int = 0) -> MovePlan:
    """Plan from ``start_cell`` to ``goal_cell`` (B, 2) on the map ``state`` (B, H, W) uint8 codes.

    Traversable cells: :func:`traversable_cells` (``unknown_clearance_cells`` is its rule for unknown cells in the
    first search, which spares the goal itself). ``active`` (B,) bool limits which envs may move.
    The search stops at the path limit (:func:`gleam_ms.ops.planning.bounded_shortest_path`); a goal it
    does not reach is told apart as unreachable or too long by a connectivity check, run only then.
    Distances, paths and reasons equal those of planning on the whole distance field.

    With ``narrow_inflate_cells`` (the drone radius alone, below ``inflate_cells``), a goal the search does not
    reach within the limit is searched again on the cells of that smaller clearance, all of it known free
    (``traversable_cells(..., narrow=True)``, :func:`narrow_fallback`):
    the margin is kept wherever some route keeps it and given up only where a doorway leaves no other way.
    """
    b, h, w = state.shape
    device = state.device
    if active is None:
        active = torch.ones(b, dtype=torch.bool, device=device)
    inside = (goal_cell[:, 0] >= 0) & (goal_cell[:, 0] < h) & (goal_cell[:, 1] >= 0) & (goal_cell[:, 1] < w)
    goal_safe = goal_cell.clamp(min=0)
    goal_safe = torch.stack([goal_safe[:, 0].clamp(max=h - 1), goal_safe[:, 1].clamp(max=w - 1)], -1)
    env = torch.arange(b, device=device)
    goal_state = state[env, goal_safe[:, 0], goal_safe[:, 1]]

    traversable = traversable_cells(state, start_cell, inflate_cells, unknown_clearance_cells=unknown_clearance_cells,
                                    open_cells=goal_safe)
    found = bounded_shortest_path(traversable, start_cell, goal_safe, max_path_cells, connectivity=connectivity)
    if narrow_inflate_cells is not None and narrow_inflate_cells < inflate_cells:
        # Only a known-free goal can be reached by the second search (its cells are known free; the agent's own
        # cell is reached by the first), so goals in unknown space skip it.
        retry = inside & (goal_state == FREE) & torch.isinf(found.goal_distance)
        found = narrow_fallback(found, retry, state, start_cell, goal_safe, narrow_inflate_cells, max_path_cells,
                                connectivity)
    paths, lengths, cost, goal_distance, farther = found

    reason = torch.zeros(b, dtype=torch.long, device=device)
    reason = torch.where(~inside, REJECT_OUTSIDE, reason)
    reason = torch.where(inside & (goal_state == OCCUPIED), REJECT_OBSTACLE, reason)
    beyond = (reason == 0) & torch.isinf(goal_distance)  # not within the limit: too long, or unreachable
    reason = torch.where(beyond, torch.where(farther, REJECT_TOO_LONG, REJECT_UNREACHABLE), reason)
    reason = torch.where((reason == 0) & (goal_distance > max_path_cells), REJECT_TOO_LONG, reason)
    accepted = (reason == 0) & active

    lengths = torch.where(accepted, lengths, torch.zeros_like(lengths))
    cost = torch.where(accepted, cost, torch.zeros_like(cost))
    paths = torch.where(accepted[:, None, None], paths, -1)
    return MovePlan(accepted=accepted, reason=reason, paths=paths, lengths=lengths, path_cost_cells=cost)


def narrow_fallback(found: BoundedPaths, retry: torch.Tensor, state: torch.Tensor, start_cell: torch.Tensor,
                    goal_cell: torch.Tensor, narrow_inflate_cells: int, max_path_cells: float,
                    connectivity: int) -> BoundedPaths:
    """``found`` with the envs ``retry`` (B,) bool searched again at the clearance ``narrow_inflate_cells``.

    An env whose goal that search reaches within the limit takes its path; every other env keeps ``found``'s
    result, except that a goal reachable only beyond the limit at the narrow clearance counts as too long.
    """
    if not bool(retry.any()):  # the usual case: one host sync
        return found
    which = torch.nonzero(retry)[:, 0]
    narrow = traversable_cells(state[which], start_cell[which], narrow_inflate_cells, narrow=True)
    again = bounded_shortest_path(narrow, start_cell[which], goal_cell[which], max_path_cells,
                                  connectivity=connectivity)
    better = torch.zeros_like(retry)
    better[which] = torch.isfinite(again.goal_distance)
    steps = max(found.paths.shape[1], again.paths.shape[1])
    paths = pad_path_steps(found.paths, steps)
    paths[which] = torch.where(better[which, None, None], pad_path_steps(again.paths, steps), paths[which])

    def merge(old: torch.Tensor, new: torch.Tensor) -> torch.Tensor:
        out = old.clone()
        out[which] = torch.where(better[which], new, old[which])
        return out

    farther = found.farther.clone()
    farther[which] |= again.farther
    return BoundedPaths(paths, merge(found.lengths, again.lengths), merge(found.cost, again.cost),
                        merge(found.goal_distance, again.goal_distance), farther)


def first_collision(paths: torch.Tensor, lengths: torch.Tensor, collision_map: torch.Tensor) -> torch.Tensor:
    """Index of the first path cell inside ``collision_map`` (B, H, W) bool, or -1 (B,) long."""
    b, steps, _ = paths.shape
    if steps == 0:
        return torch.full((b,), -1, dtype=torch.long, device=paths.device)
    h, w = collision_map.shape[1:]
    valid = torch.arange(steps, device=paths.device)[None] < lengths[:, None]
    rows = paths[..., 0].clamp(0, h - 1)
    cols = paths[..., 1].clamp(0, w - 1)
    env = torch.arange(b, device=paths.device)[:, None].expand(b, steps)
    hit = collision_map[env, rows, cols] & valid
    first = torch.argmax(hit.to(torch.uint8), dim=1)
    return torch.where(hit.any(dim=1), first, torch.full_like(first, -1))
