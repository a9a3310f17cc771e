"""The global 2D probabilistic map: batched Bresenham ray casting into a log-odds occupancy grid.

Each env owns an (H, W) grid of log-odds values, indexed [i, j] with i along world +x and j along world
+y; cell (i, j) covers ``origin_xy + [i, i+1) * cell_size_m`` x ``origin_xy + [j, j+1) * cell_size_m``.

**Height band.** The map describes free space *at flight height*. A depth point is an obstacle hit when
its height lies within ``flight_height_m +- band_m`` (default 0.25 m). The GLEAM reference keeps a
single ~2 cm voxel slab just below 1.5 m with cameras 0.1 m above it, so walls nearer than about 1 m
never reach the slab; a 0.5 m band around a camera at flight height catches every wall the horizontal
rows of the image see, near or far, and is about the size of a drone (anything in it is an obstacle
to fly through). Points below the band (floor, low furniture) or above it (ceiling) are not obstacles,
and their rays prove free space only where the ray itself is near flight height: a ray rising to
the ceiling passes over a cabinet whose top is at 1.6 m. So by default
(``carve_free_from_out_of_band=True``) such a ray carves free space, without a hit, only up to where it
leaves ``flight_height_m +- carve_band_m`` (0.1 m, the drone's own band); beyond that it proves nothing
at flight height.

**Update rule (per integrate call).** Hit endpoint cells are deduplicated per env first (4x256^2 points
collapse to a few thousand cells), then one 2D Bresenham ray is cast from the sensor's cell to each
hit cell. Every cell a ray passes (endpoint excluded) gets one ``log_odds_miss`` update per call
however many rays cross it; every hit cell gets one ``log_odds_hit``; hits win over misses in the same
call (a grazing ray must not erase the wall it just saw); values are clamped. Points beyond the grid
are never hits; their rays are clipped at the grid border (whose cell they pass) and still carve what
lies inside. Rays that only clear space (to out-of-band points and to points beyond the grid) end on
whole areas of floor or ceiling, tens of thousands of cells; they are thinned to the farthest endpoint
per azimuth bin around the sensor (two bins per cell of circumference at the farthest endpoint), and
dropped where a hit ray of the same bin reaches as far; the kept rays still pass through nearly every
cell the others would have crossed (a rare cell at the rim may wait for the next keyframe) at a few
percent of the cost, and in a closed room none are left.

**Two ways in.** :meth:`OccupancyGrid.integrate` takes world points and is the readable reference of the
rule above. :meth:`OccupancyGrid.integrate_depth` takes the depth images and is what the task calls: it
back-projects only the in-band pixels (of a level camera's column, one per run of equal depth), so its hits and
the rays to them are bit-identical to ``integrate``'s, and keeps one clearing candidate per image column (:mod:`gleam_ms.ops.mapping_depth`). Maps
equal ``integrate``'s in closed rooms; where open directions leave clearing rays, a rare rim cell may miss
(or get) its free update.

Defaults are OctoMap's sensor model (hit p=0.7 -> +0.85, miss p=0.4 -> -0.4, clamp p in [0.12, 0.97]
-> [-2, 3.5]) with a dead band for "unknown": a cell is occupied above +0.4 and free below -0.2, so one
hit makes an unknown cell occupied, one miss makes it free, a hit followed by three misses turns it
free, and a saturated free cell needs three hits to turn occupied.
"""

from __future__ import annotations

import math
from typing import Optional, Union

import torch

from gleam_ms.core.constants import FREE, OCCUPIED
from gleam_ms.ops.mapping_depth import DepthWorkPlanes, depth_endpoints
from gleam_ms.ops.masks import any_true, as_float, flat_nonzero
from gleam_ms.ops.padded_grid import PaddedGrid, mark_where

__all__ = ["bresenham_cells", "OccupancyGrid", "DEFAULT_BAND_M"]

DEFAULT_BAND_M: float = 0.25
"""Half height of the obstacle band around flight height, metres."""
DEFAULT_CARVE_BAND_M: float = 0.1
"""Rays to out-of-band points carve free space only while within this height of the flight height, metres."""


