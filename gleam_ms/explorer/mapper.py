"""The agents' 2D maps: log-odds occupancy fused from depth keyframes, and the codes policies and coverage read."""

from __future__ import annotations

from typing import Optional

import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.constants import OCCUPIED, UNKNOWN
from gleam_ms.explorer.frame import EnvMapFrame
from gleam_ms.ops.mapping import OccupancyGrid
from gleam_ms.ops.masks import code_not_equals, set_codes_where

__all__ = ["Mapper"]


class Mapper:
    """The global occupancy maps of every env and their cached codes.

    ``grid`` is the map the agent builds from its (possibly noisy) inputs: what it plans on. With
    ``keeps_truth_map`` (the "observation" noise model with noise on) a second grid, ``truth_grid``, is fused from
    the true images at the true pose and scores coverage; otherwise one map is both.

    Args:
        cfg: the task configuration (cell size, flight height, height band, camera range, the fence rule).
        frame: the maps' frame.
        fence: (B, H, W) bool the building navigation is fenced to (``fence_to_interior``), or None for none.
        keeps_truth_map: keep a second map of the true inputs.
    """

    def __init__(self, cfg: ExploreConfig, frame: EnvMapFrame, fence: Optional[torch.Tensor],
                 keeps_truth_map: bool) -> None:
        self.cfg, self.frame, self.fence = cfg, frame, fence
        b, device = frame.origin_xy.shape[0], frame.origin_xy.device
        self.grid = OccupancyGrid(b, frame.shape, cell_size_m=cfg.map_cell_size_m, device=device)
        self.truth_grid: Optional[OccupancyGrid] = None
        if keeps_truth_map:
            self.truth_grid = OccupancyGrid(b, frame.shape, cell_size_m=cfg.map_cell_size_m, device=device)
        self.refresh_codes()

    @property
    def grids(self) -> list[OccupancyGrid]:
        return [self.grid] if self.truth_grid is None else [self.grid, self.truth_grid]

    def reset(self, env_idx: torch.Tensor) -> None:
        """Forget the maps of envs ``env_idx``."""
        for grid in self.grids:
            grid.reset(env_idx, self.frame.origin_xy[env_idx])

    def clamp_sensor_xy(self, sensor_xy: torch.Tensor) -> torch.Tensor:
        """A drifted belief can leave the map near its border: rays then start from the nearest border cell
        (points beyond the grid are handled by the mapper)."""
        cell = self.cfg.map_cell_size_m
        low = self.grid.origin_xy + 0.5 * cell
        high = self.grid.origin_xy + (torch.tensor(self.grid.shape, device=sensor_xy.device) - 0.5) * cell
        return torch.minimum(torch.maximum(sensor_xy, low), high)

    def integrate(self, grid: OccupancyGrid, depth_m: torch.Tensor, intrinsic: torch.Tensor, cam2world: torch.Tensor,
                  sensor_xy: torch.Tensor, dirty: torch.Tensor) -> None:
        """Fuse one keyframe's images into ``grid`` (one of :attr:`grids`) for envs ``dirty``."""
        cfg = self.cfg
        grid.integrate_depth(depth_m, intrinsic, cam2world, sensor_xy, cfg.flight_height_m,
                             band_m=cfg.map_height_band_m, env_mask=dirty, far_m=cfg.camera_far_m)

    def refresh_codes(self) -> None:
        """Cache the maps' codes (raw, scored and fenced for the policies): they change only at keyframes and
        resets."""
        self.codes = self.grid.state()
        """(B, H, W) uint8 the map as the mapper built it."""
        self.scored_codes = self.codes if self.truth_grid is None else self.truth_grid.state()
        """(B, H, W) uint8 the map coverage scores."""
        self.policy_codes = self.codes
        """(B, H, W) uint8 what every policy and the planner see: with ``fence_to_interior``, cells outside the
        building's fence that the map has seen are OCCUPIED (out of bounds); unseen ones stay UNKNOWN."""
        if self.cfg.fence_to_interior and self.fence is not None:
            out_of_bounds = ~self.fence & code_not_equals(self.codes, UNKNOWN)
            self.policy_codes = set_codes_where(out_of_bounds, OCCUPIED, self.codes)
