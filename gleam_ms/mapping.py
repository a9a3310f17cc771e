"""The global 2D probabilistic map: batched Bresenham ray casting into a log-odds occupancy grid.

Each env owns an (H, W) grid of log-odds values, indexed [i, j] with i along world +x and j along world
+y; cell (i, j) covers ``origin_xy + [i, i+1) * cell_size_m`` x ``origin_xy + [j, j+1) * cell_size_m``.

**Height band.** The map describes free space *at flight height*. A depth point is an obstacle hit when
its height lies within ``flight_height_m +- band_m`` (default 0.25 m). The GLEAM reference keeps a
single ~2 cm voxel slab just below 1.5 m with cameras 0.1 m above it, so walls nearer than about 1 m
never reach the slab; a 0.5 m band around a camera at flight height catches every wall the horizontal
rows of the image see, near or far, and is about the size of a drone (anything in it is an obstacle
to fly through). Points below the band (floor, low furniture) or above it (ceiling) are not obstacles,
but their rays prove that the column is free at flight height up to them, so by default
(``carve_free_from_out_of_band=True``) they carve free space along the ray without a hit at their cell.

**Update rule (per integrate call).** Hit endpoint cells are deduplicated per env first (4x256^2 points
collapse to a few thousand cells), then one 2D Bresenham ray is cast from the sensor's cell to each
endpoint cell. Every cell a ray passes (endpoint excluded) gets one ``log_odds_miss`` update per call
however many rays cross it; every hit cell gets one ``log_odds_hit``; hits win over misses in the same
call (a grazing ray must not erase the wall it just saw); values are clamped. Points beyond the grid
are never hits; their rays are clipped at the grid border and still carve what lies inside.

Defaults are OctoMap's sensor model (hit p=0.7 -> +0.85, miss p=0.4 -> -0.4, clamp p in [0.12, 0.97]
-> [-2, 3.5]) with a dead band for "unknown": a cell is occupied above +0.4 and free below -0.2, so one
hit makes an unknown cell occupied, one miss makes it free, a hit followed by three misses turns it
free, and a saturated free cell needs three hits to turn occupied.
"""

from __future__ import annotations

from typing import Optional, Union

import torch

from gleam_ms.constants import FREE, OCCUPIED, UNKNOWN

__all__ = ["bresenham_cells", "OccupancyGrid", "DEFAULT_BAND_M"]

