"""The map update from depth images (``OccupancyGrid.integrate_depth``): its endpoints, chosen without world points.

:meth:`gleam_ms.ops.mapping.OccupancyGrid.integrate` is the readable reference: it takes world points. This unit
gives the same hits from the depth images themselves. It computes every pixel's height (as
``depth_to_points`` would, to the bit) and back-projects only the in-band pixels (a few percent). So its hits,
and the rays to them, are bit-identical to ``integrate``'s. The out-of-band returns are replaced by one
candidate per image column: the return whose pulled-back ray is longest (``depth * min(1, carve / dz)``).
With level cameras centred on the sensor, every pixel of a column lies on one azimuth, so that ray crosses the
cells the shorter ones would have.

**Per image column.** A level camera (up axis exactly world z) puts every pixel of a column in one vertical plane,
and its world xy is then the same float for every row at a given depth: it is a function of (camera, column,
depth). ManiSkill's depth is a z-depth, so a wall seen down one column has one depth value. Only the first in-band
pixel of each run of equal depth down a column is back-projected (:func:`in_band_run_starts`): the set of hit
cells, hence the rays and the map, is that of back-projecting every in-band pixel (``per_pixel=True``, the oracle
in ``tests/test_ops_mapping_columns.py``), with a few runs per column instead of the whole column. Cameras that
are not exactly level keep every in-band pixel. The rays themselves are already one per distinct hit cell, not
per pixel: fewer than the columns, since neighbouring columns share cells. A per-column *ray* would not be
exact either: the Bresenham trace to a nearer cell of a column is not in general a prefix (nor a subset) of the
trace to a farther one, since both end on cells rounded from continuous points (docs/performance.md).

Bit-identity with ``integrate`` is the contract, guarded by ``tests/test_ops_mapping.py``
(``test_integrate_depth_equals_integrate_in_closed_rooms``). It is why some steps below copy the reference's
float operations exactly rather than their simplest form (see :func:`in_band_pull_back` and
:func:`keys_or_spare`). How fast it is, and why: docs/performance.md, "Map update".
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import torch

from gleam_ms.ops.depth import pixel_ray_terms
from gleam_ms.ops.masks import flat_nonzero
from gleam_ms.ops.padded_grid import PaddedGrid

__all__ = ["DepthEndpoints", "DepthWorkPlanes", "PixelLookup", "PixelRays", "depth_endpoints", "in_band_run_starts",
           "level_cameras", "padded_cell_keys"]


class DepthEndpoints(NamedTuple):
    """Endpoints of one kind, per point: env (n,) long, padded cell key (n,) long (-1: dropped), world xy (n, 2)."""

    env: torch.Tensor
    keys: torch.Tensor
    world_xy: torch.Tensor


class DepthWorkPlanes:
    """(dz, in band, reach, run start, within far) float32 work planes and one bool plane of the image batch's shape
    (B, C, H, W).

    Masks are 0/1 float planes: on CPU a comparison written to a float plane, then cast to bool, costs a quarter of
    the same comparison written to bool. On CPU the planes are kept between calls: a fresh megabyte tensor costs
    page faults (the allocator hands such blocks back to the OS) that take as long as the pass itself. CUDA's
    caching allocator already reuses its blocks, so there they are allocated per call and not held.
    """

    def __init__(self) -> None:
        self._planes: Optional[tuple[torch.Tensor, ...]] = None

    @staticmethod
    def _allocate(shape: torch.Size, device: torch.device) -> tuple[torch.Tensor, ...]:
        return (*(torch.empty(shape, device=device) for _ in range(5)), torch.empty(shape, dtype=torch.bool,
                                                                                    device=device))

    def get(self, shape: torch.Size, device: torch.device) -> tuple[torch.Tensor, ...]:
        if device.type != "cpu":
            return self._allocate(shape, device)
        if self._planes is None or self._planes[0].shape != shape:
            self._planes = self._allocate(shape, device)
        return self._planes


def padded_cell_keys(padded: PaddedGrid, origin_xy: torch.Tensor, cell_size_m: float, env: torch.Tensor,
                     world_xy: torch.Tensor, sensor_xy: torch.Tensor, shrink: Optional[torch.Tensor]) -> torch.Tensor:
    """Padded keys (n,) in ``padded.key_dtype`` of the cells of world points ``world_xy`` (n, 2) of envs ``env``.

    Each point is first pulled back towards its env's sensor as ``s + (p - s) * shrink`` unless ``shrink`` is
    None: the very float operations of ``integrate``, both axes at once. Beyond the grid: the ring.
    """
    scale = torch.tensor(1.0 / cell_size_m, device=origin_xy.device)
    # Per env: sensor xy, then -origin / cell (as integrate computes it), gathered once per point.
    per_env = torch.cat((sensor_xy, -origin_xy * scale), dim=1).index_select(0, env)
    if shrink is not None:
        sensor = per_env[:, :2]
        world_xy = torch.addcmul(sensor, world_xy - sensor, shrink)
    cells = torch.floor(torch.addcmul(per_env[:, 2:], world_xy, scale)).clamp_(padded.cell_min, padded.cell_max)
    cells = cells.to(padded.key_dtype)
    return torch.add(cells[:, 1] + padded.env_base_float.index_select(0, env), cells[:, 0], alpha=padded.W + 2)


def in_band_pull_back(carve_band_m: Optional[float], device: torch.device) -> Optional[torch.Tensor]:
    """The pull-back factor ``integrate`` gives an in-band point: ``min(1, carve / clamp_min(dz = 0, 1e-6))``.

    That is 1 unless ``carve_band_m`` < 1e-6. It is computed with the reference's operations, not written as
    1.0, so that the rare tiny carving band still gives the reference's keys. None: no pull-back (no carving).
    """
    if carve_band_m is None:
        return None
    return (carve_band_m / torch.zeros(1, device=device).clamp_min(1e-6)).clamp_max(1.0)


def keys_or_spare(keys: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """``keys`` (float, integral) where ``keep``, else -1 (the spare mark), as long.

    ``(k + 1) * keep - 1`` instead of ``torch.where``: exact for integral keys, and it keeps every slot, which
    saves a compaction of the chosen pixels.
    """
    return keys.add_(1).mul_(keep).sub_(1).long()


class PixelLookup(NamedTuple):
    """Flat indices of chosen pixels into the tables of :class:`PixelRays` (all (n,) long)."""

    camera: torch.Tensor  # into (B * C,) per-camera rows
    column: torch.Tensor  # into (B * C * W,) a_u
    row: torch.Tensor  # into (B * C * H,) b_v
    pixel: torch.Tensor  # into the (B * C * H * W,) image batch


class PixelRays:
    """Pixel rays of depth_to_points, as a whole (B, C, H, W) plane (height) or for chosen pixels (xy).

    The operations and their order are depth_to_points', so both give the same floats.
    """

    def __init__(self, a_u: torch.Tensor, b_v: torch.Tensor, rotation: torch.Tensor, translation: torch.Tensor,
                 depth: torch.Tensor) -> None:
        self.a_u, self.b_v, self.rotation, self.translation = a_u, b_v, rotation, translation
        self.shape = depth.shape
        self.depth = depth.view(-1)
        B, C = depth.shape[:2]
        # Rows x and y of R and t, one row of 8 per camera ([R00 R01 R02 R10 R11 R12 t0 t1]): one gather
        # per pixel instead of one per table and axis.
        self.camera_rows = torch.cat((rotation[:, :, :2].reshape(B * C, 6), translation[:, :, :2].reshape(B * C, 2)), 1)

    @staticmethod
    def per_camera(value: torch.Tensor) -> torch.Tensor:
        """(B, C) -> (B, C, 1, 1), to broadcast over the image."""
        return value[:, :, None, None]

    def direction_z(self, out: torch.Tensor) -> torch.Tensor:
        """World z of every pixel's ray, written to ``out`` (B, C, H, W)."""
        r0, r1, r2 = (self.per_camera(self.rotation[:, :, 2, k]) for k in range(3))
        return torch.add(self.a_u * r0, self.b_v * r1 - r2, out=out)

    def locate(self, env: torch.Tensor, camera: torch.Tensor, row: Optional[torch.Tensor], column: torch.Tensor,
               row_of_column: Optional[torch.Tensor] = None) -> PixelLookup:
        """Table indices of pixels (env, camera, row, column) (n,) each, as from ``nonzero`` (no
        divisions); with ``row`` None, the row is looked up per column in ``row_of_column`` (B, C, W)."""
        _, C, H, W = self.shape
        camera = torch.add(camera, env, alpha=C)
        flat_column = torch.add(column, camera, alpha=W)
        if row is None:
            row = row_of_column.view(-1).index_select(0, flat_column)
        flat_row = torch.add(row, camera, alpha=H)
        return PixelLookup(camera, flat_column, flat_row, torch.add(column, flat_row, alpha=W))

    def locate_pixels(self, pixel: torch.Tensor) -> tuple[torch.Tensor, PixelLookup]:
        """(env (n,) long, table indices) of pixels given by their flat indices ``pixel`` (n,) into the image batch."""
        _, C, H, W = self.shape
        flat_row = torch.div(pixel, W, rounding_mode="floor")
        camera = torch.div(flat_row, H, rounding_mode="floor")
        flat_column = (pixel - flat_row * W).add_(camera, alpha=W)
        return torch.div(camera, C, rounding_mode="floor"), PixelLookup(camera, flat_column, flat_row, pixel)

    def world_xy(self, at: PixelLookup, depth: torch.Tensor) -> torch.Tensor:
        """(n, 2) world xy of the returns ``depth`` (n,) at pixels ``at``."""
        rows = self.camera_rows.index_select(0, at.camera)
        r = rows[:, :6].view(-1, 2, 3)  # r[:, axis, k] = R[axis, k]
        a_u = self.a_u.reshape(-1).index_select(0, at.column)[:, None]
        b_v = self.b_v.reshape(-1).index_select(0, at.row)[:, None]
        direction = a_u * r[..., 0] + (b_v * r[..., 1] - r[..., 2])
        return torch.addcmul(rows[:, 6:], depth[:, None], direction)