def bresenham_cells(
    start: torch.Tensor, end: torch.Tensor, max_cells: Optional[int] = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """All cells of R integer Bresenham segments, both ends included, without a loop over rays.

    The cells are exactly those of the classic all-octant integer algorithm (``err = dx - dy``,
    ``e2 = 2 err``, step the first coordinate if ``e2 >= -dy``, the second if ``e2 <= dx``) run from
    ``start`` to ``end``. Closed form used here: with ``L = max(|dr|, |dc|)`` steps along the major axis
    and ``m = min(|dr|, |dc|)``, step k (0..L) moves k cells along the major axis and
    ``floor((2 k m + L) / (2 L))`` cells along the minor axis, i.e. the ideal line rounded to the
    nearest cell with exact halves rounded away from ``start``.

    Args:
        start: (R, 2) long (row, col) of the first cell of each ray.
        end: (R, 2) long (row, col) of the last cell of each ray.
        max_cells: if given, keep only the first ``max_cells`` cells of each ray (bounds memory for
            rays that leave a grid; the kept cells are unchanged).

    Returns:
        ray_index: (N,) long, the ray each cell belongs to (rays in order, cells from start to end).
        cells: (N, 2) long (row, col), N = sum over rays of ``L + 1`` (or fewer with ``max_cells``).
    """
    if start.shape != end.shape or start.dim() != 2 or start.shape[1] != 2:
        raise ValueError(f"start and end must both be (R, 2), got {tuple(start.shape)} and {tuple(end.shape)}")
    if start.dtype != torch.long or end.dtype != torch.long:
        raise ValueError(f"start and end must be long tensors, got {start.dtype} and {end.dtype}")
    row, col, step, length = _bresenham_padded(start, end)
    keep = step <= length[:, None]
    if max_cells is not None:
        keep &= step < max_cells
    ray_index = torch.nonzero(keep)[:, 0]
    return ray_index, torch.stack((row[keep], col[keep]), dim=1).long()


def _bresenham_padded(
    start: torch.Tensor, end: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Core of :func:`bresenham_cells` on a (R, K) block, K = longest ray + 1, with no per-cell gathers.

    Returns row, col (R, K) int32, step (1, K) int32 and the major-axis length L (R,) int32 of every
    ray (int32 halves the memory traffic; grids are far below 2^31 cells); entries with step > L
    repeat the ray's last cell (padding, still a valid cell).
    """
    start, end = start.to(torch.int32), end.to(torch.int32)
    delta = end - start
    magnitude = delta.abs()
    length, minor_length = magnitude.max(dim=1).values, magnitude.min(dim=1).values
    row_major = magnitude[:, 0] >= magnitude[:, 1]
    sign = torch.sign(delta)
    longest = int(length.max()) if length.numel() else 0
    step = torch.arange(longest + 1, device=start.device, dtype=torch.int32)[None]
    k = torch.minimum(step, length[:, None])
    minor = torch.div(k * (2 * minor_length)[:, None] + length[:, None], (2 * length.clamp_min(1))[:, None],
                      rounding_mode="floor")
    row_sign, col_sign = sign[:, 0:1], sign[:, 1:2]
    major_is_row = row_major[:, None].to(torch.int32)
    along_row = minor + major_is_row * (k - minor)  # k where the major axis is the row, else minor
    row = start[:, 0:1] + row_sign * along_row
    col = start[:, 1:2] + col_sign * (k + minor - along_row)
    return row, col, step, length


class OccupancyGrid:
    """Batched log-odds occupancy grid at flight height, one (H, W) map per env (see module doc)."""

    def __init__(
        self,
        num_envs: int,
        shape: tuple[int, int],
        cell_size_m: float = 0.1,
        device: Union[str, torch.device] = "cpu",
        log_odds_hit: float = 0.85,
        log_odds_miss: float = -0.4,
        clamp: tuple[float, float] = (-2.0, 3.5),
        occupied_threshold: float = 0.4,
        free_threshold: float = -0.2,
    ) -> None:
        """
        Args:
            num_envs: B.
            shape: (H, W) cells.
            cell_size_m: cell edge, metres.
            device: where the maps live.
            log_odds_hit: added to a cell hit by a depth point (> 0).
            log_odds_miss: added to a cell a ray passes through (< 0).
            clamp: (min, max) log-odds, so that old evidence can be overturned.
            occupied_threshold: log-odds above which a cell is OCCUPIED.
            free_threshold: log-odds below which a cell is FREE (in between: UNKNOWN).
        """
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"shape must be (H, W) with positive sizes, got {shape}")
        if 2 * num_envs * (shape[0] + 2) * (shape[1] + 2) >= 2**31 - 1:
            raise ValueError("num_envs * H * W is too large for int32 cell keys")
        if not (log_odds_hit > 0 > log_odds_miss):
            raise ValueError("need log_odds_hit > 0 > log_odds_miss")
        if not (clamp[0] < free_threshold <= 0 <= occupied_threshold < clamp[1]):
            raise ValueError("need clamp[0] < free_threshold <= 0 <= occupied_threshold < clamp[1]")
        self.num_envs = num_envs
        self.shape = (int(shape[0]), int(shape[1]))
        self.cell_size_m = float(cell_size_m)
        self.device = torch.device(device)
        self.log_odds_hit = float(log_odds_hit)
        self.log_odds_miss = float(log_odds_miss)
        self.clamp = (float(clamp[0]), float(clamp[1]))
        self.occupied_threshold = float(occupied_threshold)
        self.free_threshold = float(free_threshold)
        self.log_odds = torch.zeros(num_envs, *self.shape, dtype=torch.float32, device=self.device)
        """(B, H, W) float32 log-odds of occupancy; 0 = never observed."""
        self.origin_xy = torch.zeros(num_envs, 2, dtype=torch.float32, device=self.device)
        """(B, 2) float32 world xy of the corner of cell (0, 0), metres."""
        self._padded = PaddedGrid(num_envs, *self.shape, self.device)
        self._depth_planes = DepthWorkPlanes()  # integrate_depth's work planes (kept on CPU)

    # ------------------------------------------------------------------ coordinates
    def world_to_cell(self, xy: torch.Tensor) -> torch.Tensor:
        """Cells (B, N, 2) long containing world points ``xy`` (B, N, 2) metres; not clipped."""
        if xy.dim() != 3 or xy.shape[0] != self.num_envs or xy.shape[2] != 2:
            raise ValueError(f"xy must be ({self.num_envs}, N, 2), got {tuple(xy.shape)}")
        return torch.floor((xy - self.origin_xy[:, None]) / self.cell_size_m).long()

    def cell_to_world(self, cells: torch.Tensor) -> torch.Tensor:
        """World xy (B, N, 2) float32 of the centres of ``cells`` (B, N, 2) long."""
        if cells.dim() != 3 or cells.shape[0] != self.num_envs or cells.shape[2] != 2:
            raise ValueError(f"cells must be ({self.num_envs}, N, 2), got {tuple(cells.shape)}")
        return self.origin_xy[:, None] + (cells.to(torch.float32) + 0.5) * self.cell_size_m

    # ------------------------------------------------------------------ life cycle
    def reset(self, env_idx: torch.Tensor, origin_xy: Optional[torch.Tensor] = None) -> None:
        """Forget the maps of envs ``env_idx`` ((n,) long) and optionally move their origins ((n, 2))."""
        env_idx = env_idx.to(self.device).long()
        self.log_odds[env_idx] = 0.0
        if origin_xy is not None:
            if origin_xy.shape != (env_idx.shape[0], 2):
                raise ValueError(f"origin_xy must be ({env_idx.shape[0]}, 2), got {tuple(origin_xy.shape)}")
            self.origin_xy[env_idx] = origin_xy.to(self.origin_xy)

    def state(self) -> torch.Tensor:
        """(B, H, W) uint8 map codes UNKNOWN / FREE / OCCUPIED from the log-odds thresholds."""
        # Two comparisons and an add instead of masked writes (10x cheaper on CPU): UNKNOWN is 0 and the
        # masks are disjoint (free_threshold <= 0 <= occupied_threshold).
        # The comparisons are written straight to uint8 (masks.py: to bool, then cast, costs about twice as much).
        free = torch.lt(self.log_odds, self.free_threshold, out=torch.empty_like(self.log_odds, dtype=torch.uint8))
        occupied = torch.gt(self.log_odds, self.occupied_threshold, out=torch.empty_like(free))
        return free.mul_(FREE).add_(occupied.mul_(OCCUPIED))

    # ------------------------------------------------------------------ update
    def integrate(
        self,
        points: torch.Tensor,
        valid: torch.Tensor,
        sensor_xy: torch.Tensor,
        flight_height_m: Union[float, torch.Tensor],
        band_m: float = DEFAULT_BAND_M,
        env_mask: Optional[torch.Tensor] = None,
        carve_free_from_out_of_band: bool = True,
        carve_band_m: float = DEFAULT_CARVE_BAND_M,
    ) -> torch.Tensor:
        """Fuse one keyframe of depth points into the maps (update rule: module doc).

        Args:
            points: (B, N, 3) float world points, metres (e.g. from ``depth_to_points``).
            valid: (B, N) bool, which points are real returns.
            sensor_xy: (B, 2) float world xy the rays start from (the cameras' common centre).
            flight_height_m: float or (B,) tensor, height of the band's centre, metres.
            band_m: half height of the obstacle band, metres.
            env_mask: (B,) bool, update only these envs (default: all).
            carve_free_from_out_of_band: let points below/above the band carve free space.
            carve_band_m: such a ray carves only while it stays within this height of the band's
                centre (the sensor's height): farther on it passes above or below what stands there.

        Returns:
            (B, H, W) bool, the cells hit by an in-band point this call (all False for masked envs).
        """
        # One function on purpose (about 60 lines of code under the docstring): it is the readable reference of
        # the update rule, the whole way from points to endpoint marks, that mapping_depth.py must equal.
        B = self.num_envs
        if points.dim() != 3 or points.shape[0] != B or points.shape[2] != 3:
            raise ValueError(f"points must be ({B}, N, 3), got {tuple(points.shape)}")
        if valid.shape != points.shape[:2] or valid.dtype != torch.bool:
            raise ValueError(f"valid must be a {tuple(points.shape[:2])} bool tensor")
        H, W = self.shape
        active_env, height, sensor_units, sensor_cell = self._check_update(sensor_xy, flight_height_m, env_mask)
        points = points.to(self.device, torch.float32)

        # Work on a grid padded by one cell: points beyond the grid clamp onto the padding ring, so
        # every key is valid without a per-point inside test, and the ring flags them.
        padded = self._padded
        active = valid.to(self.device) & active_env[:, None]
        # One coordinate plane at a time: ops on (B, N) with scalar bounds take the fast paths.
        # torch.where / masked_fill on CPU are ~15x slower per element than plain arithmetic, so the
        # per-point selections below are written as products with 0/1 float masks (exact: the keys are
        # integers far below 2^24 and every product is by 0 or 1).
        x, y, z = points.unbind(-1)  # contiguous planes for depth_to_points' planar layout
        dz = (z - height[:, None]).abs()
        in_band = dz <= band_m
        out_of_band = (~in_band).to(torch.float32)
        if carve_free_from_out_of_band:
            # A ray to a floor or ceiling point proves free space only while it is near flight height;
            # past that it flies over (or under) a low (or hanging) obstacle. Pull its endpoint back
            # to where it leaves the carving band (the sensor sits at the band's centre). In-band points
            # get dz 0 here, hence a factor of 1.
            shrink = (carve_band_m / (dz * out_of_band).clamp_min(1e-6)).clamp_max(1.0)
            sensor = sensor_xy.to(self.device, torch.float32)
            x = torch.addcmul(sensor[:, 0:1], x - sensor[:, 0:1], shrink)
            y = torch.addcmul(sensor[:, 1:2], y - sensor[:, 1:2], shrink)
        scale = torch.tensor(1.0 / self.cell_size_m, device=self.device)
        i = torch.floor(torch.addcmul(-self.origin_xy[:, 0:1] * scale, x, scale)).clamp_(-1, H)
        j = torch.floor(torch.addcmul(-self.origin_xy[:, 1:2] * scale, y, scale)).clamp_(-1, W)
        # Keys in floating point (exact: padded.key_dtype holds every key) save int64 passes over N.
        key = torch.add(j.to(padded.key_dtype) + padded.env_base_float[:, None], i.to(padded.key_dtype), alpha=W + 2)

        # Endpoints are deduplicated on dense per-cell masks (cheaper than sorting 4x256^2 keys): hits
        # in the first copy of the padded grid, out-of-band endpoints (when carving) in a second one.
        if carve_free_from_out_of_band:
            both = mark_where(torch.add(key, out_of_band, alpha=padded.size), active, 2 * padded.size)
            hit, stop_at = both[: padded.size], both[padded.size :]
        else:
            hit = mark_where(key, active & in_band, padded.size)
            stop_at = torch.zeros_like(hit)

        def beyond_grid() -> tuple[torch.Tensor, torch.Tensor]:
            outside = active & padded.ring[torch.where(active, key, 0).long()] & (in_band | carve_free_from_out_of_band)
            env, index = torch.nonzero(outside, as_tuple=True)
            return env, (points[env, index, :2] - self.origin_xy[env]) / self.cell_size_m

        return self._cast_rays(hit, stop_at, beyond_grid, sensor_units, sensor_cell)

    def integrate_depth(
        self,
        depth_m: torch.Tensor,
        intrinsic: torch.Tensor,
        cam2world_gl: torch.Tensor,
        sensor_xy: torch.Tensor,
        flight_height_m: Union[float, torch.Tensor],
        band_m: float = DEFAULT_BAND_M,
        env_mask: Optional[torch.Tensor] = None,
        carve_free_from_out_of_band: bool = True,
        carve_band_m: float = DEFAULT_CARVE_BAND_M,
        far_m: Optional[float] = None,
        per_pixel: bool = False,
    ) -> torch.Tensor:
        """Fuse depth images straight into the maps; like ``integrate(*depth_to_points(...), ...)``, faster.

        Arguments as for :meth:`integrate`, with the depth images, intrinsics, poses and ``far_m`` of
        :func:`gleam_ms.ops.depth.depth_to_points`. Hits, and the rays to them, are exactly those of
        :meth:`integrate` (same floating-point operations, on the in-band pixels only). Clearing rays
        differ (module doc, "Clearing rays from depth images"): per image column only the out-of-band
        return whose pulled-back ray reaches farthest is a candidate, instead of every such return.
        ``per_pixel=True`` back-projects every in-band pixel instead of the first of each run of equal depth down
        a level camera's column; the maps are the same (it is the oracle of that reduction).

        Cost: about ten passes over the (B, C, H, W) images, into work planes kept between calls, then
        a few dozen ops on the few thousand chosen pixels (gathered from per-camera, per-column and
        per-row tables, both map axes at once).

        Returns:
            (B, H, W) bool, the cells hit by an in-band point this call (all False for masked envs).
        """
        B, padded = self.num_envs, self._padded
        if depth_m.shape[0] != B:
            raise ValueError(f"depth_m must hold {B} envs, got {depth_m.shape[0]}")
        active_env, height, sensor_units, sensor_cell = self._check_update(sensor_xy, flight_height_m, env_mask)
        endpoints = depth_endpoints(self, self._depth_planes, depth_m, intrinsic, cam2world_gl, sensor_xy, height,
                                    band_m, None if env_mask is None else active_env,
                                    carve_band_m if carve_free_from_out_of_band else None, far_m, per_pixel)

        # Hit marks in the first copy of the padded grid, clearing endpoints in the second, and the
        # spare mark (-1) last.
        marks = torch.zeros(2 * padded.size + 1, dtype=torch.bool, device=self.device)
        marks[torch.cat([e.keys + kind * padded.size for kind, e in enumerate(endpoints)])] = True
        hit, stop_at = marks[: padded.size], marks[padded.size : 2 * padded.size]

        def beyond_grid() -> tuple[torch.Tensor, torch.Tensor]:
            env = torch.cat([e.env for e in endpoints])
            outside = padded.ring_and_spare[torch.cat([e.keys for e in endpoints])]
            world = torch.cat([e.world_xy for e in endpoints])
            env = env[outside]
            return env, (world[outside] - self.origin_xy[env]) / self.cell_size_m

        return self._cast_rays(hit, stop_at, beyond_grid, sensor_units, sensor_cell)

    def _check_update(
        self, sensor_xy: torch.Tensor, flight_height_m: Union[float, torch.Tensor], env_mask: Optional[torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Checks shared by the update methods: (active env (B,) bool, band centre (B,), sensor in cell
        units (B, 2) float, sensor cell (B, 2) long)."""
        B, (H, W) = self.num_envs, self.shape
        if sensor_xy.shape != (B, 2):
            raise ValueError(f"sensor_xy must be ({B}, 2), got {tuple(sensor_xy.shape)}")
        active_env = torch.ones(B, dtype=torch.bool, device=self.device) if env_mask is None else env_mask
        if active_env.shape != (B,) or active_env.dtype != torch.bool:
            raise ValueError(f"env_mask must be a ({B},) bool tensor")
        active_env = active_env.to(self.device)
        height = torch.as_tensor(flight_height_m, dtype=torch.float32, device=self.device).expand(B)
        sensor_units = (sensor_xy.to(self.device, torch.float32) - self.origin_xy) / self.cell_size_m
        sensor_cell = torch.floor(sensor_units).long()
        sensor_outside = (sensor_cell < 0).any(1) | (sensor_cell[:, 0] >= H) | (sensor_cell[:, 1] >= W)
        if bool((sensor_outside & active_env).any()):
            raise ValueError("sensor_xy lies outside the grid for some updated env")
        return active_env, height, sensor_units, sensor_cell

    def _cast_rays(
        self,
        hit: torch.Tensor,
        stop_at: torch.Tensor,
        beyond_grid,
        sensor_units: torch.Tensor,
        sensor_cell: torch.Tensor,
    ) -> torch.Tensor:
        """Second half of an update, from the endpoint marks to the log-odds (update rule: module doc).

        Args:
            hit: (size,) bool padded-grid cells holding an in-band endpoint (ring cells: beyond the grid).
            stop_at: (size,) bool padded cells holding a clearing (out-of-band) endpoint.
            beyond_grid: callable returning (env (n,) long, endpoint (n, 2) float in cell units) of the
                endpoints beyond the grid; called only when some endpoint lies on the ring.
            sensor_units, sensor_cell: (B, 2) sensor position in cell units and its cell.

        Returns:
            (B, H, W) bool, the cells hit this call.
        """
        (H, W), padded = self.shape, self._padded
        beyond = any_true((hit | stop_at) & padded.ring)
        hit &= ~padded.ring
        stop_at &= ~padded.ring

        # Rays to points beyond the grid are pulled back to the border, whose cell they pass.
        pass_at = torch.zeros_like(hit)
        if beyond:
            env, end_units = beyond_grid()
            border = _clip_to_grid(sensor_units[env], end_units, H, W)
            border_i = torch.floor(border[:, 0]).clamp_(0, H - 1).long()
            border_j = torch.floor(border[:, 1]).clamp_(0, W - 1).long()
            pass_at[padded.env_base[env] + border_i * (W + 2) + border_j] = True
            pass_at &= ~hit
        stop_at &= ~(hit | pass_at)

        # One ray per hit cell; the rays that only clear space are thinned (see _clearing_rays).
        ray_keys = [flat_nonzero(hit)]
        ray_passes_end = [torch.zeros_like(ray_keys[0], dtype=torch.bool)]
        clear_keys = torch.cat((flat_nonzero(pass_at), flat_nonzero(stop_at)))
        if clear_keys.numel():
            chosen = clear_keys.index_select(0, flat_nonzero(self._clearing_rays(clear_keys, ray_keys[0], sensor_units,
                                                                                padded)))
            ray_keys.append(chosen)
            ray_passes_end.append(pass_at.index_select(0, chosen))

        miss_keys = self._passed_cell_keys(torch.cat(ray_keys), torch.cat(ray_passes_end), sensor_cell)
        miss = torch.zeros(padded.size + 1, dtype=torch.bool, device=self.device)  # + the spare slot
        miss = miss.index_fill_(0, miss_keys.view(-1), True)[: padded.size] & ~hit

        update = as_float(hit) * self.log_odds_hit + as_float(miss) * self.log_odds_miss
        self.log_odds += padded.interior(update)
        self.log_odds.clamp_(*self.clamp)
        return padded.interior(hit).contiguous()

    def _passed_cell_keys(self, end_keys: torch.Tensor, passes_end: torch.Tensor, sensor_cell: torch.Tensor) -> torch.Tensor:
        """Padded keys (R, K) long of the cells that R rays pass, from their env's sensor cell to the
        padded cells ``end_keys`` (R,): Bresenham steps 0 .. L - 1, and L where ``passes_end`` (R,) bool
        (the ray runs on beyond the grid). Rows are padded with repeats of their last passed cell; a ray
        that passes no cell (a hit in the sensor's own cell) gets the spare key ``size``.

        The cells are :func:`_bresenham_padded`'s, written straight as keys: the start key plus k steps
        along the major axis plus ``floor((2 k m + L) / (2 L))`` along the minor one, in floating point
        (exact: ``PaddedGrid.ray_dtype`` holds every numerator and key), which saves the integer
        division, the row and column planes and the per-cell "passed" mask.
        """
        padded = self._padded
        env, i, j = padded.split(end_keys)
        start = sensor_cell.index_select(0, env)
        delta = torch.stack((i, j), dim=1) - start
        magnitude = delta.abs()
        minor_length, length = torch.aminmax(magnitude, dim=1)
        last = length - 1 + passes_end
        sign = torch.sign(delta)
        row_step, col_step = sign[:, 0] * (padded.W + 2), sign[:, 1]
        row_major = magnitude[:, 0] >= magnitude[:, 1]
        major_step, minor_step = torch.where(row_major, row_step, col_step), torch.where(row_major, col_step, row_step)
        moves = last >= 0
        first = torch.where(moves, padded.env_base.index_select(0, env) + start[:, 0] * (padded.W + 2) + start[:, 1],
                            padded.size)
        dtype = padded.ray_dtype
        last = last.clamp_min(0)
        step = torch.arange(int(last.max()) + 1 if last.numel() else 1, device=self.device, dtype=dtype)
        k = torch.minimum(step[None], last.to(dtype)[:, None])
        minor = torch.addcmul(length.to(dtype)[:, None], k, (2 * minor_length).to(dtype)[:, None])
        minor = minor.div_((2 * length.clamp_min(1)).to(dtype)[:, None]).floor_()
        keys = torch.addcmul(first.to(dtype)[:, None], k, (major_step * moves).to(dtype)[:, None])
        return keys.addcmul_(minor, (minor_step * moves).to(dtype)[:, None]).long()

    def _clearing_rays(
        self, clear_keys: torch.Tensor, hit_keys: torch.Tensor, sensor_units: torch.Tensor, padded: PaddedGrid
    ) -> torch.Tensor:
        """Which clearing endpoints (padded keys) get a ray: (n,) bool.

        Out-of-band endpoints cover whole areas of floor or ceiling. Per (env, azimuth bin around the
        sensor; two bins per cell of circumference at the farthest endpoint, so that the 8-connected
        rays leave no gaps between them) only the farthest gets a ray, and only if it lies beyond every
        hit cell seen in that bin (in a closed room the floor ends at the walls, whose rays clear it).
        """
        B = self.num_envs
        clear_env, azimuth, distance = padded.polar(clear_keys, sensor_units)
        if distance.numel() == 0:
            return torch.zeros(0, dtype=torch.bool, device=self.device)
        bins = max(8, math.ceil(4 * math.pi * float(distance.max())))
        group = clear_env * bins + _azimuth_bin(azimuth, bins)
        reach = torch.zeros(B * bins, device=self.device)
        hit_env, first_bin, bin_count, hit_distance = padded.angular_extent(hit_keys, sensor_units, bins)
        if hit_env.numel():
            # Spread every hit cell's distance over all the bins its square covers.
            # index_select rather than advanced indexing: the same values, a fraction of the per-call cost.
            owner = torch.repeat_interleave(bin_count)
            first_of_owner = (torch.cumsum(bin_count, 0) - bin_count).index_select(0, owner)
            offset = torch.arange(owner.shape[0], device=self.device) - first_of_owner
            covered = hit_env.index_select(0, owner) * bins + (first_bin.index_select(0, owner) + offset) % bins
            reach.scatter_reduce_(0, covered, hit_distance.index_select(0, owner), "amax")
        farthest = reach.clone().scatter_reduce_(0, group, distance, "amax")
        return (distance >= farthest.index_select(0, group)) & (distance > reach.index_select(0, group) + 1.0)


def _azimuth_bin(azimuth: torch.Tensor, bins: int) -> torch.Tensor:
    """Bin 0..bins-1 of azimuths in [-pi, pi]."""
    return ((azimuth + math.pi) * (bins / (2 * math.pi))).long().clamp(0, bins - 1)


def _clip_to_grid(start: torch.Tensor, end: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Segment ends (n, 2) pulled back along the segments from ``start`` (n, 2) onto the grid.

    Positions are in cell units; ``start`` lies inside [0, H) x [0, W); ends already inside are kept.
    The result is inside up to rounding (callers clamp the cell).
    """
    size = torch.tensor([height, width], dtype=end.dtype, device=end.device)
    inside = ((end >= 0) & (end < size)).all(-1)
    delta = end - start
    # Largest t in [0, 1] keeping start + t * delta inside the closed box [0, size - eps] per axis.
    limit = torch.where(delta > 0, size - 1e-3, torch.zeros_like(size))
    t_axis = torch.where(delta != 0, (limit - start) / torch.where(delta != 0, delta, 1.0), torch.ones_like(delta))
    t = t_axis.clamp(0.0, 1.0).amin(-1)
    return torch.where(inside[..., None], end, start + t[..., None] * delta)
