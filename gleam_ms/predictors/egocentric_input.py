"""The occupancy predictors' input: a world-aligned crop of the agent's global map around its cell.

The crop is ``size x size`` global-map cells whose centre cell ``(size // 2, size // 2)`` is the agent's cell;
it is not rotated with the agent's heading (the map is already in the world frame, and an axis-aligned crop
pastes back onto the global map cell for cell). Cells outside the global map read as unknown.
"""

from __future__ import annotations


import torch

from gleam_ms.core.constants import FREE, OCCUPIED
from gleam_ms.explorer.view import ExplorerView

__all__ = ["crop_window", "crop_grid", "local_map_input", "paste_grid"]


def crop_window(view: ExplorerView, size: int) -> torch.Tensor:
    """(B, 2) long global cells of the crops' top-left corners (may be negative or past the map).

    Args:
        view: a policy view (reads ``believed_cells()``).
        size: crop edge in cells.
    """
    if int(size) < 1:
        raise ValueError(f"crop size must be >= 1 cell, got {size}")
    return view.believed_cells() - int(size) // 2


def crop_grid(grid: torch.Tensor, top_left: torch.Tensor, size: int, fill: float = 0) -> torch.Tensor:
    """Crops ``grid[b, i0:i0+size, j0:j0+size]`` per env, ``fill`` where the window leaves the grid.

    Args:
        grid: (B, H, W) or (B, C, H, W) tensor.
        top_left: (B, 2) long top-left cell of each window.
        size: window edge in cells.
        fill: value of cells outside the grid.

    Returns:
        (B, size, size) or (B, C, size, size), the dtype of ``grid``.
    """
    squeeze = grid.dim() == 3
    g = grid[:, None] if squeeze else grid
    b, c, h, w = g.shape
    steps = torch.arange(size, device=g.device)
    rows = top_left[:, 0, None].to(g.device) + steps[None]  # (B, S)
    cols = top_left[:, 1, None].to(g.device) + steps[None]
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]  # (B, S, S)
    env_ix = torch.arange(b, device=g.device)[:, None, None]
    out = g.permute(0, 2, 3, 1)[env_ix, rows.clamp(0, h - 1)[:, :, None], cols.clamp(0, w - 1)[:, None, :]]
    out = torch.where(inside[..., None], out, torch.full_like(out, fill)).permute(0, 3, 1, 2)
    return out[:, 0] if squeeze else out


def paste_grid(grid: torch.Tensor, window: torch.Tensor, top_left: torch.Tensor,
               where: torch.Tensor) -> torch.Tensor:
    """A copy of ``grid`` (B, H, W) with ``window`` (B, S, S) written at ``top_left`` where ``where`` (B, S, S).

    Window cells that fall outside the grid are dropped.
    """
    b, h, w = grid.shape
    size = window.shape[-1]
    steps = torch.arange(size, device=grid.device)
    rows = (top_left[:, 0, None].to(grid.device) + steps[None])[:, :, None].expand(b, size, size)
    cols = (top_left[:, 1, None].to(grid.device) + steps[None])[:, None, :].expand(b, size, size)
    keep = where & (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    env_ix = torch.arange(b, device=grid.device)[:, None, None].expand(b, size, size)
    out = grid.clone()
    out[env_ix[keep], rows[keep], cols[keep]] = window[keep].to(grid.dtype)
    return out


def local_map_input(view: ExplorerView, size: int = 64) -> torch.Tensor:
    """(B, 2, size, size) float network input: known-occupied and known-free cells of the agent's map.

    Args:
        view: a policy view (reads ``map_state()`` and ``believed_cells()``).
        size: crop edge in global-map cells (0.1 m each by default).

    Returns:
        Channel 0 is 1 on cells observed OCCUPIED, channel 1 on cells observed FREE; unknown cells and cells
        outside the map are 0 in both.
    """
    state = view.map_state()
    channels = torch.stack([state == OCCUPIED, state == FREE], 1).float()
    return crop_grid(channels, crop_window(view, size), size, fill=0.0)
