"""The egocentric map M_t: a square crop of the global map, centred on the agent and turned to its heading.

Convention (the task's discrete goal action relies on it): ego cell (r, c) of a ``size`` x ``size`` map
with cell edge ``ego_cell_size_m`` sits at agent-frame offset

    x_fwd  = (r - size // 2) * ego_cell_size_m   (along the agent's heading)
    y_left = (c - size // 2) * ego_cell_size_m   (to the agent's left)

so the agent is in cell (size // 2, size // 2), and in the world at
``agent_xy + R(yaw) @ (x_fwd, y_left)`` with R the counter-clockwise rotation by ``yaw``.

Frontiers are found on the global map at its own resolution and then sampled, which is exact (a crop
cannot invent unknown cells at its rim the way running the rule on the resampled crop would). Sampling
is nearest-cell: each ego cell reads the global cell containing its centre; outside the global map
reads UNKNOWN. A direct gather is used instead of ``grid_sample`` because it is exact (no half-cell
rounding ambiguity) and cheaper.

The frontier rule runs only on a window of the global map around the cells the crop reads (padded by the
rule's reach, :data:`FRONTIER_REACH_CELLS`), so the cost follows the crop, not the scene: every sampled
cell sees the same neighbours as on the whole map, and a window edge is either the map's own edge or
farther than the reach from every sampled cell, so the codes are identical.
"""

from __future__ import annotations

import functools
import math

import torch

from gleam_ms.core.constants import FRONTIER, UNKNOWN
from gleam_ms.ops.frontier import frontier_mask
from gleam_ms.ops.masks import set_codes_where

__all__ = ["egocentric_map", "ego_cell_to_agent_offset", "ego_cell_to_world"]

FRONTIER_REACH_CELLS = 2
"""Farthest cell (Chebyshev) that the frontier rules of :func:`gleam_ms.ops.frontier.frontier_mask` read:
1 for ``yamauchi`` (4-neighbours), 2 for ``gleam_reference`` (a 3 x 3 pool, then its 4-neighbours)."""


