"""Long-term goals -> validated, planned moves (batched, simulator-free).

The task's step runs: decode the action into a world goal, plan on the agent's own map through
known-free cells (obstacles inflated by the drone radius), reject goals that are known obstacles,
unreachable or too far, and check the accepted path against the privileged collision map.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gleam_ms.constants import FREE, OCCUPIED
from gleam_ms.egocentric import ego_cell_to_agent_offset
from gleam_ms.planning import geodesic_distance, inflate_obstacles, shortest_path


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
    """(B, L, 2) long cells from start to goal, padded with -1."""
    lengths: torch.Tensor
    """(B,) long number of valid cells in ``paths`` (0 where not accepted)."""
    path_cost_cells: torch.Tensor
    """(B,) float planned path length in cells (0 where not accepted)."""


def traversable_cells(state: torch.Tensor, start_cell: torch.Tensor, inflate_cells: int) -> torch.Tensor:
    """(B, H, W) bool: known-free cells farther than ``inflate_cells`` from known obstacles.

    Each agent's own cell ``start_cell`` (B, 2) always counts as traversable (the agent is there).
    """
    occupied = state == OCCUPIED
    blocked = inflate_obstacles(occupied, inflate_cells) if inflate_cells > 0 else occupied
    traversable = (state == FREE) & ~blocked
    env = torch.arange(state.shape[0], device=state.device)
    traversable[env, start_cell[:, 0], start_cell[:, 1]] = True
    return traversable


REJECT_OUTSIDE, REJECT_OBSTACLE, REJECT_UNREACHABLE, REJECT_TOO_LONG = 1, 2, 3, 4


def plan_moves(state: torch.Tensor, start_cell: torch.Tensor, goal_cell: torch.Tensor, *, inflate_cells: int,
               max_path_cells: float, connectivity: int = 8, active: torch.Tensor | None = None) -> MovePlan:
    """Plan from ``start_cell`` to ``goal_cell`` (B, 2) on the map ``state`` (B, H, W) uint8 codes.

    Traversable = known-free cells not within ``inflate_cells`` of a known obstacle; the start cell
    always counts as traversable (the agent is there). ``active`` (B,) bool limits which envs plan.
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

    traversable = traversable_cells(state, start_cell, inflate_cells)
    distance = geodesic_distance(traversable, start_cell, connectivity=connectivity)
    goal_distance = distance[env, goal_safe[:, 0], goal_safe[:, 1]]

    reason = torch.zeros(b, dtype=torch.long, device=device)
    reason = torch.where(~inside, REJECT_OUTSIDE, reason)
    reason = torch.where(inside & (goal_state == OCCUPIED), REJECT_OBSTACLE, reason)
    reason = torch.where((reason == 0) & torch.isinf(goal_distance), REJECT_UNREACHABLE, reason)
    reason = torch.where((reason == 0) & (goal_distance > max_path_cells), REJECT_TOO_LONG, reason)
    accepted = (reason == 0) & active

    paths, lengths, cost = shortest_path(traversable, start_cell, goal_safe, connectivity=connectivity,
                                         distance=distance)
    lengths = torch.where(accepted, lengths, torch.zeros_like(lengths))
    cost = torch.where(accepted, cost, torch.zeros_like(cost))
    return MovePlan(accepted=accepted, reason=reason, paths=paths, lengths=lengths, path_cost_cells=cost)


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
