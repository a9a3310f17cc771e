"""Exploration metrics: 2D layout coverage, 3D surface coverage, AUC, Chamfer distance.

All batched over envs where that makes sense; empty inputs give defined values (documented per
function) instead of crashes.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
import torch

from gleam_ms.scene import SceneGroundTruth


def layout_coverage(observed_occupied: torch.Tensor, layout: torch.Tensor) -> torch.Tensor:
    """Fraction of layout cells observed as occupied, per env.

    Args:
        observed_occupied: (B, H, W) bool, cells the agent has (ever) marked occupied.
        layout: (B, H, W) bool, the coverage target.
    Returns:
        (B,) float32; 0 for an env whose layout is empty.
    """
    if observed_occupied.shape != layout.shape or observed_occupied.dim() != 3:
        raise ValueError(f"need two (B, H, W) masks of equal shape, got {tuple(observed_occupied.shape)} "
                         f"and {tuple(layout.shape)}")
    hit = (observed_occupied & layout).flatten(1).sum(1).float()
    total = layout.flatten(1).sum(1).float()
    return torch.where(total > 0, hit / total.clamp(min=1), torch.zeros_like(hit))


class SurfaceCoverage3D:
    """Per-env dense voxel grids of "seen" voxels against ground-truth surface voxels.

    A voxel counts as seen once any depth point falls into it. Coverage = seen surface voxels /
    surface voxels (0 for an env without surface voxels).
    """

    def __init__(self, gt_mask: torch.Tensor, voxel_origin: torch.Tensor, voxel_size_m: torch.Tensor):
        """
        Args:
            gt_mask: (B, X, Y, Z) bool ground-truth surface voxels (padded to a common shape).
            voxel_origin: (B, 3) float world corner of voxel (0, 0, 0) per env.
            voxel_size_m: (B, 3) float voxel edges per env.
        """
        if gt_mask.dim() != 4 or gt_mask.dtype != torch.bool:
            raise ValueError(f"gt_mask must be a (B, X, Y, Z) bool tensor, got {tuple(gt_mask.shape)} {gt_mask.dtype}")
        self.gt_mask = gt_mask
        self.voxel_origin = voxel_origin.float()
        self.voxel_size_m = voxel_size_m.float()
        self.seen = torch.zeros_like(gt_mask)
        self._gt_counts = gt_mask.flatten(1).sum(1).float()

    @classmethod
    def from_ground_truth(cls, per_env: Sequence[SceneGroundTruth], device="cpu") -> "SurfaceCoverage3D":
        """Build the grids from one :class:`SceneGroundTruth` per env."""
        shape = np.max([gt.voxel_shape for gt in per_env], axis=0)
        mask = torch.zeros(len(per_env), *shape.tolist(), dtype=torch.bool, device=device)
        for b, gt in enumerate(per_env):
            idx = torch.as_tensor(np.asarray(gt.surface_voxels, np.int64), device=device).reshape(-1, 3)
            mask[b, idx[:, 0], idx[:, 1], idx[:, 2]] = True
        origin = torch.as_tensor(np.stack([gt.voxel_origin for gt in per_env]), dtype=torch.float32, device=device)
        size = torch.as_tensor(np.stack([gt.voxel_size_m for gt in per_env]), dtype=torch.float32, device=device)
        return cls(mask, origin, size)

    def reset(self, env_idx: torch.Tensor) -> None:
        """Forget what envs ``env_idx`` have seen."""
        self.seen[env_idx] = False

    def update(self, points: torch.Tensor, valid: torch.Tensor) -> None:
        """Mark the voxels containing ``points`` (B, N, 3) where ``valid`` (B, N) bool."""
        b, n, _ = points.shape
        shape = torch.tensor(self.seen.shape[1:], device=points.device)
        idx = torch.floor((points - self.voxel_origin[:, None]) / self.voxel_size_m[:, None]).long()
        ok = valid & ((idx >= 0) & (idx < shape)).all(-1)
        env = torch.arange(b, device=points.device)[:, None].expand(b, n)
        self.seen[env[ok], idx[..., 0][ok], idx[..., 1][ok], idx[..., 2][ok]] = True

    def coverage(self) -> torch.Tensor:
        """(B,) float32 fraction of ground-truth surface voxels seen."""
        hit = (self.seen & self.gt_mask).flatten(1).sum(1).float()
        return torch.where(self._gt_counts > 0, hit / self._gt_counts.clamp(min=1), torch.zeros_like(hit))

    def seen_voxel_centres(self, env: int) -> torch.Tensor:
        """(M, 3) world centres of the voxels env ``env`` has seen (for Chamfer distances)."""
        idx = torch.nonzero(self.seen[env]).float()
        return self.voxel_origin[env] + (idx + 0.5) * self.voxel_size_m[env]


def auc(coverage_curve: torch.Tensor, budget: int = 50) -> torch.Tensor:
    """Mean coverage over a keyframe budget, coverage held at its last value after termination.

    Args:
        coverage_curve: (B, T) coverage after each keyframe, T <= budget (T = 0 gives 0).
    Returns:
        (B,) float32.
    """
    if coverage_curve.dim() != 2:
        raise ValueError(f"coverage_curve must be (B, T), got {tuple(coverage_curve.shape)}")
    b, t = coverage_curve.shape
    if t > budget:
        raise ValueError(f"coverage curve has {t} keyframes, more than the budget {budget}")
    if t == 0:
        return torch.zeros(b, dtype=torch.float32, device=coverage_curve.device)
    held = coverage_curve[:, -1:].expand(b, budget - t)
    return torch.cat([coverage_curve, held], 1).float().mean(1)


def chamfer_distance(gt_points: torch.Tensor | np.ndarray, observed_points: torch.Tensor | np.ndarray,
                     chunk: int = 4096) -> float:
    """Mono-directional Chamfer distance: mean distance from each GT point to its nearest observed point.

    Works in 2D or 3D (same last dimension). Returns metres; ``inf`` if nothing was observed and
    ``0.0`` if there are no GT points.
    """
    gt = torch.as_tensor(np.asarray(gt_points) if not isinstance(gt_points, torch.Tensor) else gt_points).float()
    obs = torch.as_tensor(np.asarray(observed_points) if not isinstance(observed_points, torch.Tensor)
                          else observed_points).float().to(gt.device)
    if gt.dim() != 2 or obs.dim() != 2 or (len(obs) and gt.shape[1] != obs.shape[1]):
        raise ValueError(f"need (N, D) and (M, D) point sets, got {tuple(gt.shape)} and {tuple(obs.shape)}")
    if len(gt) == 0:
        return 0.0
    if len(obs) == 0:
        return float("inf")
    total = 0.0
    for start in range(0, len(gt), chunk):
        d = torch.cdist(gt[start:start + chunk], obs)
        total += float(d.min(1).values.sum())
    return total / len(gt)


def trajectory_length(path_lengths_m: torch.Tensor) -> torch.Tensor:
    """Total flown distance (B,) from per-keyframe path lengths (B, T) in metres."""
    return path_lengths_m.sum(-1)
