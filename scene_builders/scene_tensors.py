"""Per-env ground-truth tensors for a batch of (possibly different) scenes: what the task holds of its scenes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import torch

from gleam_ms.core.scene import SceneGeometry, SceneGroundTruth
from gleam_ms.ops.planning import inflate_obstacles
from gleam_ms.scene_builders.ground_truth import MapFrame, near_band_boxes


@dataclass
class EnvGroundTruth:
    """Ground truth of the scene each env runs, padded to a common (H, W)."""

    origin_xy: torch.Tensor
    """(B, 2) float32 world xy of cell (0, 0) per env."""
    layout: torch.Tensor
    """(B, H, W) bool coverage target."""
    collision: torch.Tensor
    """(B, H, W) bool cells where the drone's centre would touch geometry (occupancy dilated by its radius)."""
    start_cells: torch.Tensor
    """(B, N, 2) long candidate start cells, padded by repeating the first one."""
    start_counts: torch.Tensor
    """(B,) long number of valid start cells."""
    layout_counts: torch.Tensor
    """(B,) float number of coverage-target cells."""
    fence: torch.Tensor
    """(B, H, W) bool the building the task fences navigation to (:func:`~gleam_ms.scene_builders.ground_truth.
    navigation_fence`); False in a smaller scene's padding."""

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.layout.shape[1:])  # type: ignore[return-value]


def _pad(grid: np.ndarray, shape: tuple[int, int], fill=False) -> np.ndarray:
    """``grid`` in the top-left corner of a ``shape`` grid filled with ``fill``."""
    out = np.full(shape, fill, dtype=grid.dtype)
    out[: grid.shape[0], : grid.shape[1]] = grid
    return out


def box_collision_map(geometry: SceneGeometry, gt: SceneGroundTruth, drone_radius_m: float,
                      band_m: float = 0.1) -> np.ndarray:
    """(H, W) bool cells whose *centre* lies within ``drone_radius_m`` of an obstacle box.

    Exact for box scenes: the drone disc at a cell centre against the footprints of the boxes that
    cross the flight band (:func:`~gleam_ms.scene_builders.ground_truth.near_band_boxes`, the rule of the
    ground truth's navigable space). Dilating a cell-rasterised occupancy instead would also flag centres up to
    a cell farther away, and so call near misses collisions.
    """
    frame = MapFrame(gt.origin_xy, gt.shape, gt.cell_size_m)
    return near_band_boxes(geometry, frame, gt.flight_height_m, band_m, drone_radius_m)


def stack_ground_truth(per_env: Sequence[SceneGroundTruth], *, coverage_protocol: str, drone_radius_m: float,
                       device: torch.device | str,
                       geometries: Optional[Sequence[SceneGeometry]] = None,
                       height_band_m: float = 0.1) -> EnvGroundTruth:
    """Stack one :class:`SceneGroundTruth` per env into padded batch tensors.

    Cells outside a smaller scene's footprint are padded as occupied (so as collision): the drone of a small
    scene must not fly into the padding of a batch with a larger one.

    With ``geometries``, box scenes get the exact sub-cell collision map of :func:`box_collision_map`;
    mesh scenes (and calls without geometry) dilate the rasterised occupancy by the drone radius.
    """
    if not per_env:
        raise ValueError("stack_ground_truth needs at least one scene")
    for gt in per_env:
        if not gt.start_area.any():
            raise ValueError(f"a scene has no start area (no navigable cell {drone_radius_m} m away from obstacles); "
                             "check the scene geometry or lower start_margin_m")
    cell = per_env[0].cell_size_m
    if any(abs(gt.cell_size_m - cell) > 1e-9 for gt in per_env):
        raise ValueError("all scenes in a batch must share one map cell size")
    shape = (max(gt.shape[0] for gt in per_env), max(gt.shape[1] for gt in per_env))
    layout_key = "layout" if coverage_protocol == "layout" else "layout_reference"
    layout = np.stack([_pad(getattr(gt, layout_key), shape) for gt in per_env])
    occupancy = np.stack([_pad(gt.occupancy, shape, fill=True) for gt in per_env])
    starts = [np.argwhere(gt.start_area) for gt in per_env]
    n = max(len(s) for s in starts)
    start_cells = np.stack([np.concatenate([s, np.repeat(s[:1], n - len(s), 0)]) for s in starts])

    occupancy_t = torch.as_tensor(occupancy, device=device)
    radius_cells = int(np.ceil(drone_radius_m / cell - 1e-9))
    collision = inflate_obstacles(occupancy_t, radius_cells) if radius_cells > 0 else occupancy_t
    for e, geometry in enumerate(geometries or []):
        if len(geometry.boxes) and geometry.mesh_path is None:
            exact = _pad(box_collision_map(geometry, per_env[e], drone_radius_m, band_m=height_band_m), shape, fill=True)
            collision[e] = torch.as_tensor(exact, device=device)
    layout_t = torch.as_tensor(layout, device=device)
    return EnvGroundTruth(
        origin_xy=torch.as_tensor(np.stack([gt.origin_xy for gt in per_env]), dtype=torch.float32, device=device),
        layout=layout_t,
        collision=collision,
        start_cells=torch.as_tensor(start_cells, dtype=torch.long, device=device),
        start_counts=torch.as_tensor([len(s) for s in starts], dtype=torch.long, device=device),
        layout_counts=layout_t.flatten(1).sum(1).float(),
        fence=torch.as_tensor(np.stack([_pad(gt.fence, shape) for gt in per_env]), device=device),
    )
