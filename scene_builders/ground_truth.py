"""Ground truth for a :class:`~gleam_ms.scene.SceneGeometry`: 2D maps at flight height, surface points, voxels.

Definitions (all grids ``[i, j]``, ``i`` along +x, cell ``(i, j)`` spans ``origin_xy + [i, i+1) * cell``):

``occupancy``
    Any geometry except floor and ceiling boxes that intersects the drone's height band
    ``z in [h - band, h + band]`` (``h`` = flight height), solid. Box scenes: a cell is occupied when a box's xy
    rectangle overlaps the cell's square with positive area (exact, conservative). Mesh scenes: triangles are
    cut with planes at 5 heights across the band (plus triangles lying entirely within the band), the cut
    segments are rasterised, and small enclosed free pockets (< ``solid_fill_max_area_m2``, not connected to the
    grid border) are filled so thick objects count as solid.
``inside``  (not stored; defines the building)
    Box scenes: cell centres under a ceiling box (floor boxes when there is no ceiling). Mesh scenes: cells where a
    vertical ray from flight height hits geometry both above and below (dense surface samples above the band and
    below it). If the mesh has no real ceiling (above-and-below covers less than half of the below-only area),
    cells that cannot be reached from the grid border through free space at flight height are used instead.
``layout`` (our coverage target)
    Occupied cells with a 4-neighbour that is free and inside: the outline visible from the navigable space.
``layout_reference``
    The GLEAM preprocessing protocol on our occupancy: fill cells whose 4 neighbours are all occupied, then remove
    occupied cells whose 8 neighbours are all occupied (zero padding instead of ``torch.roll``'s wrap-around).
``navigable``
    Inside, not occupied, and the cell centre is farther than ``drone_radius_m`` from band geometry (box scenes:
    exact distance to the boxes; mesh scenes: occupancy dilated by the cells within that radius).
``start_area``
    Navigable cells at least ``start_margin_m`` (from the cell centre to the nearest non-navigable cell square) into
    the navigable space, restricted to the largest 4-connected component of ``navigable``.
``surface_points``
    ``num_surface_points`` points uniform by area on the scene surfaces. Box scenes sample the box faces and drop
    hidden ones (points inside or on another box: contact faces, wall tops under the ceiling, bottoms on the
    floor), keep only the top face of floor slabs and the underside of ceiling slabs, and, with
    ``surface_exclude_exterior``, points outside the building footprint (outer faces of exterior
    walls and slab edges, never visible from inside). Floor and ceiling are included unless
    ``surface_include_floor`` / ``surface_include_ceiling`` is False (the GLEAM reference removes the floor).
``surface_voxels``
    Voxels containing surface points (boxes: one point per voxel a face crosses, i.e. an exact face voxelisation;
    meshes: a dense random point set; both with the same filters), keeping only voxels with at least one empty 6-neighbour (outside the grid = empty).
    The grid is ``voxel_resolution`` voxels per axis over the scene bounds, or cubes of ``voxel_size_m``.

Every map has at least one cell of non-navigable margin around the scene.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from typing import Optional, Union

import numpy as np
from scipy import ndimage

from gleam_ms.scene import SceneGeometry, SceneGroundTruth

__all__ = ["GroundTruthConfig", "compute_ground_truth", "compute_maps_2d", "config_hash", "GT_VERSION"]

GT_VERSION = 1
"""Bumped whenever the ground-truth definitions change (part of the cache key)."""


@dataclass(frozen=True)
class GroundTruthConfig:
    cell_size_m: float = 0.1
    flight_height_m: float = 1.5
    drone_radius_m: float = 0.1
    height_band_m: float = 0.1
    """Half height of the drone's collision band used for ``occupancy``."""
    start_margin_m: float = 0.3
    num_surface_points: int = 100_000
    surface_include_floor: bool = True
    surface_include_ceiling: bool = True
    surface_exclude_exterior: bool = True
    """Box scenes with a known footprint only: drop surface points outside the building."""
    voxel_resolution: Union[int, tuple] = 128
    voxel_size_m: Optional[float] = None
    """If set, cubic voxels of this edge over the bounds (overrides ``voxel_resolution``)."""
    layout_protocol: str = "observable"
    """Informational: which map the task should use as the coverage target ("observable" = ``layout``,
    "reference" = ``layout_reference``). Both maps are always computed."""
    solid_fill_max_area_m2: float = 1.0
    """Mesh scenes: enclosed free pockets smaller than this at flight height are treated as solid."""
    seed: int = 0
    """Seed of the surface-point sampler."""