def level_cameras(rotation: torch.Tensor) -> torch.Tensor:
    """(B, C) bool: the cameras of ``rotation`` (B, C, 3, 3) whose up axis has exactly zero world x and y.

    For such a camera ``b_v * R[:2, 1]`` is +-0, so a pixel's world xy, ``t + d (a_u R[:, 0] + (b_v R[:, 1] -
    R[:, 2]))``, is the same float for every row of a column: it depends on the camera, the column and the depth.
    """
    return (rotation[..., :2, 1] == 0).all(-1)


def in_band_run_starts(in_band: torch.Tensor, depth: torch.Tensor, level: torch.Tensor,
                       out: torch.Tensor) -> torch.Tensor:
    """The in-band pixels that start a run of equal depth down their column, written to ``out`` (B, C, H, W) as 0/1
    floats; ``in_band`` is a 0/1 float plane of the same shape.

    A pixel of a level camera (``level`` (B, C) bool, :func:`level_cameras`) whose row above is in band with the
    same depth has that pixel's world xy, cell key and filters (depth > 0, ``far_m``, env), so back-projecting the
    run's first pixel gives the same set of hit marks. A wall's pixels in one column share their z-depth, so a
    column's in-band pixels collapse to a few runs. Cameras that are not level keep every in-band pixel.
    """
    # Equal floats: +0 and -0 (missing returns, dropped by depth > 0 wherever the run starts) may share a run, and a
    # NaN depth (never in band) starts none.
    same_as_above = torch.eq(depth[:, :, 1:], depth[:, :, :-1], out=out[:, :, 1:])
    same_as_above.mul_(in_band[:, :, :-1]).mul_(level.to(out.dtype)[:, :, None, None])
    out[:, :, :1] = in_band[:, :, :1]
    # in band and not (same depth as an in-band pixel above): in_band - in_band * same.
    torch.addcmul(in_band[:, :, 1:], in_band[:, :, 1:], same_as_above, value=-1, out=same_as_above)
    return out


