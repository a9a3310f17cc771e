"""The ANS / OccAnt global policy's view of the map: a fixed G x G grid over the agent's global map.

Active Neural SLAM's global policy (Chaplot et al., ICLR 2020) reads the global map downsampled to a fixed
size with four channels (obstacles, explored area, current position, visited positions) and outputs a
long-term goal on that grid. Our maps are scene-sized (the padded ground-truth frame), so the map is padded
at its high-index sides to a square of ``G * k`` cells with ``k = ceil(max(H, W) / G)`` and pooled in
``k x k`` blocks (:class:`GlobalGrid`):

- ``obstacles``: max-pool of the OCCUPIED cells (a thin wall must survive the downsampling);
- ``explored``: mean of the known (FREE or OCCUPIED) cells, the fraction of each block that is known;
- ``position``: 1 in the block holding the agent;
- ``visited``: max-pool of the cells the agent has flown through this episode (:class:`VisitedTrace`).

Padding counts as unknown and unvisited. One function, :func:`global_map_observation`, builds the
observation for training (:class:`gleam_ms.rl.global_goal_env.GlobalGoalEnv`) and evaluation
(:class:`gleam_ms.policies.ans.ANSPolicy`), so both see the same thing. The area helpers give the rewards:
explored area (ANS) and correctly anticipated area (OccAnt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import torch
from torch.nn import functional as F

from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.explorer.view import ExplorerView

__all__ = ["CHANNELS", "GlobalGrid", "global_grid", "global_map_observation", "goal_cell_in_block",
           "VisitedTrace", "known_area_m2", "correct_area_m2"]

CHANNELS = ("obstacles", "explored", "position", "visited")
"""The observation's channels, in order."""


@dataclass(frozen=True)
class GlobalGrid:
    """How a (H, W) map folds onto the G x G grid: ``block`` x ``block`` map cells per grid cell."""

    size: int
    """G, cells per side of the grid."""
    block: int
    """k, map cells per grid cell along each axis."""
    map_shape: tuple[int, int]
    """(H, W) of the map it was made for."""

    @property
    def padded(self) -> int:
        """Side of the padded square map, ``size * block`` cells."""
        return self.size * self.block


def global_grid(map_shape: tuple[int, int], size: int = 64) -> GlobalGrid:
    """The :class:`GlobalGrid` of a map of ``map_shape`` cells on a ``size`` x ``size`` grid."""
    if size < 1:
        raise ValueError(f"the global grid size must be >= 1, got {size}")
    h, w = int(map_shape[0]), int(map_shape[1])
    return GlobalGrid(int(size), max(1, math.ceil(max(h, w) / size)), (h, w))


def _pad(x: torch.Tensor, grid: GlobalGrid) -> torch.Tensor:
    """(B, H, W) float -> (B, 1, S, S) with zeros beyond the map (S = ``grid.padded``)."""
    h, w = x.shape[-2:]
    return F.pad(x.float()[:, None], (0, grid.padded - w, 0, grid.padded - h))


def global_map_observation(state: torch.Tensor, agent_cells: torch.Tensor, visited: torch.Tensor,
                           size: int = 64) -> torch.Tensor:
    """The four-channel G x G observation of the global policy.

    Args:
        state: (B, H, W) uint8 map codes (UNKNOWN / FREE / OCCUPIED): the agent's map, or an anticipated one.
        agent_cells: (B, 2) long map cells of the agents.
        visited: (B, H, W) bool cells flown through this episode.
        size: G.

    Returns:
        (B, 4, G, G) float32 in [0, 1], channels :data:`CHANNELS`.
    """
    grid = global_grid(tuple(state.shape[-2:]), size)
    k = grid.block
    b = state.shape[0]
    position = torch.zeros(state.shape, dtype=torch.float32, device=state.device)
    position[torch.arange(b, device=state.device), agent_cells[:, 0], agent_cells[:, 1]] = 1.0
    maxed = torch.cat([_pad(state == OCCUPIED, grid), _pad(position, grid), _pad(visited, grid)], 1)
    maxed = F.max_pool2d(maxed, k)
    explored = F.avg_pool2d(_pad((state == FREE) | (state == OCCUPIED), grid), k)
    return torch.cat([maxed[:, :1], explored, maxed[:, 1:]], 1).float()


