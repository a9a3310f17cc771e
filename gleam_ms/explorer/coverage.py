"""Coverage bookkeeping: the 2D layout cells and 3D surface voxels the keyframes have observed, and when an
episode has covered enough (success) or stopped gaining (stagnation)."""

from __future__ import annotations

from typing import Optional, Sequence

import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.constants import OCCUPIED
from gleam_ms.explorer.state import EpisodeState
from gleam_ms.ops.depth import depth_to_points
from gleam_ms.ops.masks import and_per_env, code_equals
from gleam_ms.ops.metrics import SurfaceCoverage3D, layout_coverage, near_cells

__all__ = ["Coverage"]


class Coverage:
    """What the episodes have covered, scored against the scenes' ground truth.

    ``surface`` counts the observable 3D target voxels the scored images hit (3D coverage). With
    ``keeps_reconstruction`` (noisy inputs and true scoring apart) ``reconstruction`` collects the voxels the
    mapper's own inputs hit, what the 3D Chamfer distance measures; otherwise ``surface`` is both.

    Args:
        cfg: the task configuration (coverage tolerance and target, success and stagnation rules).
        layout: (B, H, W) bool the 2D coverage target.
        ground_truths: each env's :class:`~gleam_ms.core.scene.SceneGroundTruth` (the 3D targets).
        keeps_reconstruction: keep a second voxel grid for the mapper's inputs.
    """

    def __init__(self, cfg: ExploreConfig, layout: torch.Tensor, ground_truths: Sequence,
                 keeps_reconstruction: bool) -> None:
        self.cfg, self.layout = cfg, layout
        b, device = layout.shape[0], layout.device
        shape = SurfaceCoverage3D.grid_shape_for(ground_truths)
        self.surface = SurfaceCoverage3D(b, shape, device=device)
        self.reconstruction: Optional[SurfaceCoverage3D] = None
        if keeps_reconstruction:
            self.reconstruction = SurfaceCoverage3D(b, shape, device=device)

    @property
    def grids(self) -> list[SurfaceCoverage3D]:
        return [self.surface] if self.reconstruction is None else [self.surface, self.reconstruction]

    @property
    def mapped_surface(self) -> SurfaceCoverage3D:
        """The voxels the mapper's inputs hit: :attr:`surface` unless the two are kept apart."""
        return self.surface if self.reconstruction is None else self.reconstruction

    def reset(self, env_idx: torch.Tensor, ground_truths: Sequence) -> None:
        """Start the 3D targets of envs ``env_idx`` from their scenes' ground truths (in ``env_idx`` order)."""
        for grid in self.grids:
            grid.reset_from_ground_truth(env_idx, ground_truths, target=self.cfg.coverage_3d_voxels)

    def hit_voxels(self, grid: SurfaceCoverage3D, depth_m: torch.Tensor, intrinsic: torch.Tensor,
                   cam2world: torch.Tensor, dirty: torch.Tensor) -> None:
        """Mark the voxels one keyframe's images hit in ``grid`` (one of :attr:`grids`) for envs ``dirty``."""
        cfg = self.cfg
        # 3D coverage needs world points, but only of every stride-th pixel.
        points, valid = depth_to_points(depth_m, intrinsic, cam2world, far_m=cfg.camera_far_m,
                                        stride=cfg.coverage_3d_pixel_stride)
        grid.update(points, valid, env_mask=dirty)

    def update(self, episode: EpisodeState, scored_codes: torch.Tensor, dirty: torch.Tensor) -> None:
        """Count the keyframe just fused (envs ``dirty``; ``scored_codes`` the scored map's codes) into the
        episode's coverage, gain and stagnation window."""
        cfg = self.cfg
        # Tolerant matching: a wall face off the cell grid is often mapped into the neighbouring cell.
        occupied = code_equals(scored_codes, OCCUPIED)
        covered_now = near_cells(occupied, cfg.coverage_tolerance_cells) & self.layout
        episode.covered |= and_per_env(covered_now, dirty)
        previous = episode.coverage.clone()
        coverage = layout_coverage(episode.covered, self.layout)
        first = episode.first_keyframe & dirty
        episode.coverage_gain = torch.where(dirty & ~first, coverage - previous, torch.zeros_like(coverage))
        episode.coverage = torch.where(dirty, coverage, episode.coverage)
        window = torch.cat([episode.coverage_window[:, 1:], episode.coverage[:, None]], 1)
        episode.coverage_window = torch.where(dirty[:, None], window, episode.coverage_window)
        episode.coverage_3d = torch.where(dirty, self.surface.coverage(), episode.coverage_3d)
        if cfg.coverage_target == "surface":
            # The 3D surface coverage is the task's coverage, gain and stagnation window.
            episode.coverage = torch.where(dirty, episode.coverage_3d, episode.coverage)
            episode.coverage_gain = torch.where(dirty & ~first, episode.coverage - previous,
                                                torch.zeros_like(episode.coverage))
            episode.coverage_window[:, -1] = torch.where(dirty, episode.coverage, episode.coverage_window[:, -1])

    def layout_coverage(self, episode: EpisodeState) -> torch.Tensor:
        """(B,) the layout's coverage, whatever the task's coverage target."""
        return layout_coverage(episode.covered, self.layout)

    def success(self, episode: EpisodeState) -> torch.Tensor:
        """(B,) bool the episode has covered enough."""
        cfg = self.cfg
        if cfg.success_strictly_above:
            return episode.coverage > cfg.success_coverage
        return episode.coverage >= cfg.success_coverage

    def stagnated(self, episode: EpisodeState) -> torch.Tensor:
        """(B,) bool coverage gained less than ``stagnation_min_gain`` over the stagnation window."""
        cfg = self.cfg
        if not cfg.stagnation_keyframes:
            return torch.zeros_like(episode.collision)
        window_full = episode.keyframes >= (cfg.stagnation_min_keyframes or cfg.stagnation_keyframes)
        gain = episode.coverage_window[:, -1] - episode.coverage_window[:, 0]
        return window_full & (gain < cfg.stagnation_min_gain)