def _hit_endpoints(grid, rays: PixelRays, dz: torch.Tensor, in_band_plane: torch.Tensor, run_plane: torch.Tensor,
                   chosen_plane: torch.Tensor, band_m: float, far_m: Optional[float],
                   active_env: Optional[torch.Tensor], sensor: torch.Tensor,
                   pull_back: Optional[float], per_pixel: bool) -> DepthEndpoints:
    """The in-band returns, back-projected: only they get their world xy (a few percent of the image), and of
    those only the first of each run of equal depth down a level camera's column (:func:`in_band_run_starts`)
    unless ``per_pixel``.

    Missing returns, returns beyond ``far_m`` and masked envs keep their slot with key -1.
    """
    chosen = torch.le(dz, band_m, out=in_band_plane)
    if not per_pixel:
        chosen = in_band_run_starts(chosen, rays.depth.view(rays.shape), level_cameras(rays.rotation), run_plane)
    env, at = rays.locate_pixels(flat_nonzero(chosen_plane.copy_(chosen)))
    d = rays.depth.index_select(0, at.pixel)
    keep = d > 0
    if far_m is not None:
        keep &= d <= far_m
    if active_env is not None:
        keep &= active_env.index_select(0, env)
    hit_xy = rays.world_xy(at, d)
    shrink = in_band_pull_back(pull_back, grid.device)
    keys = padded_cell_keys(grid._padded, grid.origin_xy, grid.cell_size_m, env, hit_xy, sensor, shrink)
    return DepthEndpoints(env, keys_or_spare(keys, keep), hit_xy)


