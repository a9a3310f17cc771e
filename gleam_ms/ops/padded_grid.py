"""Flat indexing of the maps with a one-cell ring: the key space both map updates work in.

Points beyond a map clamp onto the ring, so every key is valid without a per-point inside test and the ring
flags them (:mod:`gleam_ms.ops.mapping`).
"""

from __future__ import annotations

import math

import torch

__all__ = ["PaddedGrid", "mark_where"]


class PaddedGrid:
    """Flat indexing of B grids of (H + 2) x (W + 2) cells: the maps with a one-cell ring around them."""

    def __init__(self, B: int, H: int, W: int, device: torch.device) -> None:
        self.B, self.H, self.W = B, H, W
        self.size = B * (H + 2) * (W + 2)
        # Key of interior cell (i, j) of env b: env_base[b] + i * (W + 2) + j.
        self.env_base = torch.arange(B, device=device) * ((H + 2) * (W + 2)) + (W + 2) + 1
        self.key_dtype = torch.float32 if 2 * self.size < 2**24 else torch.float64  # keys reach 2 * size
        self.env_base_float = self.env_base.to(self.key_dtype)
        # Float type for the Bresenham keys of the passed cells (mapping.OccupancyGrid): exact for keys and for numerators up to
        # 2 L^2 + L, L <= max(H, W) + 1 steps per ray.
        longest = max(H, W) + 1
        exact_f32 = self.key_dtype == torch.float32 and 2 * longest**2 + longest < 2**24
        self.ray_dtype = torch.float32 if exact_f32 else torch.float64
        ring = torch.ones(B, H + 2, W + 2, dtype=torch.bool, device=device)
        ring[:, 1:-1, 1:-1] = False
        self.ring = ring.view(-1)
        self.ring_and_spare = torch.cat((self.ring, self.ring.new_zeros(1)))  # key -1: a spare slot, not ring
        # Bounds of padded (i, j) cells, as float32 (1, 2) rows, for clamping both axes at once.
        self.cell_min = torch.tensor([[-1.0, -1.0]], device=device)
        self.cell_max = torch.tensor([[float(H), float(W)]], device=device)
        # The four corners of a cell, relative to its (i, j) (angular_extent).
        self._corners = torch.tensor([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]], device=device)

    def interior(self, flat: torch.Tensor) -> torch.Tensor:
        """(B, H, W) interior of a (size,) padded tensor."""
        return flat.view(self.B, self.H + 2, self.W + 2)[:, 1:-1, 1:-1]

    def split(self, keys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(env, i, j) of padded keys (interior coordinates)."""
        per_env = (self.H + 2) * (self.W + 2)
        env, rest = keys // per_env, keys % per_env
        return env, rest // (self.W + 2) - 1, rest % (self.W + 2) - 1

    def polar(self, keys: torch.Tensor, sensor_units: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(env, azimuth rad, distance in cells) of cell centres ``keys`` seen from each env's sensor."""
        env, cell, sensor = self._cells_and_sensors(keys, sensor_units)
        return (env, *self._polar_of(cell, sensor))

    def _cells_and_sensors(self, keys: torch.Tensor, sensor_units: torch.Tensor
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(env (n,), cell (i, j) (n, 2) float32, the env's sensor (n, 2)) of padded keys."""
        env, i, j = self.split(keys)
        return env, torch.stack((i, j), dim=1).to(torch.float32), sensor_units.index_select(0, env)

    @staticmethod
    def _polar_of(cell: torch.Tensor, sensor: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        offset = cell + 0.5 - sensor
        return torch.atan2(offset[:, 1], offset[:, 0]), offset.norm(dim=1)

    def angular_extent(
        self, keys: torch.Tensor, sensor_units: torch.Tensor, bins: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Azimuth bins covered by the squares of cells ``keys``: (env, first bin, bin count, distance).

        Corner azimuths are taken relative to the centre's, so squares across the -pi/pi cut work.
        """
        env, cell, sensor = self._cells_and_sensors(keys, sensor_units)
        azimuth, distance = self._polar_of(cell, sensor)
        offset = cell[:, None] + self._corners - sensor[:, None]
        relative = torch.atan2(offset[..., 1], offset[..., 0]) - azimuth[:, None]
        relative = torch.remainder(relative + math.pi, 2 * math.pi) - math.pi
        scale = bins / (2 * math.pi)
        low, high = torch.aminmax(relative, dim=1)  # no indices: several times cheaper than min / max on CPU
        first = torch.floor((azimuth + low + math.pi) * scale).long()
        last = torch.floor((azimuth + high + math.pi) * scale).long()
        return env, first % bins, (last - first + 1).clamp(1, bins), distance


def mark_where(keys: torch.Tensor, select: torch.Tensor, size: int) -> torch.Tensor:
    """(size,) bool mask, True at the ``keys`` where ``select`` (same shapes; others may be out of range).

    Unselected keys are sent to a spare slot past the end, which avoids compacting the selection.
    ``keys`` may be integral floats.
    """
    mask = torch.zeros(size + 1, dtype=torch.bool, device=keys.device)
    # size + select * (keys - size), not torch.where (about 15x slower per element on CPU); exact for integral keys.
    index = torch.addcmul(torch.tensor(size, dtype=keys.dtype, device=keys.device), select.to(keys.dtype),
                          keys - size)
    mask.index_fill_(0, index.reshape(-1).long(), True)
    return mask[:size]