def ego_cell_to_agent_offset(
    r: torch.Tensor, c: torch.Tensor, size: int, ego_cell_size_m: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Agent-frame offset (x_fwd, y_left) in metres of ego cells (r, c) (any equal shapes, ints or floats)."""
    half = size // 2
    return (r - half) * ego_cell_size_m, (c - half) * ego_cell_size_m


def ego_cell_to_world(
    r: torch.Tensor,
    c: torch.Tensor,
    agent_xy: torch.Tensor,
    agent_yaw: torch.Tensor,
    size: int,
    ego_cell_size_m: float,
) -> torch.Tensor:
    """World xy (B, ..., 2) of ego cells (r, c) (B, ...) for agents at ``agent_xy`` (B, 2), ``agent_yaw`` (B,)."""
    x_fwd, y_left = ego_cell_to_agent_offset(r, c, size, ego_cell_size_m)
    return torch.stack(_agent_offset_to_world(x_fwd, y_left, agent_xy, agent_yaw), dim=-1)


def _agent_offset_to_world(x_fwd: torch.Tensor, y_left: torch.Tensor, agent_xy: torch.Tensor,
                           agent_yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World x and y of agent-frame offsets (B or 1, ...) for agents at ``agent_xy`` (B, 2), ``agent_yaw`` (B,)."""
    extra = (1,) * (x_fwd.dim() - 1)
    cos = torch.cos(agent_yaw).view(-1, *extra)
    sin = torch.sin(agent_yaw).view(-1, *extra)
    world_x = agent_xy[:, 0].view(-1, *extra) + cos * x_fwd - sin * y_left
    world_y = agent_xy[:, 1].view(-1, *extra) + sin * x_fwd + cos * y_left
    return world_x, world_y


def egocentric_map(
    state: torch.Tensor,
    origin_xy: torch.Tensor,
    cell_size_m: float,
    agent_xy: torch.Tensor,
    agent_yaw: torch.Tensor,
    size: int = 128,
    ego_cell_size_m: float = 0.1,
    frontier_variant: str = "yamauchi",
) -> torch.Tensor:
    """Agent-centred, heading-aligned crop of the global maps with frontiers marked.

    Args:
        state: (B, H, W) uint8 global map codes (UNKNOWN / FREE / OCCUPIED).
        origin_xy: (B, 2) world xy of the global maps' cell (0, 0) corner, metres.
        cell_size_m: global cell edge, metres.
        agent_xy: (B, 2) agent world xy, metres.
        agent_yaw: (B,) agent heading, radians (0 = world +x, counter-clockwise).
        size: ego map edge in cells.
        ego_cell_size_m: ego cell edge, metres.
        frontier_variant: rule passed to :func:`gleam_ms.ops.frontier.frontier_mask`.

    Returns:
        (B, size, size) uint8 codes UNKNOWN / FREE / OCCUPIED / FRONTIER (layout: module doc).
    """
    if state.dim() != 3 or state.dtype != torch.uint8:
        raise ValueError(f"state must be a (B, H, W) uint8 map, got {tuple(state.shape)} {state.dtype}")
    B, H, W = state.shape
    if origin_xy.shape != (B, 2) or agent_xy.shape != (B, 2) or agent_yaw.shape != (B,):
        raise ValueError("origin_xy and agent_xy must be (B, 2) and agent_yaw (B,)")
    if size < 1:
        raise ValueError(f"size must be positive, got {size}")
    device = state.device
    i, j = _sampled_cells(origin_xy.to(device, torch.float32), cell_size_m, agent_xy.to(device, torch.float32),
                          agent_yaw.to(device, torch.float32), size, ego_cell_size_m)
    # 0 <= i <= H - 1 <=> i (H - 1 - i) >= 0 for integral floats (NaN: outside), for both axes at once: float
    # products and one comparison instead of four integer comparisons to bool (several times dearer on CPU).
    inside = torch.minimum(i * (H - 1 - i), j * (W - 1 - j)) >= 0
    i, j = i.long().clamp(0, H - 1).view(B, -1), j.long().clamp(0, W - 1).view(B, -1)
    # Any crop's cells span at most this many map rows / columns (its diagonal, plus rounding), so one
    # window of this static size holds them with the rule's reach: no host sync for a data-dependent shape.
    widest = math.ceil(size * ego_cell_size_m / cell_size_m * math.sqrt(2)) + 2 + 2 * FRONTIER_REACH_CELLS
    h, w = min(H, widest), min(W, widest)
    if (h, w) == (H, W):
        codes = set_codes_where(frontier_mask(state, frontier_variant), FRONTIER, state)
        flat_index = i * W + j
    else:
        window, top, left = _window(state, i, j, h, w, FRONTIER_REACH_CELLS)
        codes = set_codes_where(frontier_mask(window, frontier_variant), FRONTIER, window)
        flat_index = (i - top[:, None]) * w + (j - left[:, None])
    sampled = torch.gather(codes.view(B, h * w), 1, flat_index).view(B, size, size)
    return set_codes_where(~inside, UNKNOWN, sampled)


@functools.lru_cache(maxsize=8)
def _ego_cell_offsets(size: int, ego_cell_size_m: float, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """(x_fwd, y_left) (1, size, size) float32 agent-frame offsets of every ego cell (the crop's constant part)."""
    steps = torch.arange(size, device=device, dtype=torch.float32)
    r, c = torch.meshgrid(steps, steps, indexing="ij")
    x_fwd, y_left = ego_cell_to_agent_offset(r, c, size, ego_cell_size_m)
    return x_fwd[None], y_left[None]


def _sampled_cells(origin_xy: torch.Tensor, cell_size_m: float, agent_xy: torch.Tensor, agent_yaw: torch.Tensor,
                   size: int, ego_cell_size_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Global map row and column (B, size, size), as integral floats, of every ego cell's centre: the floats of
    ``floor((ego_cell_to_world(...) - origin_xy) / cell_size_m)``, one axis at a time (no stacked tensor)."""
    x_fwd, y_left = _ego_cell_offsets(size, ego_cell_size_m, agent_xy.device)
    world_x, world_y = _agent_offset_to_world(x_fwd, y_left, agent_xy, agent_yaw)
    i = torch.floor((world_x - origin_xy[:, 0].view(-1, 1, 1)) / cell_size_m)
    j = torch.floor((world_y - origin_xy[:, 1].view(-1, 1, 1)) / cell_size_m)
    return i, j


def _window(state: torch.Tensor, i: torch.Tensor, j: torch.Tensor, h: int, w: int, reach: int):
    """One (B, h, w) window of ``state`` per env starting ``reach`` cells before its cells (i, j) ((B, N) long,
    on the map; their span plus ``2 reach`` must fit in h x w), moved inside the map at its edges; returns the
    windows and their (B,) top / left corners."""
    B, H, W = state.shape
    top = (i.amin(1) - reach).clamp(0, H - h)  # amin: no indices (a tenth of min(1) on CPU)
    left = (j.amin(1) - reach).clamp(0, W - w)
    rows = top[:, None] + torch.arange(h, device=state.device)
    cols = left[:, None] + torch.arange(w, device=state.device)
    index = (rows[:, :, None] * W + cols[:, None, :]).view(B, h * w)
    return torch.gather(state.view(B, H * W), 1, index).view(B, h, w), top, left