DEFAULT_BAND_M: float = 0.25
"""Half height of the obstacle band around flight height, metres."""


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
    delta = end - start
    direction = torch.sign(delta)
    magnitude = delta.abs()
    major_is_row = magnitude[:, 0] >= magnitude[:, 1]
    major_len = magnitude.max(dim=1).values
    minor_len = magnitude.min(dim=1).values
    counts = major_len + 1
    if max_cells is not None:
        counts = counts.clamp(max=max_cells)

    ray_index = torch.repeat_interleave(torch.arange(start.shape[0], device=start.device), counts)
    first = torch.cumsum(counts, 0) - counts
    k = torch.arange(ray_index.shape[0], device=start.device) - first[ray_index]
    length = major_len[ray_index]
    minor_steps = torch.div(2 * k * minor_len[ray_index] + length, 2 * length.clamp_min(1), rounding_mode="floor")
    row_major = major_is_row[ray_index]
    steps = torch.stack((torch.where(row_major, k, minor_steps), torch.where(row_major, minor_steps, k)), dim=1)
    return ray_index, start[ray_index] + direction[ray_index] * steps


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
        codes = torch.full_like(self.log_odds, UNKNOWN, dtype=torch.uint8)
        codes[self.log_odds < self.free_threshold] = FREE
        codes[self.log_odds > self.occupied_threshold] = OCCUPIED
        return codes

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

        Returns:
            (B, H, W) bool, the cells hit by an in-band point this call (all False for masked envs).
        """
        B, (H, W) = self.num_envs, self.shape
        if points.dim() != 3 or points.shape[0] != B or points.shape[2] != 3:
            raise ValueError(f"points must be ({B}, N, 3), got {tuple(points.shape)}")
        if valid.shape != points.shape[:2] or valid.dtype != torch.bool:
            raise ValueError(f"valid must be a {tuple(points.shape[:2])} bool tensor")
        if sensor_xy.shape != (B, 2):
            raise ValueError(f"sensor_xy must be ({B}, 2), got {tuple(sensor_xy.shape)}")
        active_env = torch.ones(B, dtype=torch.bool, device=self.device) if env_mask is None else env_mask
        if active_env.shape != (B,) or active_env.dtype != torch.bool:
            raise ValueError(f"env_mask must be a ({B},) bool tensor")
        height = torch.as_tensor(flight_height_m, dtype=torch.float32, device=self.device).expand(B)

        points = points.to(self.device, torch.float32)
        sensor_cell = self.world_to_cell(sensor_xy.to(self.device, torch.float32)[:, None])[:, 0]
        sensor_outside = (sensor_cell < 0).any(1) | (sensor_cell[:, 0] >= H) | (sensor_cell[:, 1] >= W)
        if bool((sensor_outside & active_env).any()):
            raise ValueError("sensor_xy lies outside the grid for some updated env")

        active = valid.to(self.device) & active_env[:, None]
        in_band = (points[..., 2] - height[:, None]).abs() <= band_m
        is_hit = active & in_band
        is_carve = active & ~in_band if carve_free_from_out_of_band else torch.zeros_like(active)

        # Endpoints in cell units; those beyond the grid are pulled back along their ray to the border.
        cell_units = (points[..., :2] - self.origin_xy[:, None]) / self.cell_size_m
        sensor_units = (sensor_xy.to(self.device, torch.float32) - self.origin_xy) / self.cell_size_m
        endpoint, clipped = _clip_to_grid(sensor_units[:, None].expand_as(cell_units), cell_units, H, W)
        env_of_point = torch.arange(B, device=self.device)[:, None].expand_as(active)
        key = env_of_point * (H * W) + endpoint[..., 0] * W + endpoint[..., 1]

        # Deduplicate endpoints per kind on dense masks (cheaper than sorting 4x256^2 keys).
        # "through": rays that leave the grid, so their border endpoint is passed, not hit.
        hit = _mark(key[is_hit & ~clipped], B * H * W, self.device)
        through = _mark(key[(is_hit | is_carve) & clipped], B * H * W, self.device) & ~hit
        carve = _mark(key[is_carve & ~clipped], B * H * W, self.device) & ~(hit | through)

        endpoint_keys = torch.cat((hit.nonzero()[:, 0], through.nonzero()[:, 0], carve.nonzero()[:, 0]))
        endpoint_passed = torch.zeros_like(endpoint_keys, dtype=torch.bool)
        n_hit = int(hit.sum())
        endpoint_passed[n_hit : n_hit + int(through.sum())] = True
        ray_env = endpoint_keys // (H * W)
        ray_end = torch.stack(((endpoint_keys % (H * W)) // W, endpoint_keys % W), dim=1)
        ray_index, cells = bresenham_cells(sensor_cell[ray_env], ray_end)
        is_last = torch.ones_like(ray_index, dtype=torch.bool)
        is_last[:-1] = ray_index[1:] != ray_index[:-1]
        passed = ~is_last | endpoint_passed[ray_index]
        miss_keys = ray_env[ray_index[passed]] * (H * W) + cells[passed, 0] * W + cells[passed, 1]
        miss = _mark(miss_keys, B * H * W, self.device) & ~hit

        flat = self.log_odds.view(-1)
        flat += torch.where(hit, self.log_odds_hit, torch.where(miss, self.log_odds_miss, 0.0))
        flat.clamp_(*self.clamp)
        return hit.view(B, H, W)


def _mark(keys: torch.Tensor, size: int, device: torch.device) -> torch.Tensor:
    """(size,) bool mask, True at ``keys`` (duplicates allowed)."""
    mask = torch.zeros(size, dtype=torch.bool, device=device)
    mask[keys] = True
    return mask


def _clip_to_grid(
    start: torch.Tensor, end: torch.Tensor, height: int, width: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Cells of segment ends, pulled back along the segment onto the grid when they lie outside.

    Args:
        start, end: (..., 2) float positions in cell units; ``start`` must be inside [0, H) x [0, W).

    Returns:
        cells: (..., 2) long, inside the grid.
        clipped: (...,) bool, True where ``end`` was outside and got pulled back.
    """
    size = torch.tensor([height, width], dtype=end.dtype, device=end.device)
    inside = ((end >= 0) & (end < size)).all(-1)
    delta = end - start
    # Largest t in [0, 1] keeping start + t * delta inside the closed box [0, size - eps] per axis.
    limit = torch.where(delta > 0, size - 1e-3, torch.zeros_like(size))
    t_axis = torch.where(delta != 0, (limit - start) / torch.where(delta != 0, delta, 1.0), torch.ones_like(delta))
    t = t_axis.clamp(0.0, 1.0).min(-1).values
    pulled = start + t[..., None] * delta
    cells = torch.floor(torch.where(inside[..., None], end, pulled)).long()
    cells = torch.minimum(cells.clamp_min(0), size.long() - 1)
    return cells, ~inside