def _column_max(plane: torch.Tensor, work: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``plane.max(dim=2)``, (B, C, W) values and rows, for a (B, C, H, W) ``plane``; ``work`` is a float plane of its
    shape (overwritten).

    The row is the first one holding the column's maximum, as ``max`` picks it: the largest ``H - row`` among the rows
    equal to it. On CPU that is a quarter of ``max``'s cost with indices (``amax`` is vectorised, ``max`` with indices
    is not). A column whose maximum is NaN gets row H (the callers drop such columns).
    """
    H = plane.shape[2]
    best = plane.amax(dim=2)
    rows_from_bottom = torch.arange(H, 0, -1, dtype=plane.dtype, device=plane.device)[:, None]
    torch.eq(plane, best[:, :, None], out=work).mul_(rows_from_bottom)
    return best, (H - work.amax(dim=2)).long()


def _clearing_endpoints(grid, rays: PixelRays, dz: torch.Tensor, reach_plane: torch.Tensor, far_plane: torch.Tensor,
                        band_m: float, far_m: Optional[float], active_env: Optional[torch.Tensor], sensor: torch.Tensor,
                        carve_band_m: float) -> DepthEndpoints:
    """Per image column, the out-of-band return whose pulled-back ray is longest: ``depth * min(1, carve / dz)``.

    In-band pixels get dz = inf, hence reach 0, and missing returns reach <= 0: neither is chosen, so every
    chosen pixel is a real return (0 < depth <= far_m).
    """
    reach = torch.threshold(dz, band_m, math.inf, out=reach_plane).clamp_min_(carve_band_m)
    torch.div(rays.depth.view(rays.shape), reach, out=reach)
    if far_m is not None:
        # The 0/1 mask written as float32: a product with a bool plane promotes per element (about 6x slower).
        reach.mul_(torch.le(rays.depth.view(rays.shape), far_m, out=far_plane))
    best, best_row = _column_max(reach, far_plane)  # (B, C, W)
    chosen = best > 0
    if active_env is not None:
        chosen &= active_env[:, None, None]
    env, camera, column = torch.nonzero(chosen).unbind(1)
    at = rays.locate(env, camera, None, column, best_row)
    d = rays.depth.index_select(0, at.pixel)
    shrink = (carve_band_m / dz.view(-1).index_select(0, at.pixel).clamp_min(1e-6)).clamp_max(1.0)
    clear_xy = rays.world_xy(at, d)
    keys = padded_cell_keys(grid._padded, grid.origin_xy, grid.cell_size_m, env, clear_xy, sensor, shrink[:, None])
    return DepthEndpoints(env, keys.long(), clear_xy)


def depth_endpoints(grid, planes: DepthWorkPlanes, depth_m: torch.Tensor, intrinsic: torch.Tensor,
                    cam2world_gl: torch.Tensor, sensor_xy: torch.Tensor, height: torch.Tensor, band_m: float,
                    active_env: Optional[torch.Tensor], carve_band_m: Optional[float],
                    far_m: Optional[float], per_pixel: bool = False) -> list[DepthEndpoints]:
    """The endpoints of one keyframe of depth images for ``grid`` (an :class:`~gleam_ms.ops.mapping.OccupancyGrid`).

    Args:
        grid: the map being updated (its origin, cell size and padded key space).
        planes: the grid's work planes.
        depth_m, intrinsic, cam2world_gl, far_m: as for :func:`gleam_ms.ops.depth.depth_to_points`.
        sensor_xy: (B, 2) world xy of the rays' start.
        height: (B,) height of the band's centre, metres.
        band_m: half height of the obstacle band.
        active_env: (B,) bool envs to update, or None for all.
        carve_band_m: the carving band, or None when out-of-band returns carve nothing.
        per_pixel: back-project every in-band pixel, not one per run of equal depth down a column (the oracle:
            the hit marks are the same set).

    Returns:
        The hits, then (when carving) the clearing endpoints.
    """
    a_u, b_v, rotation, translation = pixel_ray_terms(depth_m, intrinsic, cam2world_gl)
    device = grid.device
    depth = depth_m.to(device, torch.float32).contiguous()
    rays = PixelRays(a_u.to(device), b_v.to(device), rotation.to(device), translation.to(device), depth)
    sensor = sensor_xy.to(device, torch.float32)
    dz_plane, in_band_plane, reach_plane, run_plane, far_plane, chosen_plane = planes.get(depth.shape, device)

    # Height above the band's centre, computed exactly as depth_to_points + integrate do.
    dz = rays.direction_z(out=dz_plane)
    torch.addcmul(rays.per_camera(rays.translation[..., 2]), depth, dz, out=dz)
    dz.sub_(height[:, None, None, None]).abs_()

    endpoints = [_hit_endpoints(grid, rays, dz, in_band_plane, run_plane, chosen_plane, band_m, far_m, active_env,
                                sensor, carve_band_m, per_pixel)]
    if carve_band_m is not None:
        endpoints.append(_clearing_endpoints(grid, rays, dz, reach_plane, far_plane, band_m, far_m, active_env, sensor,
                                             carve_band_m))
    return endpoints
