"""Evaluation metrics, batched over envs: layout coverage, 3D surface coverage, AUC, Chamfer distance,
trajectory length.

Protocol (reference spec section 8): coverage is the fraction of ground-truth layout cells ever
observed as occupied, where a layout cell counts as observed when an observed occupied cell lies within
``tolerance_cells`` of it (Chebyshev distance, so one cell = the 8-neighbourhood; 0 = the reference code's
exact matching; see docs/design.md); AUC is the mean coverage over the keyframe budget with the curve held at its
last value after the episode ends; "CD" is the mono-directional mean distance from ground-truth points
to the nearest observed point (reported here in metres, the reference code printed centimetres).

Defined results for degenerate input: coverage of an empty target is 0; Chamfer distance with nothing
observed is ``inf``, and with an empty ground truth it is ``nan`` (undefined).
"""

from __future__ import annotations

import math

from typing import Optional, Sequence, Union

import numpy as np
import torch

from gleam_ms.ops.masks import as_float, flat_nonzero

__all__ = [
    "layout_coverage",
    "near_cells",
    "SurfaceCoverage3D",
    "auc",
    "chamfer_distance",
    "chamfer_distance_batched",
    "layout_chamfer_distance",
    "trajectory_length",
]

ArrayLike = Union[np.ndarray, torch.Tensor]


def _ratio(numerator: torch.Tensor, denominator: torch.Tensor) -> torch.Tensor:
    """numerator / denominator as float32, 0 where the denominator is 0."""
    num, den = numerator.to(torch.float32), denominator.to(torch.float32)
    return torch.where(den > 0, num / den.clamp_min(1.0), torch.zeros_like(num))


def near_cells(mask: torch.Tensor, radius_cells: int) -> torch.Tensor:
    """(B, H, W) bool: cells within Chebyshev distance ``radius_cells`` of a True cell of ``mask`` (B, H, W)."""
    if radius_cells < 0:
        raise ValueError(f"radius_cells must be >= 0, got {radius_cells}")
    if radius_cells == 0:
        return mask
    # A separable box dilation by shifted ORs of the bool mask: the same cells as a max_pool2d on floats
    # at a fiftieth of the cost on CPU (this runs on the whole map every keyframe).
    r, (H, W) = radius_cells, mask.shape[-2:]
    padded = torch.nn.functional.pad(mask, (r, r, r, r))
    rows = padded[:, :H].clone()
    for k in range(1, 2 * r + 1):
        rows |= padded[:, k : k + H]
    out = rows[:, :, :W].clone()
    for k in range(1, 2 * r + 1):
        out |= rows[:, :, k : k + W]
    return out


def layout_coverage(observed_occupied: torch.Tensor, layout: torch.Tensor, tolerance_cells: int = 0) -> torch.Tensor:
    """Fraction of layout cells observed: (B, H, W) bool, (B, H, W) bool -> (B,) float32 (0 if no layout).

    A layout cell is observed when an ``observed_occupied`` cell lies within ``tolerance_cells`` of it
    (:func:`near_cells`); 0 is exact matching.
    """
    if observed_occupied.shape != layout.shape or layout.dim() != 3:
        raise ValueError(f"need two (B, H, W) masks, got {tuple(observed_occupied.shape)} and {tuple(layout.shape)}")
    if observed_occupied.dtype != torch.bool or layout.dtype != torch.bool:
        raise ValueError("observed_occupied and layout must be bool tensors")
    hits = near_cells(observed_occupied, tolerance_cells) & layout
    return _ratio(hits.sum(dim=(1, 2)), layout.sum(dim=(1, 2)))


TARGETS_3D = ("observable", "all")
"""What 3D coverage counts: the surface voxels the rig can see from the navigable space, or every surface voxel."""


def _in_voxels(points: np.ndarray, voxels: np.ndarray, origin, size, shape) -> np.ndarray:
    """(N,) bool: which of ``points`` (N, 3) lie in one of ``voxels`` (K, 3) of the grid (origin, size, shape)."""
    grid = np.zeros(tuple(int(n) for n in shape), bool)
    if len(voxels):
        grid[tuple(np.asarray(voxels, np.int64).T)] = True
    ijk = np.floor((points - np.asarray(origin, np.float32)) / np.asarray(size, np.float32)).astype(np.int64)
    ok = ((ijk >= 0) & (ijk < np.asarray(shape))).all(1)
    out = np.zeros(len(points), bool)
    out[ok] = grid[tuple(ijk[ok].T)]
    return out