def goal_cell_in_block(action: torch.Tensor, allowed: torch.Tensor, grid: GlobalGrid) -> torch.Tensor:
    """Map cell of the long-term goal ``action`` (grid cell index ``row * G + col``).

    The goal is the ``allowed`` cell of the chosen block nearest the block's centre. A block without one
    (unknown space, a wall) gives the allowed cell nearest the block's centre on the whole map: ANS's planner
    treats unknown space as free, so a goal there leads towards it; ours plans on known-free cells only,
    so the nearest cell it can reach stands in. With no allowed cell at all, the block's centre cell is
    returned and the task accepts or rejects it as it does any goal (it may lie outside the map).

    Args:
        action: (B,) long grid cell indices in [0, G * G).
        allowed: (B, H, W) bool cells a goal may be on (the planner's reachable cells).
        grid: the grid of this map.

    Returns:
        (B, 2) long map cells (row, col).
    """
    g, k = grid.size, grid.block
    action = action.long().reshape(-1).clamp(0, g * g - 1)
    rows, cols = torch.div(action, g, rounding_mode="floor"), action % g
    middle = torch.stack([rows * k + k // 2, cols * k + k // 2], -1)
    centre = torch.stack([rows, cols], -1).float() * k + (k - 1) / 2.0       # (B, 2) in map cells
    h, w = allowed.shape[-2:]
    ii = torch.arange(h, device=allowed.device).float()[None, :, None] - centre[:, 0, None, None]
    jj = torch.arange(w, device=allowed.device).float()[None, None, :] - centre[:, 1, None, None]
    in_block = (ii.abs() <= (k - 1) / 2.0) & (jj.abs() <= (k - 1) / 2.0)
    # Cells of the block first (offset 1e6 keeps any block cell ahead of any other), then the nearest.
    score = ii ** 2 + jj ** 2 + 1e6 * (~in_block).float()
    score = torch.where(allowed, score, torch.full_like(score, math.inf)).flatten(1)
    best = score.argmin(1)
    found = torch.isfinite(score[torch.arange(action.shape[0], device=action.device), best])
    pick = torch.stack([torch.div(best, w, rounding_mode="floor"), best % w], -1)
    return torch.where(found[:, None], pick, middle)


class VisitedTrace:
    """Per-env cells flown through this episode (ANS's visited-positions channel).

    :meth:`update` marks the agent's cell and, when the last step moved without a collision, the path the
    task planned for it (``view.last_path``); marking twice for one step changes nothing, so the training
    wrapper and the policy may both call it.
    """

    def __init__(self) -> None:
        self.cells: Optional[torch.Tensor] = None

    def reset(self, view: ExplorerView, env_idx: Optional[torch.Tensor] = None) -> None:
        """Clear the trace of ``env_idx`` (all when None, or when the map's shape changed) and mark the start."""
        state = view.map_state()
        if env_idx is None or self.cells is None or self.cells.shape != state.shape:
            self.cells = torch.zeros(state.shape, dtype=torch.bool, device=state.device)
        else:
            self.cells[torch.as_tensor(env_idx, device=state.device).long()] = False
        self._mark_agent(view)

    def update(self, view: ExplorerView) -> torch.Tensor:
        """Add the last step's flight; returns the (B, H, W) bool trace."""
        if self.cells is None or self.cells.shape != view.map_state().shape:
            self.reset(view)
        paths, lengths = view.last_path, view.last_path_lengths
        if paths.shape[1]:
            flown = (torch.arange(paths.shape[1], device=paths.device)[None] < lengths[:, None]) & \
                (paths[..., 0] >= 0) & ~view.collision[:, None]
            env_ix = torch.arange(paths.shape[0], device=paths.device)[:, None].expand_as(flown)
            self.cells[env_ix[flown], paths[..., 0][flown], paths[..., 1][flown]] = True
        self._mark_agent(view)
        return self.cells

    def _mark_agent(self, view: ExplorerView) -> None:
        cells = view.believed_cells()
        self.cells[torch.arange(cells.shape[0], device=cells.device), cells[:, 0], cells[:, 1]] = True


def known_area_m2(state: torch.Tensor, cell_size_m: float) -> torch.Tensor:
    """(B,) area (m^2) of the cells ``state`` marks known (FREE or OCCUPIED): ANS's explored area."""
    return (state != UNKNOWN).flatten(1).sum(1).float() * cell_size_m ** 2


def correct_area_m2(state: torch.Tensor, occupancy: torch.Tensor, cell_size_m: float) -> torch.Tensor:
    """(B,) area (m^2) of the cells ``state`` marks known whose label matches the ground truth.

    OccAnt's reward counts anticipated area that is correct: a FREE cell where ``occupancy`` is False, an
    OCCUPIED cell where it is True.
    """
    correct = ((state == FREE) & ~occupancy) | ((state == OCCUPIED) & occupancy)
    return correct.flatten(1).sum(1).float() * cell_size_m ** 2
