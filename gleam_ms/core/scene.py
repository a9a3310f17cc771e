"""Simulator-free scene description: geometry to build and ground truth to score against.

Conventions used across the package:

* World frame: Z up, metres, floor at z = 0.
* 2D grids are indexed ``[i, j]`` with ``i`` along world +x and ``j`` along world +y.
  Cell ``(i, j)`` covers ``origin_xy + [i, i+1) * cell_size_m`` by ``origin_xy + [j, j+1) * cell_size_m``,
  so its centre is ``origin_xy + (i + 0.5, j + 0.5) * cell_size_m``.
* 3D voxel grids are indexed ``[i, j, k]`` along x, y, z in the same way from ``voxel_origin``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np


@dataclass
class SceneGeometry:
    """What the simulator has to build for one scene.

    A scene is either a set of axis-aligned boxes (procedural apartments: no files, nothing to
    cache) or a preprocessed triangle mesh file (Z up, metres, floor at z = 0, xy centred), or both.
    """

    name: str
    """Unique, filesystem-safe name (also used as a mesh-cache key, so it must change with content)."""
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), np.float32))
    """(K, 6) float32: centre xyz then half sizes xyz, metres, axis aligned."""
    box_kinds: list[str] = field(default_factory=list)
    """K labels from {"floor", "ceiling", "wall", "furniture"}; ceilings are hidden in bird's-eye renders."""
    mesh_path: Optional[str] = None
    """A preprocessed mesh file (see class doc) or None."""
    ceiling_mesh_path: Optional[str] = None
    """Optional separate mesh holding only the ceiling, so renders can leave it out."""
    bounds: np.ndarray = field(default_factory=lambda: np.zeros((2, 3), np.float32))
    """(2, 3) float32 min and max corner of everything in the scene, metres."""
    metadata: dict = field(default_factory=dict)
    """Free-form facts (program, seed, room count, source file ...)."""


@dataclass
class SceneGroundTruth:
    """Privileged per-scene maps for rewards, metrics, starts and collision checks."""

    cell_size_m: float
    """Edge of a 2D cell in metres (default 0.1)."""
    origin_xy: np.ndarray
    """(2,) float32 world xy of the corner of cell (0, 0)."""
    flight_height_m: float
    """Height the maps below were computed at."""
    occupancy: np.ndarray
    """(H, W) bool: cells where geometry intersects the drone's height band (solid, not hollow)."""
    layout: np.ndarray
    """(H, W) bool: the coverage target, obstacle cells at flight height that border free space
    inside the building (the observable outline). Coverage = observed layout cells / layout.sum()."""
    layout_reference: np.ndarray
    """(H, W) bool: the GLEAM reference code's layout protocol (hollowed obstacle outline, including
    faces that can never be seen), offered for comparison with published numbers."""
    navigable: np.ndarray
    """(H, W) bool: free cells inside the building, drone radius already taken off obstacles."""
    start_area: np.ndarray
    """(H, W) bool: ``navigable`` eroded by the start margin; random starts are drawn from here."""
    fence: np.ndarray
    """(H, W) bool: the building's interior grown by a small margin, holes filled: with ``fence_to_interior``
    the task treats every cell outside it that its map has seen as out of bounds (no goal, no path, no frontier)."""
    surface_points: np.ndarray
    """(N, 3) float32 points sampled evenly on the scene's surfaces (for Chamfer distance)."""
    voxel_origin: np.ndarray
    """(3,) float32 world corner of voxel (0, 0, 0)."""
    voxel_size_m: np.ndarray
    """(3,) float32 voxel edge lengths."""
    voxel_shape: tuple[int, int, int]
    """Grid size (X, Y, Z)."""
    surface_voxels: np.ndarray
    """(M, 3) int32 indices of surface voxels (interior voxels removed)."""
    observable_voxels: np.ndarray
    """(K, 3) int32 the surface voxels the rig can see from the navigable space: the 3D coverage target."""
    bounds: np.ndarray
    """(2, 3) float32 scene bounds (min, max)."""

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.occupancy.shape)  # type: ignore[return-value]

    def cell_centre(self, ij: np.ndarray) -> np.ndarray:
        """World xy of the centres of cells ``ij`` ((..., 2) int) -> (..., 2) float."""
        return self.origin_xy + (np.asarray(ij, np.float64) + 0.5) * self.cell_size_m

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Cell indices (..., 2) int64 containing world points ``xy`` (..., 2); not clipped."""
        return np.floor((np.asarray(xy, np.float64) - self.origin_xy) / self.cell_size_m).astype(np.int64)

    def content_hash(self, fields: Sequence[str]) -> "hashlib._Hash":
        """A SHA-256 of the bytes of the arrays ``fields``, in that order (what a saved state or a cached view set
        belongs to); the caller may add more before reading the digest."""
        h = hashlib.sha256()
        for name in fields:
            h.update(np.ascontiguousarray(np.asarray(getattr(self, name))).tobytes())
        return h


@dataclass
class Scene:
    """One loadable scene: its geometry and its ground truth."""

    geometry: SceneGeometry
    ground_truth: SceneGroundTruth

    @property
    def name(self) -> str:
        return self.geometry.name