class SurfaceCoverage3D:
    """Fraction of ground-truth surface voxels that contain at least one observed depth point.

    Holds, per env, a dense (X, Y, Z) "hit" grid and the ground-truth surface mask, both padded to one
    grid shape for the batch (the largest scene's ``voxel_shape``); each env keeps its own
    ``voxel_origin`` and ``voxel_size_m``. Points outside the grid are ignored.
    """

    def __init__(self, num_envs: int, grid_shape: tuple[int, int, int], device: Union[str, torch.device] = "cpu"):
        if len(grid_shape) != 3 or min(grid_shape) < 1:
            raise ValueError(f"grid_shape must be three positive sizes, got {grid_shape}")
        self.num_envs = num_envs
        self.grid_shape = tuple(int(n) for n in grid_shape)
        self.device = torch.device(device)
        # One spare slot past the voxels, always "seen": points outside the grid (or invalid) are keyed to it, so
        # update() drops them with the same gather that drops already-seen voxels.
        self._hit_with_spare = torch.zeros(num_envs * math.prod(self.grid_shape) + 1, dtype=torch.bool,
                                           device=self.device)
        self._hit_with_spare[-1] = True
        # Constants of _voxel_keys: the grid's sizes per axis, the flat key's weights, the spare slot's key.
        X, Y, Z = self.grid_shape
        spare = float(num_envs * X * Y * Z)
        self._grid_last_planes = torch.tensor([X - 1, Y - 1, Z - 1], dtype=torch.float32,
                                              device=self.device)[:, None, None]
        # Keys are computed in float32 where every key is an exact float32 integer (below 2^24), else float64.
        key_dtype = torch.float32 if spare < 2**24 else torch.float64
        self._key_weights = torch.tensor([Y * Z, Z, 1], dtype=key_dtype, device=self.device)
        self._spare_key = torch.tensor(spare, dtype=key_dtype, device=self.device)
        self._env_base_minus_spare = (torch.arange(num_envs, dtype=torch.float64, device=self.device)[:, None]
                                      * (X * Y * Z) - spare).to(key_dtype)
        self.surface = torch.zeros_like(self.hit)
        """(B, X, Y, Z) bool: ground-truth surface voxels."""
        self.voxel_origin = torch.zeros(num_envs, 3, device=self.device)
        """(B, 3) float32 world corner of voxel (0, 0, 0), metres."""
        self.voxel_size_m = torch.ones(num_envs, 3, device=self.device)
        """(B, 3) float32 voxel edge lengths, metres."""
        self._surface_points: list[Optional[torch.Tensor]] = [None] * num_envs
        # Running counts keep coverage() O(B) instead of a pass over every voxel per keyframe.
        self._seen_surface = torch.zeros(num_envs, dtype=torch.float32, device=self.device)
        self._surface_total = torch.zeros(num_envs, dtype=torch.float32, device=self.device)

    @property
    def hit(self) -> torch.Tensor:
        """(B, X, Y, Z) bool: voxels that contained a depth point since the env's reset (a view: write in place)."""
        return self._hit_with_spare[:-1].view(self.num_envs, *self.grid_shape)

    @classmethod
    def from_ground_truth(
        cls, ground_truths: Sequence, device: Union[str, torch.device] = "cpu"
    ) -> "SurfaceCoverage3D":
        """One env per SceneGroundTruth-like object, targets loaded."""
        coverage = cls(len(ground_truths), cls.grid_shape_for(ground_truths), device)
        coverage.reset_from_ground_truth(torch.arange(len(ground_truths)), ground_truths)
        return coverage

    @staticmethod
    def grid_shape_for(ground_truths: Sequence) -> tuple[int, int, int]:
        """Smallest grid shape that holds every scene's ``voxel_shape`` (SceneGroundTruth-like objects)."""
        shapes = np.array([gt.voxel_shape for gt in ground_truths])
        return tuple(int(n) for n in shapes.max(axis=0))  # type: ignore[return-value]

    def reset(
        self,
        env_idx: torch.Tensor,
        surface_voxels: Optional[Sequence[ArrayLike]] = None,
        voxel_origin: Optional[ArrayLike] = None,
        voxel_size_m: Optional[ArrayLike] = None,
    ) -> None:
        """Clear what envs ``env_idx`` ((n,) long) have seen and, if given, load new targets.

        Args:
            env_idx: (n,) long envs to reset.
            surface_voxels: n index arrays, each (M_e, 3) int (i, j, k) of that env's surface voxels;
                None keeps the current targets (same scene again).
            voxel_origin: (n, 3) float world corner of voxel (0, 0, 0) per env, metres.
            voxel_size_m: (n, 3) float voxel edges per env, metres.
        """
        env_idx = torch.as_tensor(env_idx, dtype=torch.long, device=self.device)
        n = env_idx.shape[0]
        if surface_voxels is None:
            self.hit[env_idx] = False
            self._seen_surface[env_idx] = 0.0
            return
        if voxel_origin is None or voxel_size_m is None:
            raise ValueError("new surface_voxels need voxel_origin and voxel_size_m")
        if len(surface_voxels) != n:
            raise ValueError(f"got {len(surface_voxels)} surface voxel lists for {n} envs")
        origin = torch.as_tensor(voxel_origin, dtype=torch.float32, device=self.device).reshape(n, 3)
        size = torch.as_tensor(voxel_size_m, dtype=torch.float32, device=self.device).reshape(n, 3)
        if bool((size <= 0).any()):
            raise ValueError("voxel_size_m must be positive")
        self.hit[env_idx] = False
        self.surface[env_idx] = False
        self.voxel_origin[env_idx] = origin
        self.voxel_size_m[env_idx] = size
        limit = torch.tensor(self.grid_shape, device=self.device)
        for row, voxels in zip(env_idx.tolist(), surface_voxels):  # n index lists of different lengths
            ijk = torch.as_tensor(np.asarray(voxels), dtype=torch.long, device=self.device).reshape(-1, 3)
            if bool(((ijk < 0) | (ijk >= limit)).any()):
                raise ValueError(f"surface voxels of env {row} lie outside the grid {self.grid_shape}")
            self.surface[row, ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
            self._surface_points[row] = None
        self._seen_surface[env_idx] = 0.0
        self._surface_total[env_idx] = self.surface[env_idx].flatten(1).sum(1).float()

    def reset_from_ground_truth(self, env_idx: torch.Tensor, ground_truths: Sequence, target: str = "observable") -> None:
        """:meth:`reset` from SceneGroundTruth-like objects: ``target`` "observable" counts their
        ``observable_voxels`` (what the rig can see), "all" their ``surface_voxels``. The ``surface_points`` in the
        target's voxels are kept for Chamfer distances."""
        if target not in TARGETS_3D:
            raise ValueError(f"target must be one of {TARGETS_3D}, got {target!r}")
        voxels = [np.asarray(gt.observable_voxels if target == "observable" else gt.surface_voxels)
                  for gt in ground_truths]
        self.reset(
            env_idx,
            voxels,
            np.stack([np.asarray(gt.voxel_origin, np.float32) for gt in ground_truths]),
            np.stack([np.asarray(gt.voxel_size_m, np.float32) for gt in ground_truths]),
        )
        for row, gt, target_voxels in zip(torch.as_tensor(env_idx).tolist(), ground_truths, voxels):
            points = getattr(gt, "surface_points", None)
            if points is not None:
                points = np.asarray(points, np.float32)
                if target == "observable":
                    points = points[_in_voxels(points, target_voxels, gt.voxel_origin, gt.voxel_size_m, gt.voxel_shape)]
                self._surface_points[row] = torch.as_tensor(points, device=self.device)

    def surface_points(self, env: int) -> torch.Tensor:
        """(N, 3) ground-truth surface points of env ``env`` (loaded by :meth:`reset_from_ground_truth`)."""
        points = self._surface_points[env]
        if points is None:
            raise AttributeError(f"env {env} has no surface points (targets not loaded from a ground truth)")
        return points

    def observed_voxel_centres(self, env: int) -> torch.Tensor:
        """(M, 3) world centres of the voxels env ``env`` has seen (for Chamfer distances)."""
        ijk = torch.nonzero(self.hit[env]).to(torch.float32)
        return self.voxel_origin[env] + (ijk + 0.5) * self.voxel_size_m[env]

    def update(self, points: torch.Tensor, valid: torch.Tensor, env_mask: Optional[torch.Tensor] = None) -> None:
        """Mark the voxels containing ``points`` (B, N, 3) world metres where ``valid`` (B, N) bool.

        ``env_mask`` (B,) bool limits the update to some envs.
        """
        B, (X, Y, Z) = self.num_envs, self.grid_shape
        if points.dim() != 3 or points.shape[0] != B or points.shape[2] != 3:
            raise ValueError(f"points must be ({B}, N, 3), got {tuple(points.shape)}")
        if valid.shape != points.shape[:2] or valid.dtype != torch.bool:
            raise ValueError(f"valid must be a {tuple(points.shape[:2])} bool tensor")
        points, valid = points.to(self.device), valid.to(self.device)
        key = self._voxel_keys(points, valid, None if env_mask is None else env_mask.to(self.device))
        # Only voxels not seen before go on: after the first keyframes that is a small share of the points.
        # (Compactions by flat_nonzero: boolean-mask indexing runs torch.nonzero, several times dearer on CPU.)
        new = key.index_select(0, flat_nonzero(~self._hit_with_spare.index_select(0, key)))
        if new.numel() == 0:
            return
        # Surface voxels seen for the first time (with repeats).
        fresh = new.index_select(0, flat_nonzero(self.surface.view(-1).index_select(0, new)))
        if fresh.numel():
            if self._hit_with_spare.numel() < 2**31:
                fresh = fresh.to(torch.int32)  # int32 keys deduplicate about 3x faster than int64 ones on CPU
            fresh = torch.unique(fresh, sorted=False)
            self._seen_surface += torch.bincount(fresh // (X * Y * Z), minlength=B).float()
        self._hit_with_spare.index_fill_(0, new, True)

    def target_voxels_hit(self, points: torch.Tensor, valid: torch.Tensor) -> list[torch.Tensor]:
        """Per env, the sorted flat indices (into that env's ``grid_shape`` block) of the target voxels that
        ``points`` (B, N, 3) hit where ``valid`` (B, N) bool, whether seen before or not. Nothing is marked: this
        asks what a keyframe *would* add (the privileged oracle's view sets), with the keys :meth:`update` uses."""
        B, (X, Y, Z) = self.num_envs, self.grid_shape
        key = self._voxel_keys(points.to(self.device), valid.to(self.device), None)
        key = key.index_select(0, flat_nonzero(key < B * X * Y * Z))
        key = key.index_select(0, flat_nonzero(self.surface.view(-1).index_select(0, key)))
        key = torch.unique(key)  # sorted
        env = torch.div(key, X * Y * Z, rounding_mode="floor")
        counts = torch.bincount(env, minlength=B).tolist()
        return [part - row * (X * Y * Z) for row, part in enumerate(torch.split(key, counts))]

    def _voxel_keys(self, points: torch.Tensor, valid: torch.Tensor, env_mask: Optional[torch.Tensor]) -> torch.Tensor:
        """(B * N,) long flat voxel keys of ``points`` (B, N, 3); the spare slot for invalid points, points outside
        the grid and the points of envs that ``env_mask`` (B,) bool leaves out (None: none).

        All three coordinate planes at once (``depth_to_points`` stores them planar, so the (3, B, N) view is
        contiguous), with the floats of ``floor((p - origin) / size)`` per axis.
        """
        planes = points.permute(2, 0, 1)  # (3, B, N)
        # In place after the first op: fewer fresh (B, N) planes, which cost page faults on CPU.
        index = (planes - self.voxel_origin.T[:, :, None]).div_(self.voxel_size_m.T[:, :, None]).floor_()
        # 0 <= index <= n - 1 on every axis <=> index (n - 1 - index) >= 0 on every axis (integral floats; NaN and
        # +-inf give NaN or -inf): float products, minima and a comparison written as 0/1 floats (masks.py: bool
        # outputs and bool operands of float ops take CPU's slow paths).
        span = (self._grid_last_planes - index).mul_(index)
        weights = self._key_weights
        inside = torch.ge(torch.minimum(torch.minimum(span[0], span[1]), span[2]), 0,
                          out=torch.empty(valid.shape, dtype=weights.dtype, device=valid.device))
        inside.mul_(as_float(valid).to(weights.dtype))
        if env_mask is not None:
            inside.mul_(as_float(env_mask).to(weights.dtype)[:, None])
        # i (Y Z) + j Z + k + env base as one product: exact, since every key of a voxel is an integer the key type
        # holds exactly. A non-finite point (never inside) must not poison the product with inside below.
        key = torch.tensordot(weights, index.view(3, -1).to(weights.dtype), dims=1).view_as(valid)
        key.nan_to_num_(0.0, 0.0, 0.0)
        # spare + inside * (key + base - spare): exact for integral keys, and cheaper than torch.where on CPU.
        return torch.addcmul(self._spare_key, inside, key.add_(self._env_base_minus_spare)).long().view(-1)

    def load_hits(self, env_idx: torch.Tensor, hit: torch.Tensor) -> None:
        """Set what envs ``env_idx`` ((n,) long) have seen to ``hit`` ((n, X, Y, Z) bool), e.g. a saved state.

        The targets stay; the running count of seen surface voxels is recounted from ``hit``.
        """
        env_idx = torch.as_tensor(env_idx, dtype=torch.long, device=self.device)
        hit = torch.as_tensor(hit, device=self.device).to(torch.bool)
        if hit.shape != (env_idx.shape[0], *self.grid_shape):
            raise ValueError(f"hit must be ({env_idx.shape[0]}, {', '.join(map(str, self.grid_shape))}), "
                             f"got {tuple(hit.shape)}")
        self.hit[env_idx] = hit
        self._seen_surface[env_idx] = (hit & self.surface[env_idx]).flatten(1).sum(1).float()

    def coverage(self) -> torch.Tensor:
        """(B,) float32 observed surface voxels / surface voxels (0 for an empty target)."""
        return _ratio(self._seen_surface, self._surface_total)


def auc(coverage_curve: torch.Tensor, budget: int = 50) -> torch.Tensor:
    """Area under the coverage curve over a keyframe budget.

    Args:
        coverage_curve: (B, T) coverage after keyframes 0..T-1 (T <= budget; T = 0 gives 0); an episode
            that ended early is held at its last value up to the budget.
        budget: number of keyframes.

    Returns:
        (B,) float32 mean coverage over the ``budget`` keyframes.
    """
    if coverage_curve.dim() != 2 or coverage_curve.shape[1] > budget:
        raise ValueError(f"coverage_curve must be (B, T) with T <= {budget}, got {tuple(coverage_curve.shape)}")
    curve = coverage_curve.to(torch.float32)
    if curve.shape[1] == 0:  # nothing observed yet
        return torch.zeros(curve.shape[0], dtype=torch.float32, device=curve.device)
    held = curve[:, -1:].expand(-1, budget - curve.shape[1])
    return torch.cat((curve, held), dim=1).mean(dim=1)


def chamfer_distance_batched(
    gt_points: torch.Tensor,
    gt_valid: torch.Tensor,
    observed_points: torch.Tensor,
    observed_valid: torch.Tensor,
    max_pairs: int = 1 << 22,
) -> torch.Tensor:
    """Mono-directional Chamfer distance per env: mean over valid GT points of the nearest valid observed point.

    Args:
        gt_points: (B, N, D) float, D = 2 or 3, metres (padded).
        gt_valid: (B, N) bool.
        observed_points: (B, M, D) float, metres (padded).
        observed_valid: (B, M) bool.
        max_pairs: memory bound, number of GT x observed distances computed at once.

    Returns:
        (B,) float32 metres; ``inf`` where nothing was observed, ``nan`` where the GT is empty.
    """
    if gt_points.dim() != 3 or observed_points.dim() != 3 or gt_points.shape[2] != observed_points.shape[2]:
        raise ValueError(f"need (B, N, D) and (B, M, D) points, got {tuple(gt_points.shape)} "
                         f"and {tuple(observed_points.shape)}")
    if gt_valid.shape != gt_points.shape[:2] or observed_valid.shape != observed_points.shape[:2]:
        raise ValueError("validity masks must be (B, N) and (B, M)")
    B, N, _ = gt_points.shape
    M = observed_points.shape[1]
    gt = gt_points.to(torch.float32)
    observed = observed_points.to(device=gt.device, dtype=torch.float32)
    observed_valid = observed_valid.to(gt.device)
    nearest = torch.full((B, N), float("inf"), device=gt.device)
    if M > 0:
        chunk = max(1, max_pairs // max(1, B * M))
        for first in range(0, N, chunk):  # chunks of GT points bound the (B, chunk, M) distance block
            block = torch.cdist(gt[:, first : first + chunk], observed)
            block = block.masked_fill(~observed_valid[:, None, :], float("inf"))
            nearest[:, first : first + chunk] = block.min(dim=2).values
    gt_valid = gt_valid.to(gt.device)
    count = gt_valid.sum(dim=1)
    total = torch.where(gt_valid, nearest, torch.zeros_like(nearest)).sum(dim=1)
    mean = total / count.clamp_min(1)
    return torch.where(count > 0, mean, torch.full_like(mean, float("nan")))


def chamfer_distance(gt_points: ArrayLike, observed_points: ArrayLike, max_pairs: int = 1 << 22) -> float:
    """Mono-directional Chamfer distance (metres): mean over GT points (N, D) of the nearest of (M, D).

    D is 2 or 3. Returns ``inf`` if nothing was observed and ``nan`` if the GT is empty.
    """
    gt = torch.as_tensor(gt_points)
    observed = torch.as_tensor(observed_points)
    if gt.dim() != 2 or observed.dim() != 2 or gt.shape[1] != observed.shape[1]:
        raise ValueError(f"need (N, D) and (M, D) point sets, got {tuple(gt.shape)} and {tuple(observed.shape)}")
    observed = observed.to(gt.device)
    value = chamfer_distance_batched(
        gt[None],
        torch.ones(1, gt.shape[0], dtype=torch.bool, device=gt.device),
        observed[None],
        torch.ones(1, observed.shape[0], dtype=torch.bool, device=gt.device),
        max_pairs,
    )
    return float(value[0])


def _cell_centres(mask: torch.Tensor, origin_xy: torch.Tensor, cell_size_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Padded world xy (B, K, 2) of the True cells of (B, H, W) masks, with validity (B, K)."""
    B = mask.shape[0]
    count = mask.view(B, -1).sum(dim=1)
    K = int(count.max()) if B > 0 else 0
    env, i, j = torch.nonzero(mask, as_tuple=True)
    rank = torch.arange(env.shape[0], device=mask.device) - (torch.cumsum(count, 0) - count)[env]
    xy = torch.zeros(B, K, 2, device=mask.device)
    valid = torch.zeros(B, K, dtype=torch.bool, device=mask.device)
    ij = torch.stack((i, j), dim=1).to(torch.float32)
    centres = origin_xy.to(mask.device, torch.float32)[env] + (ij + 0.5) * cell_size_m
    xy[env, rank] = centres
    valid[env, rank] = True
    return xy, valid


def layout_chamfer_distance(
    layout: torch.Tensor, observed: torch.Tensor, origin_xy: torch.Tensor, cell_size_m: float
) -> torch.Tensor:
    """2D Chamfer distance (metres) from GT layout cell centres to observed cell centres, per env.

    Args:
        layout: (B, H, W) bool ground-truth layout cells.
        observed: (B, H, W) bool observed cells (e.g. every cell hit by a depth point so far).
        origin_xy: (B, 2) world xy of cell (0, 0)'s corner; cell_size_m: cell edge in metres.

    Returns:
        (B,) float32; ``inf`` where nothing was observed, ``nan`` where the layout is empty.
    """
    same_shape = layout.shape == observed.shape and layout.dim() == 3
    if not same_shape or layout.dtype != torch.bool or observed.dtype != torch.bool:
        raise ValueError("layout and observed must be (B, H, W) bool tensors of one shape")
    gt_xy, gt_valid = _cell_centres(layout, origin_xy, cell_size_m)
    seen_xy, seen_valid = _cell_centres(observed, origin_xy, cell_size_m)
    return chamfer_distance_batched(gt_xy, gt_valid, seen_xy, seen_valid)


def trajectory_length(path_lengths_m: torch.Tensor, valid: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Total flown distance (B,) float32 from per-keyframe path lengths (B, T) metres.

    ``valid`` (B, T) bool leaves out padding (e.g. keyframes after the episode ended).
    Per-step lengths come from :func:`gleam_ms.ops.planning.path_length_m`.
    """
    if path_lengths_m.dim() != 2:
        raise ValueError(f"path_lengths_m must be (B, T), got {tuple(path_lengths_m.shape)}")
    lengths = path_lengths_m.to(torch.float32)
    if valid is not None:
        if valid.shape != lengths.shape:
            raise ValueError(f"valid must be {tuple(lengths.shape)}, got {tuple(valid.shape)}")
        lengths = torch.where(valid.to(lengths.device), lengths, torch.zeros_like(lengths))
    return lengths.sum(dim=1)
