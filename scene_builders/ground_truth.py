"""Ground truth for a :class:`~gleam_ms.core.scene.SceneGeometry`: 2D maps at flight height, surface points, voxels.

Every definition below is one function of this module. All grids are ``[i, j]``, ``i`` along +x; cell
``(i, j)`` spans ``origin_xy + [i, i+1) * cell`` (:class:`MapFrame`). ``h`` is the flight height, ``band`` the
half height of the drone's band, ``r`` the drone radius.

``occupancy`` (:func:`box_band_occupancy` | :func:`mesh_band_occupancy`)
    Geometry other than floor and ceiling boxes that intersects ``z in [h - band, h + band]``, solid. Boxes: a
    cell is occupied when a box's xy rectangle overlaps its square with positive area. Meshes: triangles are cut
    at 5 heights across the band (plus triangles lying inside it), the cuts rasterised, and enclosed free pockets
    smaller than ``solid_fill_max_area_m2`` filled so that thick objects count as solid.
``floor`` (:func:`floor_support`)
    Cells over an up-facing surface below the band (floor slabs, furniture tops, stairs, mesh floors), by cell
    centre for boxes and by dense samples for meshes. A mesh with no such surface falls back to the free cells
    that cannot be reached from the grid border.
``drone_space`` (:func:`drone_centre_space`)
    Cells over the floor, not occupied, whose centre is farther than ``r`` from band geometry (boxes: exact
    distance; meshes: occupancy dilated by the cells within ``r``), with a one-cell margin at the grid border.
``navigable`` (:func:`navigable_space`)
    The connected component of ``drone_space`` the drone lives in: the largest one (4-connected), or the one
    holding a user's ``interior_point_xy`` / restricted to ``interior_region_xy``. Sealed pockets and the
    outside of a building that is not connected to it are never navigable.
``reachable_free`` (:func:`reachable_free_space`)
    Free cells the drone's disc covers from some navigable centre: ``navigable`` grown by ``r``.
``inside`` (:func:`interior`)
    Free cells over the floor in the components that hold the navigable space (the building's interior as the
    drone can fly it).
``fence`` (:func:`navigation_fence`)
    ``inside`` and ``navigable`` grown by ``fence_margin_m`` (a disc), with holes filled (furniture, thick walls,
    courtyards): the building. The task fences navigation to it (``fence_to_interior``): a yard seen through a
    window or an open side, which has no floor of the building under it, is out of bounds.
``layout`` (:func:`observable_layout`, the coverage target)
    Occupied cells with a 4-neighbour in ``reachable_free``: the outline the drone can see from where it can
    fly. Outer faces of exterior walls, walls of sealed pockets and faces in gaps narrower than the drone are not
    targets, whatever covers them.
``layout_reference`` (:func:`reference_layout`)
    The GLEAM preprocessing protocol on our occupancy: fill cells whose 4 neighbours are all occupied, then remove
    occupied cells whose 8 neighbours are all occupied (zero padding instead of ``torch.roll``'s wrap-around).
``start_area`` (:func:`start_area`)
    Navigable cells at least ``start_margin_m`` (from the cell centre to the nearest non-navigable cell square)
    into the navigable space.
``surface_points``
    ``num_surface_points`` points uniform by area on the scene surfaces (:class:`SceneSurfaces`). Box scenes drop
    hidden faces, keep only the top of floor slabs and the underside of ceiling slabs and, with
    ``surface_exclude_exterior``, points outside the building footprint. Floor and ceiling are included unless
    ``surface_include_floor`` / ``surface_include_ceiling`` is False (the GLEAM reference removes the floor).
``surface_voxels`` (:func:`surface_voxels_from_points`)
    Voxels containing surface points (boxes: an exact face voxelisation; meshes: a dense random point set), keeping
    only voxels with at least one empty 6-neighbour. Cubes of ``voxel_size_m`` (0.1 m) over the bounds, or
    ``voxel_resolution`` voxels per axis.
``observable_voxels`` (:func:`~gleam_ms.scene_builders.observable_surface.observable_voxels`)
    The surface voxels the rig can see from the navigable space: the 3D coverage target. From a viewpoint at
    flight height on a ``viewpoint_spacing_m`` lattice of ``navigable`` (:func:`sweep_viewpoints`; coarser beyond
    ``max_viewpoints``), within the
    cameras' range and vertical field of view, along a segment that crosses no other voxel holding surface.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from typing import Callable, Optional, Union

import numpy as np
from scipy import ndimage

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.scene import SceneGeometry, SceneGroundTruth
from gleam_ms.scene_builders.grid_shift import shift_grid
from gleam_ms.scene_builders.observable_surface import RigVisibility, observable_voxels
from gleam_ms.scene_builders.surfaces import SceneSurfaces, box_minmax

__all__ = ["GroundTruthConfig", "MapFrame", "env_ground_truth_config", "compute_ground_truth", "compute_maps_2d", "config_hash", "GT_VERSION",
           "box_band_occupancy", "mesh_band_occupancy", "near_band_boxes", "floor_support", "drone_centre_space", "navigable_space", "reachable_free_space",
           "interior", "navigation_fence", "observable_layout", "reference_layout", "start_area", "largest_component"]

GT_VERSION = 4
"""Bumped whenever the ground-truth definitions change (part of the cache key). 2: inside from the floor and
the navigable component, layout from the reachable free space. 3: the navigation fence. 4: the observable 3D
target, cubic voxels."""


_TASK = ExploreConfig()
"""The task's defaults: the fields GroundTruthConfig shares with ExploreConfig take their defaults from it."""


