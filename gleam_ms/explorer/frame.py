"""The global maps' frame: where each env's cell (0, 0) lies, the grid's shape and its cell size."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["EnvMapFrame"]


@dataclass(frozen=True)
class EnvMapFrame:
    """The frame of the (B, H, W) global maps: every env's grid has the same shape, its own origin.

    Row index grows along world +x, column index along +y (the maps' convention, :mod:`gleam_ms.ops.mapping`).
    """

    origin_xy: torch.Tensor
    """(B, 2) float32 world xy of each env's cell (0, 0), metres."""
    shape: tuple[int, int]
    """(H, W) cells."""
    cell_size_m: float
    """Edge of a cell, metres."""

    def cell_of(self, xy: torch.Tensor, clip: bool = True) -> torch.Tensor:
        """(B, 2) long cells holding world ``xy`` (B, 2); with ``clip``, clamped onto the grid."""
        cells = torch.floor((xy - self.origin_xy) / self.cell_size_m).long()
        if clip:
            h, w = self.shape
            cells = torch.stack([cells[:, 0].clamp(0, h - 1), cells[:, 1].clamp(0, w - 1)], -1)
        return cells

    def cell_centres(self, cells: torch.Tensor) -> torch.Tensor:
        """World xy (B, 2) of the centres of ``cells`` (B, 2) long."""
        return self.origin_xy + (cells.float() + 0.5) * self.cell_size_m

    def shift_cells(self, paths: torch.Tensor, shift_xy: torch.Tensor) -> torch.Tensor:
        """(B, L, 2) map cells moved by ``shift_xy`` (B, 2) metres (cell centres shifted, then floored); -1
        padding kept."""
        cell = self.cell_size_m
        centres = self.origin_xy[:, None] + (paths.float() + 0.5) * cell + shift_xy[:, None]
        shifted = torch.floor((centres - self.origin_xy[:, None]) / cell).long()
        return torch.where(paths >= 0, shifted, paths)