def config_hash(config: GroundTruthConfig) -> str:
    d = asdict(config)
    d["_v"] = GT_VERSION
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------------------------


def _shift(m: np.ndarray, dx: int, dy: int, fill=False) -> np.ndarray:
    """out[i, j] = m[i - dx, j - dy], ``fill`` outside."""
    out = np.full_like(m, fill)
    nx, ny = m.shape
    out[max(dx, 0) : nx + min(dx, 0), max(dy, 0) : ny + min(dy, 0)] = m[max(-dx, 0) : nx + min(-dx, 0),
                                                                        max(-dy, 0) : ny + min(-dy, 0)]
    return out


_N4 = ((1, 0), (-1, 0), (0, 1), (0, -1))
_N8 = _N4 + ((1, 1), (1, -1), (-1, 1), (-1, -1))


def _grid_frame(bounds: np.ndarray, c: float):
    lo = np.asarray(bounds[0][:2], np.float64)
    hi = np.asarray(bounds[1][:2], np.float64)
    origin = np.floor(lo / c) * c - c
    shape = np.ceil((hi - origin) / c - 1e-9).astype(int) + 1
    return origin, (int(shape[0]), int(shape[1]))


def _box_minmax(boxes: np.ndarray):
    b = np.asarray(boxes, np.float64).reshape(-1, 6)
    return b[:, :3] - b[:, 3:], b[:, :3] + b[:, 3:]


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


# ---------------------------------------------------------------------------------------------------------------
# geometry sources: boxes and meshes as one "scene surface" interface
# ---------------------------------------------------------------------------------------------------------------


def _load_mesh_arrays(geometry: SceneGeometry):
    """Concatenated (vertices float64 (V,3), faces int64 (F,3)) of the mesh files, or None."""
    paths = [p for p in (geometry.mesh_path, geometry.ceiling_mesh_path) if p]
    if not paths:
        return None
    import trimesh

    vs, fs, n = [], [], 0
    for p in paths:
        m = trimesh.load(p, force="mesh", process=False)
        v = np.asarray(m.vertices, np.float64)
        f = np.asarray(m.faces, np.int64)
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def _box_faces(lo: np.ndarray, hi: np.ndarray):
    """Per box 6 axis-aligned faces: (K*6,) axis, coord, u-range, v-range arrays and the box index."""
    K = len(lo)
    axes, coords, umin, umax, vmin, vmax, src, sides = [], [], [], [], [], [], [], []
    for ax in range(3):
        u, v = [a for a in range(3) if a != ax]
        for si, side in enumerate((lo, hi)):
            sides.append(np.full(K, si))
            axes.append(np.full(K, ax))
            coords.append(side[:, ax])
            umin.append(lo[:, u]); umax.append(hi[:, u])
            vmin.append(lo[:, v]); vmax.append(hi[:, v])
            src.append(np.arange(K))
    return (np.concatenate(axes), np.concatenate(coords), np.concatenate(umin), np.concatenate(umax),
            np.concatenate(vmin), np.concatenate(vmax), np.concatenate(src), np.concatenate(sides))