@dataclass(frozen=True)
class GroundTruthConfig:
    """How a scene's ground truth is computed; the fields shared with the task come from its config
    (:meth:`from_explore_config`), the others are the ground truth's own. All of it is the cache key."""

    cell_size_m: float = _TASK.map_cell_size_m
    """Cell size of the 2D maps (the task's ``map_cell_size_m``)."""
    flight_height_m: float = _TASK.flight_height_m
    """Height of the drone's band above the floor."""
    drone_radius_m: float = _TASK.drone_radius_m
    """Collision radius the navigable space is eroded by."""
    height_band_m: float = _TASK.height_band_m
    """Half height of the drone's band used for ``occupancy`` (and so for the layout and the collision check)."""
    start_margin_m: float = _TASK.start_margin_m
    """Random starts keep this distance from obstacles (on top of the drone radius)."""
    num_surface_points: int = 100_000
    surface_include_floor: bool = True
    surface_include_ceiling: bool = True
    surface_exclude_exterior: bool = True
    """Box scenes with a known footprint only: drop surface points outside the building."""
    voxel_resolution: Union[int, tuple] = 128
    """Voxels per axis over the bounds when ``voxel_size_m`` is None (the paper's grid of 128: anisotropic voxels,
    e.g. 15 cm in x and 2 cm in z on a ceiling-high house)."""
    voxel_size_m: Optional[float] = 0.1
    """Cubic voxels of this edge over the bounds (overrides ``voxel_resolution``): 0.1 m, the 2D map's cell, about
    the paper's 128 grid over a GLEAM-Bench house (8-15 cm) but the same in every direction and scene."""
    camera_near_m: float = _TASK.camera_near_m
    camera_far_m: float = _TASK.camera_far_m
    camera_vfov_rad: float = round(_TASK.camera_vfov_rad, 9)
    """The rig's range and vertical field of view: what the observable 3D target can see (rounded to 9 digits, so
    the hashed value does not hang on the last bits of a trigonometric function)."""
    viewpoint_spacing_m: float = 0.5
    """Lattice of the viewpoints the observable 3D target is seen from (:mod:`.observable_surface`)."""
    max_viewpoints: int = 1500
    """A larger navigable space (over 375 m^2 at 0.5 m) gets a coarser lattice, so that the cost of the target
    stays bounded on office floors of thousands of square metres."""
    solid_fill_max_area_m2: float = 1.0
    """Mesh scenes: enclosed free pockets smaller than this at flight height are treated as solid."""
    interior_point_xy: Optional[tuple] = None
    """Optional (x, y) in the scene's frame: the navigable space is the component holding this point."""
    interior_region_xy: Optional[tuple] = None
    """Optional (x0, y0, x1, y1) in the scene's frame: only drone space inside this rectangle is navigable."""
    seed: int = 0
    """Seed of the surface-point sampler."""
    fence_margin_m: float = 0.2
    """How far the navigation fence reaches beyond the interior: wall cells next to free floor are often seen as
    free at grazing angles, and must not turn out of bounds (two cells: the coverage tolerance and one more)."""


    @classmethod
    def from_explore_config(cls, cfg: ExploreConfig) -> "GroundTruthConfig":
        """The ground-truth settings ``GLEAM-Explore-v0`` computes its scenes with, from its
        :class:`~gleam_ms.core.config.ExploreConfig` (one place, so the task, the evaluator and the cache agree)."""
        def as_tuple(values):  # the config is frozen and hashed: tuples of floats
            return None if values is None else tuple(float(v) for v in values)

        return cls(cell_size_m=cfg.map_cell_size_m, flight_height_m=cfg.flight_height_m,
                   drone_radius_m=cfg.drone_radius_m, height_band_m=cfg.height_band_m,
                   camera_near_m=cfg.camera_near_m, camera_far_m=cfg.camera_far_m,
                   camera_vfov_rad=round(cfg.camera_vfov_rad, 9),
                   start_margin_m=cfg.start_margin_m, interior_point_xy=as_tuple(cfg.interior_point_xy),
                   interior_region_xy=as_tuple(cfg.interior_region_xy))