def _face_points(ax, coord, u, v):
    """Points from per-point face axis, face coordinate and in-face coordinates (u, v along the other axes)."""
    P = np.empty((len(ax), 3))
    for a in range(3):
        ua, va = [b for b in range(3) if b != a]
        sel = ax == a
        P[sel, a] = coord[sel]
        P[sel, ua] = u[sel]
        P[sel, va] = v[sel]
    return P


def _hidden_mask(P: np.ndarray, src: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps=1e-6) -> np.ndarray:
    """Points (sampled on box ``src``) lying inside or on another box."""
    hidden = np.zeros(len(P), bool)
    # candidate pairs: boxes whose closed AABBs touch
    touch = np.all((lo[:, None, :] <= hi[None, :, :] + eps) & (hi[:, None, :] >= lo[None, :, :] - eps), axis=2)
    np.fill_diagonal(touch, False)
    order = np.argsort(src, kind="stable")
    bounds = np.searchsorted(src[order], np.arange(len(lo) + 1))
    for a in range(len(lo)):
        idx = order[bounds[a] : bounds[a + 1]]
        if len(idx) == 0:
            continue
        others = np.flatnonzero(touch[a])
        if len(others) == 0:
            continue
        p = P[idx]
        inside = np.all((p[:, None, :] >= lo[None, others, :] - eps) & (p[:, None, :] <= hi[None, others, :] + eps), axis=2)
        hidden[idx] = inside.any(1)
    return hidden


def _footprint_mask_xy(P: np.ndarray, rects, eps=1e-6) -> np.ndarray:
    ok = np.zeros(len(P), bool)
    for (x0, y0, x1, y1) in rects:
        ok |= (P[:, 0] >= x0 - eps) & (P[:, 0] <= x1 + eps) & (P[:, 1] >= y0 - eps) & (P[:, 1] <= y1 + eps)
    return ok


class _Surfaces:
    """Sampling interface over box faces and mesh triangles."""

    def __init__(self, geometry: SceneGeometry, config: GroundTruthConfig):
        self.cfg = config
        kinds = np.asarray(geometry.box_kinds if len(geometry.box_kinds) else [], dtype=object)
        boxes = np.asarray(geometry.boxes, np.float64).reshape(-1, 6)
        if len(kinds) != len(boxes):
            raise ValueError(f"{geometry.name}: {len(boxes)} boxes but {len(kinds)} box_kinds")
        self.lo, self.hi = _box_minmax(boxes)
        self.kinds = kinds
        keep = np.ones(len(boxes), bool)
        if not config.surface_include_floor:
            keep &= kinds != "floor"
        if not config.surface_include_ceiling:
            keep &= kinds != "ceiling"
        self.sample_box = keep
        self.rects = geometry.metadata.get("footprint_rects") if config.surface_exclude_exterior else None
        if self.rects is not None and len(self.rects) == 0:
            self.rects = None
        # faces of the sampled boxes
        ax, co, u0, u1, v0, v1, src, side = _box_faces(self.lo, self.hi)
        # slabs only show one face: the floor's top and the ceiling's underside
        fk = kinds[src] if len(kinds) else np.zeros(0, object)
        sel = keep[src] & ~((fk == "floor") & ~((ax == 2) & (side == 1))) & ~((fk == "ceiling") & ~((ax == 2) & (side == 0)))
        self.f_ax, self.f_co, self.f_u0, self.f_u1, self.f_v0, self.f_v1, self.f_src = (
            ax[sel], co[sel], u0[sel], u1[sel], v0[sel], v1[sel], src[sel])
        self.f_area = (self.f_u1 - self.f_u0) * (self.f_v1 - self.f_v0)
        mesh = _load_mesh_arrays(geometry)
        self.V, self.F = mesh if mesh is not None else (np.zeros((0, 3)), np.zeros((0, 3), np.int64))
        if len(self.F):
            a, b, c = self.V[self.F[:, 0]], self.V[self.F[:, 1]], self.V[self.F[:, 2]]
            self.t_area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
            if not config.surface_include_floor or not config.surface_include_ceiling:
                n = np.cross(b - a, c - a)
                nz = n[:, 2] / np.maximum(np.linalg.norm(n, axis=1), 1e-12)
                zc = (a[:, 2] + b[:, 2] + c[:, 2]) / 3
                zmin = self.V[:, 2].min() if len(self.V) else 0.0
                drop = np.zeros(len(self.F), bool)
                if not config.surface_include_floor:
                    drop |= (nz > 0.9) & (zc < zmin + 0.05)
                if not config.surface_include_ceiling:
                    drop |= (nz < -0.9) & (zc > config.flight_height_m + config.height_band_m)
                self.t_area = np.where(drop, 0.0, self.t_area)
        else:
            self.t_area = np.zeros(0)

    def _filter_box_points(self, P, src):
        ok = ~_hidden_mask(P, src, self.lo, self.hi)
        if self.rects is not None:
            ok &= _footprint_mask_xy(P, self.rects)
        return ok

    def random_points(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniform by area over the (visible) surfaces."""
        A_box = float(self.f_area.sum())
        A_mesh = float(self.t_area.sum())
        if A_box + A_mesh <= 0:
            return np.zeros((0, 3), np.float32)
        out, have = [], 0
        for _ in range(20):
            m = int(1.5 * (n - have)) + 16
            nb = rng.binomial(m, A_box / (A_box + A_mesh)) if A_mesh > 0 else m
            parts = []
            if nb:
                fi = rng.choice(len(self.f_area), size=nb, p=self.f_area / A_box)
                u = self.f_u0[fi] + rng.random(nb) * (self.f_u1[fi] - self.f_u0[fi])
                v = self.f_v0[fi] + rng.random(nb) * (self.f_v1[fi] - self.f_v0[fi])
                P = _face_points(self.f_ax[fi], self.f_co[fi], u, v)
                parts.append(P[self._filter_box_points(P, self.f_src[fi])])
            if m - nb:
                parts.append(self._mesh_random(m - nb, rng))
            P = np.concatenate(parts) if parts else np.zeros((0, 3))
            if len(P) > 1:
                P = P[rng.permutation(len(P))]
            out.append(P)
            have += len(P)
            if have >= n:
                break
        P = np.concatenate(out)[:n]
        return P.astype(np.float32)

    def _mesh_random(self, m, rng):
        A = self.t_area.sum()
        ti = rng.choice(len(self.t_area), size=m, p=self.t_area / A)
        r1, r2 = rng.random(m), rng.random(m)
        flip = r1 + r2 > 1
        r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
        a, b, c = self.V[self.F[ti, 0]], self.V[self.F[ti, 1]], self.V[self.F[ti, 2]]
        return a + r1[:, None] * (b - a) + r2[:, None] * (c - a)

    def dense_points(self, spacing, rng: np.random.Generator, max_points: int = 4_000_000, voxel_frame=None):
        """Points dense enough to hit every voxel / cell a surface crosses: regular grids on box faces
        (``spacing`` per axis, scalar or (3,)), random samples at 4 per ``spacing_u * spacing_v`` on mesh
        triangles (plus their vertices). With ``voxel_frame=(origin, voxel_size)`` box faces get exactly one point
        per voxel they cross (the voxel centre clamped onto the face): an exact face voxelisation."""
        sp = np.broadcast_to(np.asarray(spacing, np.float64), (3,))
        parts = []
        if len(self.f_area) and voxel_frame is not None:
            vo, vsz = (np.asarray(a, np.float64) for a in voxel_frame)
            uax = np.where(self.f_ax == 0, 1, 0)
            vax = np.where(self.f_ax == 2, 1, 2)
            ou, su, ov, sv = vo[uax], vsz[uax], vo[vax], vsz[vax]
            iu0 = np.floor((self.f_u0 - ou) / su + 1e-9).astype(np.int64)
            iu1 = np.maximum(iu0 + 1, np.ceil((self.f_u1 - ou) / su - 1e-9).astype(np.int64))
            iv0 = np.floor((self.f_v0 - ov) / sv + 1e-9).astype(np.int64)
            iv1 = np.maximum(iv0 + 1, np.ceil((self.f_v1 - ov) / sv - 1e-9).astype(np.int64))
            nu, nv = iu1 - iu0, iv1 - iv0
            cnt = nu * nv
            fi = np.repeat(np.arange(len(cnt)), cnt)
            k = np.arange(len(fi)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            u = np.clip(ou[fi] + (iu0[fi] + k % nu[fi] + 0.5) * su[fi], self.f_u0[fi], self.f_u1[fi])
            v = np.clip(ov[fi] + (iv0[fi] + k // nu[fi] + 0.5) * sv[fi], self.f_v0[fi], self.f_v1[fi])
            P = _face_points(self.f_ax[fi], self.f_co[fi], u, v)
            parts.append(P[self._filter_box_points(P, self.f_src[fi])])
        elif len(self.f_area):
            su = np.where(self.f_ax == 0, sp[1], sp[0])
            sv = np.where(self.f_ax == 2, sp[1], sp[2])
            nu = np.maximum(1, np.ceil((self.f_u1 - self.f_u0) / su)).astype(np.int64)
            nv = np.maximum(1, np.ceil((self.f_v1 - self.f_v0) / sv)).astype(np.int64)
            cnt = nu * nv
            total = int(cnt.sum())
            if total > max_points:
                scale = np.sqrt(total / max_points)
                nu = np.maximum(1, (nu / scale).astype(np.int64))
                nv = np.maximum(1, (nv / scale).astype(np.int64))
                cnt = nu * nv
            fi = np.repeat(np.arange(len(cnt)), cnt)
            start = np.repeat(np.cumsum(cnt) - cnt, cnt)
            k = np.arange(len(fi)) - start
            ku = k % nu[fi]
            kv = k // nu[fi]
            u = self.f_u0[fi] + (ku + 0.5) / nu[fi] * (self.f_u1[fi] - self.f_u0[fi])
            v = self.f_v0[fi] + (kv + 0.5) / nv[fi] * (self.f_v1[fi] - self.f_v0[fi])
            P = _face_points(self.f_ax[fi], self.f_co[fi], u, v)
            parts.append(P[self._filter_box_points(P, self.f_src[fi])])
        spacing = float(np.sqrt(np.sort(sp)[0] * np.sort(sp)[1]))
        if len(self.t_area) and self.t_area.sum() > 0:
            m = int(min(max_points, 4.0 * self.t_area.sum() / spacing**2))
            parts.append(self._mesh_random(max(m, 1), rng))
            used = np.unique(self.F[self.t_area > 0])
            parts.append(self.V[used])
        return np.concatenate(parts) if parts else np.zeros((0, 3))


# ---------------------------------------------------------------------------------------------------------------
# 2D maps
# ---------------------------------------------------------------------------------------------------------------


def _mesh_band_occupancy(V, F, origin, shape, c, h, b):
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


def compute_maps_2d(geometry: SceneGeometry, config: Optional[GroundTruthConfig] = None, surfaces=None) -> dict:
    """The 2D maps only (fast; what connectivity tests need). Keys: origin_xy, occupancy, inside, layout,
    layout_reference, navigable, start_area."""
    cfg = config or GroundTruthConfig()
    c = float(cfg.cell_size_m)
    h, b, r = float(cfg.flight_height_m), float(cfg.height_band_m), float(cfg.drone_radius_m)
    origin, shape = _grid_frame(geometry.bounds, c)
    occ = np.zeros(shape, bool)
    inside = np.zeros(shape, bool)
    near = np.zeros(shape, bool)  # centre within drone radius of band geometry (boxes, exact)
    kinds = np.asarray(list(geometry.box_kinds), dtype=object)
    lo, hi = _box_minmax(geometry.boxes)
    cx = origin[0] + (np.arange(shape[0]) + 0.5) * c
    cy = origin[1] + (np.arange(shape[1]) + 0.5) * c
    if len(lo):
        band = (kinds != "floor") & (kinds != "ceiling") & (lo[:, 2] < h + b) & (hi[:, 2] > h - b)
        for k in np.flatnonzero(band):
            i0 = int(np.floor((lo[k, 0] - origin[0]) / c + 1e-6))
            i1 = int(np.ceil((hi[k, 0] - origin[0]) / c - 1e-6))
            j0 = int(np.floor((lo[k, 1] - origin[1]) / c + 1e-6))
            j1 = int(np.ceil((hi[k, 1] - origin[1]) / c - 1e-6))
            occ[max(i0, 0) : max(i1, i0 + 1), max(j0, 0) : max(j1, j0 + 1)] = True
            # exact distance from cell centres to the rectangle
            a0 = max(0, int(np.floor((lo[k, 0] - r - origin[0]) / c)))
            a1 = min(shape[0], int(np.ceil((hi[k, 0] + r - origin[0]) / c)) + 1)
            b0 = max(0, int(np.floor((lo[k, 1] - r - origin[1]) / c)))
            b1 = min(shape[1], int(np.ceil((hi[k, 1] + r - origin[1]) / c)) + 1)
            dx = np.maximum(np.maximum(lo[k, 0] - cx[a0:a1], 0), cx[a0:a1] - hi[k, 0])
            dy = np.maximum(np.maximum(lo[k, 1] - cy[b0:b1], 0), cy[b0:b1] - hi[k, 1])
            near[a0:a1, b0:b1] |= (dx[:, None] ** 2 + dy[None, :] ** 2) <= r * r
        roof = kinds == "ceiling"
        if not roof.any():
            roof = kinds == "floor"
        for k in np.flatnonzero(roof):
            i0 = max(0, int(np.ceil((lo[k, 0] - origin[0]) / c - 0.5)))
            i1 = min(shape[0], int(np.floor((hi[k, 0] - origin[0]) / c - 0.5)) + 1)
            j0 = max(0, int(np.ceil((lo[k, 1] - origin[1]) / c - 0.5)))
            j1 = min(shape[1], int(np.floor((hi[k, 1] - origin[1]) / c - 0.5)) + 1)
            inside[i0:i1, j0:j1] = True
    mesh = None
    if geometry.mesh_path:
        if surfaces is None:
            surfaces = _Surfaces(geometry, cfg)
        mesh = surfaces
    if mesh is not None and len(mesh.F):
        mocc = _mesh_band_occupancy(mesh.V, mesh.F, origin, shape, c, h, b)
        # inside from dense samples above and below the band
        rng = np.random.default_rng(cfg.seed + 7)
        n_inside = int(min(4_000_000, 16 * mesh.t_area.sum() / c**2)) + 1
        P = np.concatenate([mesh._mesh_random(n_inside, rng), mesh.V])
        ij = np.floor((P[:, :2] - origin) / c).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
        above = np.zeros(shape, bool)
        below = np.zeros(shape, bool)
        up = ok & (P[:, 2] > h + b)
        dn = ok & (P[:, 2] < h - b)
        above[ij[up, 0], ij[up, 1]] = True
        below[ij[dn, 0], ij[dn, 1]] = True
        # close sampling gaps of single cells
        above = ndimage.binary_closing(above, structure=np.ones((3, 3)), border_value=0) | above
        below = ndimage.binary_closing(below, structure=np.ones((3, 3)), border_value=0) | below
        m_inside = above & below
        free = ~mocc
        lab, n = ndimage.label(free)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        border = border[border > 0]
        enclosed = free & ~np.isin(lab, border)
        if m_inside.sum() < 0.5 * below.sum():
            m_inside = below & (enclosed | mocc)
        # solid fill: small enclosed free pockets
        if n:
            sizes = np.bincount(lab.ravel(), minlength=n + 1)
            small = sizes * c * c < cfg.solid_fill_max_area_m2
            small[0] = False
            small[border] = False
            mocc |= small[lab]
        occ |= mocc
        inside |= m_inside
        near |= ndimage.binary_dilation(mocc, structure=_disk_offsets(r / c))
    free_in = inside & ~occ
    has_free_nbr = np.zeros(shape, bool)
    for (dx, dy) in _N4:
        has_free_nbr |= _shift(free_in, dx, dy)
    layout = occ & has_free_nbr
    # GLEAM reference: hole fill (all 4 neighbours occupied), then interior removal (all 8 neighbours occupied)
    all4 = np.ones(shape, bool)
    for (dx, dy) in _N4:
        all4 &= _shift(occ, dx, dy)
    filled = occ | all4
    all8 = np.ones(shape, bool)
    for (dx, dy) in _N8:
        all8 &= _shift(filled, dx, dy)
    layout_ref = filled & ~all8
    navigable = inside & ~occ & ~near
    # one-cell non-navigable margin
    navigable[0, :] = navigable[-1, :] = navigable[:, 0] = navigable[:, -1] = False
    main = largest_component(navigable)
    if navigable.any():
        edt = ndimage.distance_transform_edt(navigable)
        start = navigable & ((edt - 0.5) * c >= cfg.start_margin_m - 1e-9) & main
    else:
        start = np.zeros(shape, bool)
    return {
        "origin_xy": origin.astype(np.float32),
        "occupancy": occ,
        "inside": inside,
        "layout": layout,
        "layout_reference": layout_ref,
        "navigable": navigable,
        "start_area": start,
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


def surface_voxels_from_points(P: np.ndarray, origin, vs, shape) -> np.ndarray:
    idx = np.floor((P - origin) / vs).astype(np.int64)
    idx = np.clip(idx, 0, np.array(shape) - 1)
    grid = np.zeros(shape, bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    pad = np.pad(grid, 1, constant_values=False)
    interior = pad[1:-1, 1:-1, 1:-1].copy()
    for ax in range(3):
        for d in (-1, 1):
            interior &= np.roll(pad, d, axis=ax)[1:-1, 1:-1, 1:-1]  # padded: no wrap into the grid
    surf = grid & ~interior
    return np.argwhere(surf).astype(np.int32)


def compute_ground_truth(geometry: SceneGeometry, config: Optional[GroundTruthConfig] = None) -> SceneGroundTruth:
    cfg = config or GroundTruthConfig()
    surfaces = _Surfaces(geometry, cfg)
    maps = compute_maps_2d(geometry, cfg, surfaces=surfaces)
    rng = np.random.default_rng(cfg.seed)
    pts = surfaces.random_points(int(cfg.num_surface_points), rng)
    vorigin, vs, vshape = _voxel_frame(geometry.bounds, cfg)
    dense = surfaces.dense_points(vs / 2.0, np.random.default_rng(cfg.seed + 1), voxel_frame=(vorigin, vs))
    vox = surface_voxels_from_points(dense, vorigin, vs, vshape) if len(dense) else np.zeros((0, 3), np.int32)
    return SceneGroundTruth(
        cell_size_m=float(cfg.cell_size_m),
        origin_xy=maps["origin_xy"],
        flight_height_m=float(cfg.flight_height_m),
        occupancy=maps["occupancy"],
        layout=maps["layout"],
        layout_reference=maps["layout_reference"],
        navigable=maps["navigable"],
        start_area=maps["start_area"],
        surface_points=pts,
        voxel_origin=vorigin.astype(np.float32),
        voxel_size_m=vs.astype(np.float32),
        voxel_shape=vshape,
        surface_voxels=vox,
        bounds=np.asarray(geometry.bounds, np.float32),
    )