def env_ground_truth_config(cfg: ExploreConfig) -> GroundTruthConfig:
    """:meth:`GroundTruthConfig.from_explore_config` (the name existing callers import)."""
    return GroundTruthConfig.from_explore_config(cfg)


def config_hash(config: GroundTruthConfig) -> str:
    d = asdict(config)
    d["_v"] = GT_VERSION
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------------------------
# grid helpers
# ---------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MapFrame:
    """The 2D grid of a scene: at least one cell of margin around its bounds."""

    origin_xy: np.ndarray
    """(2,) float64 world xy of the corner of cell (0, 0)."""
    shape: tuple[int, int]
    cell_size_m: float

    @classmethod
    def around(cls, bounds: np.ndarray, cell_size_m: float) -> "MapFrame":
        c = float(cell_size_m)
        lo = np.asarray(bounds[0][:2], np.float64)
        hi = np.asarray(bounds[1][:2], np.float64)
        origin = np.floor(lo / c) * c - c
        shape = np.ceil((hi - origin) / c - 1e-9).astype(int) + 1
        return cls(origin, (int(shape[0]), int(shape[1])), c)

    @property
    def centres_x(self) -> np.ndarray:
        return self.origin_xy[0] + (np.arange(self.shape[0]) + 0.5) * self.cell_size_m

    @property
    def centres_y(self) -> np.ndarray:
        return self.origin_xy[1] + (np.arange(self.shape[1]) + 0.5) * self.cell_size_m

    def mark(self, points_xy: np.ndarray) -> np.ndarray:
        """(H, W) bool: cells holding at least one of the points (N, >=2); points off the grid are ignored."""
        grid = np.zeros(self.shape, bool)
        ij = np.floor((np.asarray(points_xy)[:, :2] - self.origin_xy) / self.cell_size_m).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] < self.shape[1])
        grid[ij[ok, 0], ij[ok, 1]] = True
        return grid

    def centre_cells_of_rect(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        """Index slices of the cells whose centres lie inside the closed rectangle."""
        c = self.cell_size_m
        i0 = max(0, int(np.ceil((x0 - self.origin_xy[0]) / c - 0.5)))
        i1 = min(self.shape[0], int(np.floor((x1 - self.origin_xy[0]) / c - 0.5)) + 1)
        j0 = max(0, int(np.ceil((y0 - self.origin_xy[1]) / c - 0.5)))
        j1 = min(self.shape[1], int(np.floor((y1 - self.origin_xy[1]) / c - 0.5)) + 1)
        return slice(i0, max(i0, i1)), slice(j0, max(j0, j1))


_N4 = ((1, 0), (-1, 0), (0, 1), (0, -1))
_N8 = _N4 + ((1, 1), (1, -1), (-1, 1), (-1, -1))


def _any_neighbour(mask: np.ndarray, offsets) -> np.ndarray:
    out = np.zeros_like(mask)
    for (dx, dy) in offsets:
        out |= shift_grid(mask, dx, dy)
    return out


def _all_neighbours(mask: np.ndarray, offsets) -> np.ndarray:
    out = np.ones_like(mask)
    for (dx, dy) in offsets:
        out &= shift_grid(mask, dx, dy)
    return out


def _disk_offsets(radius_cells: float) -> np.ndarray:
    """Structuring element: cells whose square is within ``radius_cells`` of the centre cell's centre."""
    R = int(np.ceil(radius_cells + 0.5))
    d = np.arange(-R, R + 1)
    di, dj = np.meshgrid(d, d, indexing="ij")
    ex = np.maximum(np.abs(di) - 0.5, 0)
    ey = np.maximum(np.abs(dj) - 0.5, 0)
    return (ex**2 + ey**2) <= radius_cells**2 + 1e-9


def largest_component(mask: np.ndarray) -> np.ndarray:
    lab, n = ndimage.label(mask)
    if n == 0:
        return np.zeros_like(mask)
    sizes = np.bincount(lab.ravel())[1:]
    return lab == (1 + int(np.argmax(sizes)))


def _border_connected(free: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Labels of the 4-connected free components, the labels touching the grid border, and their count."""
    lab, n = ndimage.label(free)
    border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    return lab, border[border > 0], n


def _band_boxes(geometry: SceneGeometry, h: float, b: float) -> np.ndarray:
    """Indices of the boxes (not floor or ceiling slabs) that cross the band."""
    kinds = np.asarray(list(geometry.box_kinds), dtype=object)
    lo, hi = box_minmax(geometry.boxes)
    if not len(lo):
        return np.zeros(0, np.int64)
    return np.flatnonzero((kinds != "floor") & (kinds != "ceiling") & (lo[:, 2] < h + b) & (hi[:, 2] > h - b))


# ---------------------------------------------------------------------------------------------------------------
# the definitions, one function each
# ---------------------------------------------------------------------------------------------------------------


def _mesh_band_cells(V, F, origin, shape, c, h, b):
    """Cells crossed by the mesh within the band: plane cuts at 5 heights + triangles inside the band."""
    occ = np.zeros(shape, bool)
    if len(F) == 0:
        return occ
    tri = V[F]  # (F, 3, 3)
    z = tri[:, :, 2]
    zmin, zmax = z.min(1), z.max(1)
    pts = []
    for zc in np.linspace(h - b, h + b, 5):
        sel = (zmin <= zc) & (zmax >= zc) & (zmax > zmin)
        if not sel.any():
            continue
        T = tri[sel]
        segs = []
        for (i, j) in ((0, 1), (1, 2), (2, 0)):
            za, zb = T[:, i, 2], T[:, j, 2]
            cross = ((za - zc) * (zb - zc) <= 0) & (za != zb)
            tpar = np.where(cross, (zc - za) / np.where(za != zb, zb - za, 1.0), 0.0)
            p = T[:, i, :2] + tpar[:, None] * (T[:, j, :2] - T[:, i, :2])
            segs.append((p, cross))
        # each triangle crossing the plane has two crossing edges (or a vertex on the plane); connect them
        P = np.stack([s[0] for s in segs], 1)  # (n, 3, 2)
        M = np.stack([s[1] for s in segs], 1)  # (n, 3)
        first = np.argmax(M, 1)
        last = 2 - np.argmax(M[:, ::-1], 1)
        pa = P[np.arange(len(P)), first]
        pb = P[np.arange(len(P)), last]
        L = np.linalg.norm(pb - pa, axis=1)
        k = np.maximum(1, np.ceil(L / (c / 4)).astype(np.int64)) + 1
        idx = np.repeat(np.arange(len(L)), k)
        start = np.repeat(np.cumsum(k) - k, k)
        tt = (np.arange(len(idx)) - start) / (k[idx] - 1)
        pts.append(pa[idx] + tt[:, None] * (pb[idx] - pa[idx]))
    inb = (zmin >= h - b) & (zmax <= h + b)
    if inb.any():
        T = tri[inb]
        r = np.random.default_rng(0)
        a, bb, cc = T[:, 0, :2], T[:, 1, :2], T[:, 2, :2]
        e1, e2 = bb - a, cc - a
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        n = np.maximum(1, np.ceil(area * 16 / c**2)).astype(np.int64)
        ti = np.repeat(np.arange(len(T)), n)
        r1, r2 = r.random(len(ti)), r.random(len(ti))
        fl = r1 + r2 > 1
        r1[fl], r2[fl] = 1 - r1[fl], 1 - r2[fl]
        pts.append(a[ti] + r1[:, None] * (bb[ti] - a[ti]) + r2[:, None] * (cc[ti] - a[ti]))
        pts.append(T[:, :, :2].reshape(-1, 2))
    if pts:
        P = np.concatenate(pts)
        ij = np.floor((P - origin) / c).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
        occ[ij[ok, 0], ij[ok, 1]] = True
    return occ



def box_band_occupancy(geometry: SceneGeometry, frame: MapFrame, cfg: GroundTruthConfig) -> np.ndarray:
    """(H, W) bool cells whose square a band-crossing box overlaps with positive area (exact)."""
    occ = np.zeros(frame.shape, bool)
    c, origin = frame.cell_size_m, frame.origin_xy
    lo, hi = box_minmax(geometry.boxes)
    for k in _band_boxes(geometry, cfg.flight_height_m, cfg.height_band_m):
        i0 = int(np.floor((lo[k, 0] - origin[0]) / c + 1e-6))
        i1 = int(np.ceil((hi[k, 0] - origin[0]) / c - 1e-6))
        j0 = int(np.floor((lo[k, 1] - origin[1]) / c + 1e-6))
        j1 = int(np.ceil((hi[k, 1] - origin[1]) / c - 1e-6))
        occ[max(i0, 0) : max(i1, i0 + 1), max(j0, 0) : max(j1, j0 + 1)] = True
    return occ


def mesh_band_occupancy(surfaces: SceneSurfaces, frame: MapFrame, cfg: GroundTruthConfig) -> np.ndarray:
    """(H, W) bool cells the mesh crosses within the band, with small enclosed free pockets filled (solid)."""
    if len(surfaces.F) == 0:
        return np.zeros(frame.shape, bool)
    occ = _mesh_band_cells(surfaces.V, surfaces.F, frame.origin_xy, frame.shape, frame.cell_size_m,
                           float(cfg.flight_height_m), float(cfg.height_band_m))
    labels, border, n = _border_connected(~occ)
    if n:
        # Enclosed pockets that are small, or too thin for the drone anywhere (the inside of a long thick
        # wall between its two faces), are the inside of solid objects.
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        depth = ndimage.distance_transform_edt(~occ)
        deepest = ndimage.maximum(depth, labels, index=np.arange(n + 1))
        thin = (np.asarray(deepest) - 0.5) * frame.cell_size_m <= cfg.drone_radius_m
        solid = (sizes * frame.cell_size_m ** 2 < cfg.solid_fill_max_area_m2) | thin
        solid[0] = False
        solid[border] = False
        occ |= solid[labels]
    return occ


def near_band_boxes(geometry: SceneGeometry, frame: MapFrame, flight_height_m: float, height_band_m: float,
                    radius_m: float) -> np.ndarray:
    """(H, W) bool cells whose centre lies within ``radius_m`` of a box crossing the band (exact distance from the
    centre to the box's rectangle).

    One rule for the ground truth's navigable space (:func:`obstacle_proximity`) and the task's collision map
    (:func:`gleam_ms.scene_builders.scene_tensors.box_collision_map`), so a navigable cell is never a collision.
    "Within" counts a centre exactly at the radius, as the mesh dilations do; on the benchmark's box scenes no centre
    lies exactly there, so the collision map's former "closer than" gave the same cells.
    """
    near = np.zeros(frame.shape, bool)
    c, origin, r = frame.cell_size_m, frame.origin_xy, float(radius_m)
    cx, cy = frame.centres_x, frame.centres_y
    lo, hi = box_minmax(geometry.boxes)
    for k in _band_boxes(geometry, flight_height_m, height_band_m):
        a0 = max(0, int(np.floor((lo[k, 0] - r - origin[0]) / c)))
        a1 = min(frame.shape[0], int(np.ceil((hi[k, 0] + r - origin[0]) / c)) + 1)
        b0 = max(0, int(np.floor((lo[k, 1] - r - origin[1]) / c)))
        b1 = min(frame.shape[1], int(np.ceil((hi[k, 1] + r - origin[1]) / c)) + 1)
        dx = np.maximum(np.maximum(lo[k, 0] - cx[a0:a1], 0), cx[a0:a1] - hi[k, 0])
        dy = np.maximum(np.maximum(lo[k, 1] - cy[b0:b1], 0), cy[b0:b1] - hi[k, 1])
        near[a0:a1, b0:b1] |= (dx[:, None] ** 2 + dy[None, :] ** 2) <= r * r
    return near


def obstacle_proximity(geometry: SceneGeometry, frame: MapFrame, cfg: GroundTruthConfig,
                       mesh_occupancy: np.ndarray) -> np.ndarray:
    """(H, W) bool cells whose centre lies within the drone radius of band geometry.

    Boxes: :func:`near_band_boxes`. Meshes: their occupancy dilated by the cells whose square is within the radius.
    """
    near = near_band_boxes(geometry, frame, cfg.flight_height_m, cfg.height_band_m, cfg.drone_radius_m)
    if mesh_occupancy.any():
        near |= ndimage.binary_dilation(mesh_occupancy, structure=_disk_offsets(float(cfg.drone_radius_m) /
                                                                               frame.cell_size_m))
    return near


def floor_support(geometry: SceneGeometry, frame: MapFrame, cfg: GroundTruthConfig, surfaces: SceneSurfaces,
                  occupancy: np.ndarray) -> np.ndarray:
    """``floor``: cells over an up-facing surface below the band (see the module doc)."""
    low = float(cfg.flight_height_m - cfg.height_band_m)
    floor = np.zeros(frame.shape, bool)
    kinds = np.asarray(list(geometry.box_kinds), dtype=object)
    lo, hi = box_minmax(geometry.boxes)
    for k in np.flatnonzero((hi[:, 2] <= low) & (kinds != "ceiling")) if len(lo) else []:
        floor[frame.centre_cells_of_rect(lo[k, 0], lo[k, 1], hi[k, 0], hi[k, 1])] = True
    if len(surfaces.F):
        tri = surfaces.V[surfaces.F]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        # |n_z|: scans and CAD exports often have floors whose normals point down.
        level = np.abs(n[:, 2]) > 0.5 * np.maximum(np.linalg.norm(n, axis=1), 1e-30)
        under = level & (tri[:, :, 2].max(1) < low) & (surfaces.t_area > 0)
        if under.any():
            area = float(surfaces.t_area[under].sum())
            count = int(min(4_000_000, 16 * area / frame.cell_size_m ** 2)) + 1
            rng = np.random.default_rng(cfg.seed + 7)
            points, _ = surfaces.mesh_random_with_faces(count, rng, weights=under.astype(np.float64))
            marks = frame.mark(np.concatenate([points[:, :2], tri[under].reshape(-1, 3)[:, :2]]))
            floor |= marks | ndimage.binary_closing(marks, structure=np.ones((3, 3)), border_value=0)
    if not floor.any():
        # Nothing to stand on below the band (a shell of walls): the enclosed free space stands in for it.
        labels, border, _ = _border_connected(~occupancy)
        floor = (labels > 0) & ~np.isin(labels, border)
    return floor


def drone_centre_space(floor: np.ndarray, occupancy: np.ndarray, near: np.ndarray) -> np.ndarray:
    """``drone_space``: where the drone's centre may be, with a one-cell margin at the grid border."""
    space = floor & ~occupancy & ~near
    space[0, :] = space[-1, :] = space[:, 0] = space[:, -1] = False
    return space


def navigable_space(drone_space: np.ndarray, frame: MapFrame, cfg: GroundTruthConfig) -> np.ndarray:
    """``navigable``: the component of ``drone_space`` the drone flies in (largest, or the user's choice)."""
    space = drone_space.copy()
    if cfg.interior_region_xy is not None:
        x0, y0, x1, y1 = (float(v) for v in cfg.interior_region_xy)
        region = np.zeros_like(space)
        region[frame.centre_cells_of_rect(min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))] = True
        space &= region
    if cfg.interior_point_xy is None:
        return largest_component(space)
    labels, _ = ndimage.label(space)
    i, j = np.floor((np.asarray(cfg.interior_point_xy, np.float64)[:2] - frame.origin_xy) / frame.cell_size_m)
    inside_grid = 0 <= i < frame.shape[0] and 0 <= j < frame.shape[1]
    label = labels[int(i), int(j)] if inside_grid else 0
    if label == 0:
        raise ValueError(f"interior_point_xy={tuple(cfg.interior_point_xy)} is not in the drone's free space (it "
                         f"must lie over the floor, {cfg.drone_radius_m} m from obstacles at {cfg.flight_height_m} m); "
                         "move the point or leave it unset")
    return labels == label


def reachable_free_space(navigable: np.ndarray, occupancy: np.ndarray, frame: MapFrame,
                         cfg: GroundTruthConfig) -> np.ndarray:
    """``reachable_free``: free cells the drone's disc covers from some navigable centre."""
    if not navigable.any():
        return np.zeros_like(navigable)
    grown = ndimage.binary_dilation(navigable, structure=_disk_offsets(cfg.drone_radius_m / frame.cell_size_m))
    return grown & ~occupancy


def interior(floor: np.ndarray, occupancy: np.ndarray, navigable: np.ndarray) -> np.ndarray:
    """``inside``: free cells over the floor in the components holding the navigable space."""
    labels, _ = ndimage.label(floor & ~occupancy)
    held = np.unique(labels[navigable])
    return np.isin(labels, held[held > 0])


def navigation_fence(inside: np.ndarray, navigable: np.ndarray, frame: MapFrame,
                     cfg: GroundTruthConfig) -> np.ndarray:
    """``fence``: the interior (and the navigable space) grown by the fence margin, holes filled."""
    region = inside | navigable
    if not region.any():
        return region
    grown = ndimage.binary_dilation(region, structure=_disk_offsets(cfg.fence_margin_m / frame.cell_size_m))
    return ndimage.binary_fill_holes(grown)


def observable_layout(occupancy: np.ndarray, reachable_free: np.ndarray) -> np.ndarray:
    """``layout``: occupied cells with a 4-neighbour the drone can reach."""
    return occupancy & _any_neighbour(reachable_free, _N4)


def reference_layout(occupancy: np.ndarray) -> np.ndarray:
    """``layout_reference``: GLEAM's hole fill (all 4 neighbours occupied), then interior removal (all 8)."""
    filled = occupancy | _all_neighbours(occupancy, _N4)
    return filled & ~_all_neighbours(filled, _N8)


def start_area(navigable: np.ndarray, frame: MapFrame, cfg: GroundTruthConfig) -> np.ndarray:
    """``start_area``: navigable cells at least ``start_margin_m`` deep into the navigable space."""
    if not navigable.any():
        return np.zeros_like(navigable)
    depth_m = (ndimage.distance_transform_edt(navigable) - 0.5) * frame.cell_size_m
    return navigable & (depth_m >= cfg.start_margin_m - 1e-9)


def viewpoint_spacing(navigable: np.ndarray, cfg: GroundTruthConfig) -> float:
    """Spacing (m) of the observable target's viewpoint lattice: ``viewpoint_spacing_m``, coarser where the
    navigable space would need more than ``max_viewpoints`` at that spacing."""
    area = float(navigable.sum()) * cfg.cell_size_m ** 2
    return max(cfg.viewpoint_spacing_m, math.sqrt(area / max(cfg.max_viewpoints, 1)))


def budget_spacing(navigable: np.ndarray, cell_size_m: float, spacing_m: float, max_viewpoints: int,
                   count: Optional[Callable[[float], int]] = None) -> float:
    """The smallest spacing >= ``spacing_m``, in whole cells, whose lattice over ``navigable`` has at most
    ``max_viewpoints`` viewpoints; ``count(spacing)`` sizes the lattice (default: :func:`sweep_viewpoints`')."""
    count = count or (lambda spacing: len(sweep_viewpoints(navigable, cell_size_m, spacing)))
    area_m2 = float(navigable.sum()) * cell_size_m ** 2
    spacing = max(float(spacing_m), math.sqrt(area_m2 / max(int(max_viewpoints), 1)))
    spacing = math.ceil(spacing / cell_size_m - 1e-9) * cell_size_m
    while count(spacing) > max_viewpoints:
        spacing += cell_size_m
    return spacing


def sweep_viewpoints(navigable: np.ndarray, cell_size_m: float, spacing_m: float = 1.0) -> np.ndarray:
    """(N, 2) long cells: per ``spacing_m`` block holding navigable cells, the one nearest the block centre."""
    block = max(1, int(round(spacing_m / cell_size_m)))
    cells = np.argwhere(navigable)
    if not len(cells):
        return np.zeros((0, 2), np.int64)
    keys = cells // block
    centre = (keys + 0.5) * block - 0.5
    distance = np.hypot(*(cells - centre).T)
    # Sort by block, then by distance: the first row of each block is its viewpoint.
    order = np.lexsort((distance, keys[:, 1], keys[:, 0]))
    keys, cells = keys[order], cells[order]
    first = np.ones(len(keys), bool)
    first[1:] = np.any(keys[1:] != keys[:-1], axis=1)
    return cells[first]


def compute_maps_2d(geometry: SceneGeometry, config: Optional[GroundTruthConfig] = None,
                    surfaces: Optional[SceneSurfaces] = None) -> dict:
    """All 2D maps of the module doc (fast; what connectivity tests need).

    Keys: origin_xy, occupancy, floor, inside, fence, navigable, reachable_free, layout, layout_reference,
    start_area.
    """
    cfg = config or GroundTruthConfig()
    frame = MapFrame.around(geometry.bounds, cfg.cell_size_m)
    surfaces = surfaces if surfaces is not None else SceneSurfaces(geometry, cfg)
    mesh_occupancy = mesh_band_occupancy(surfaces, frame, cfg)
    occupancy = box_band_occupancy(geometry, frame, cfg) | mesh_occupancy
    floor = floor_support(geometry, frame, cfg, surfaces, occupancy)
    near = obstacle_proximity(geometry, frame, cfg, mesh_occupancy)
    navigable = navigable_space(drone_centre_space(floor, occupancy, near), frame, cfg)
    reachable = reachable_free_space(navigable, occupancy, frame, cfg)
    inside = interior(floor, occupancy, navigable)
    return {
        "origin_xy": frame.origin_xy.astype(np.float32),
        "occupancy": occupancy,
        "floor": floor,
        "inside": inside,
        "fence": navigation_fence(inside, navigable, frame, cfg),
        "navigable": navigable,
        "reachable_free": reachable,
        "layout": observable_layout(occupancy, reachable),
        "layout_reference": reference_layout(occupancy),
        "start_area": start_area(navigable, frame, cfg),
    }


# ---------------------------------------------------------------------------------------------------------------
# full ground truth
# ---------------------------------------------------------------------------------------------------------------


def _voxel_frame(bounds: np.ndarray, cfg: GroundTruthConfig):
    lo = np.asarray(bounds[0], np.float64)
    hi = np.asarray(bounds[1], np.float64)
    ext = np.maximum(hi - lo, 1e-6)
    if cfg.voxel_size_m:
        vs = np.full(3, float(cfg.voxel_size_m))
        shape = np.maximum(1, np.ceil(ext / vs - 1e-9)).astype(int)
    else:
        res = cfg.voxel_resolution
        shape = np.array([res] * 3 if np.isscalar(res) else list(res), int)
        vs = ext / shape
    return lo, vs, (int(shape[0]), int(shape[1]), int(shape[2]))


GT_BYTES_FIXED = 300e6
GT_BYTES_PER_VOXEL = 200.0
"""Peak memory of :func:`compute_ground_truth`, measured: about 0.4 GB above the process for a 15 x 15 m house
(0.6 M voxels), 1.8 GB for a 64 x 44 m institutional floor (8.9 M voxels)."""


def ground_truth_bytes(geometry: SceneGeometry, config: Optional[GroundTruthConfig] = None) -> tuple[float, int]:
    """(estimated peak bytes, voxels) of computing ``geometry``'s ground truth (its voxel grid over the bounds)."""
    _, _, shape = _voxel_frame(geometry.bounds, config or GroundTruthConfig())
    voxels = int(np.prod(shape, dtype=np.int64))
    return GT_BYTES_FIXED + GT_BYTES_PER_VOXEL * voxels, voxels


def available_memory_bytes() -> Optional[float]:
    """The memory the system says is available now (Linux ``MemAvailable``), or None where it cannot tell."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def check_ground_truth_fits(geometry: SceneGeometry, config: Optional[GroundTruthConfig] = None,
                            available: Optional[float] = None) -> None:
    """ValueError (one line, with the numbers) when computing the ground truth would need more memory than is
    available: a mesh in the wrong units, or a site far bigger than a building, runs out of memory minutes later."""
    needed, voxels = ground_truth_bytes(geometry, config)
    available = available_memory_bytes() if available is None else available
    if available is None or needed <= available:
        return
    size = np.round(np.diff(np.asarray(geometry.bounds, np.float64), axis=0)[0], 1).tolist()
    raise ValueError(f"{geometry.name}: its ground truth needs about {needed / 1e9:.1f} GB ({voxels:,} voxels over "
                     f"{size[0]} x {size[1]} x {size[2]} m), {available / 1e9:.1f} GB are available: check the "
                     "mesh's units= (a file in cm reads 100x too large), or crop it to the building")


def occupied_voxels(P: np.ndarray, origin, vs, shape) -> np.ndarray:
    """(X, Y, Z) bool voxels holding at least one of the surface points ``P`` (N, 3) (clipped into the grid)."""
    idx = np.floor((P - origin) / vs).astype(np.int64)
    idx = np.clip(idx, 0, np.array(shape) - 1)
    grid = np.zeros(shape, bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return grid


def surface_voxels_from_points(P: np.ndarray, origin, vs, shape) -> np.ndarray:
    """(M, 3) int32 voxels of :func:`occupied_voxels` with at least one empty 6-neighbour."""
    return surface_voxels_of_grid(occupied_voxels(P, origin, vs, shape))


def surface_voxels_of_grid(grid: np.ndarray) -> np.ndarray:
    """(M, 3) int32 voxels of ``grid`` with at least one empty 6-neighbour (outside the grid counts as empty)."""
    pad = np.pad(grid, 1, constant_values=False)
    interior = pad[1:-1, 1:-1, 1:-1].copy()
    for ax in range(3):
        for d in (-1, 1):
            interior &= np.roll(pad, d, axis=ax)[1:-1, 1:-1, 1:-1]  # padded: no wrap into the grid
    surf = grid & ~interior
    return np.argwhere(surf).astype(np.int32)


def compute_ground_truth(geometry: SceneGeometry, config: Optional[GroundTruthConfig] = None) -> SceneGroundTruth:
    cfg = config or GroundTruthConfig()
    surfaces = SceneSurfaces(geometry, cfg)
    maps = compute_maps_2d(geometry, cfg, surfaces=surfaces)
    rng = np.random.default_rng(cfg.seed)
    pts = surfaces.random_points(int(cfg.num_surface_points), rng)
    vorigin, vs, vshape = _voxel_frame(geometry.bounds, cfg)
    dense = surfaces.dense_points(vs / 2.0, np.random.default_rng(cfg.seed + 1), voxel_frame=(vorigin, vs))
    grid = occupied_voxels(dense, vorigin, vs, vshape) if len(dense) else np.zeros(vshape, bool)
    vox = surface_voxels_of_grid(grid)
    rig = RigVisibility(cfg.flight_height_m, cfg.camera_near_m, cfg.camera_far_m, cfg.camera_vfov_rad / 2,
                        cfg.viewpoint_spacing_m)
    views = sweep_viewpoints(maps["navigable"], cfg.cell_size_m, viewpoint_spacing(maps["navigable"], cfg))
    views_xy = maps["origin_xy"].astype(np.float64) + (views + 0.5) * cfg.cell_size_m
    # Viewpoints spread over the house first: most visible voxels are found early and not tested again.
    views_xy = views_xy[np.random.default_rng(cfg.seed + 2).permutation(len(views_xy))]
    observable = observable_voxels(grid, vox, vorigin, vs, views_xy, rig)
    return SceneGroundTruth(
        cell_size_m=float(cfg.cell_size_m),
        origin_xy=maps["origin_xy"],
        flight_height_m=float(cfg.flight_height_m),
        occupancy=maps["occupancy"],
        layout=maps["layout"],
        layout_reference=maps["layout_reference"],
        navigable=maps["navigable"],
        start_area=maps["start_area"],
        fence=maps["fence"],
        surface_points=pts,
        voxel_origin=vorigin.astype(np.float32),
        voxel_size_m=vs.astype(np.float32),
        voxel_shape=vshape,
        surface_voxels=vox,
        observable_voxels=vox[observable],
        bounds=np.asarray(geometry.bounds, np.float32),
    )
