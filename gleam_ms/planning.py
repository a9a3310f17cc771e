"""Grid planning, batched over envs: obstacle inflation, exact geodesic distance fields, shortest paths.

**Graph.** Cells are nodes; 4-connected moves cost 1; 8-connected adds diagonal moves of cost sqrt(2)
that may not cut corners (a diagonal move needs both cells it squeezes between traversable).

**Exact distances by line sweeps.** Along a straight line of cells with unit step cost w, the best
value reachable from behind is ``d'_p = min_{k <= p} (d_k + (p - k) w) = p w + cummin_k (d_k - k w)``,
one cumulative minimum for all lines of a direction at once. Blocked moves split lines into segments;
adding ``segment_id * OFFSET`` (OFFSET larger than any distance) to the subtracted term keeps the
minimum from leaking across a blocked move. Every line family (rows, columns, both diagonals) is swept
forwards and backwards, Gauss-Seidel style, and the rounds repeat until nothing changes. Every update
is the length of a real path and the fixpoint satisfies ``d_v <= d_u + w(u, v)`` on every edge, so
it is exactly Dijkstra's answer (Bellman-Ford optimality conditions). Indoor maps need a handful of
rounds; the number of rounds grows with the number of turns on the longest shortest path.

Distances are accumulated in int64 fixed point (1 cell = 2^26 units) so the offset trick and the
"nothing changed" test are exact; the only rounding is sqrt(2) to 26 bits (< 1e-8 cells per
diagonal step). Limits: grids up to 4096 cells a side, distances below 4 million cells.

Diagonal lines are made contiguous by reading the flat (row-major) grid with stride W + 1 (or W - 1):
``flat.view(n, W + 1).T`` holds, in each row, cells ``c, c + W + 1, c + 2 (W + 1), ...``, which walk a
diagonal and, where they wrap past the right border, jump to a non-neighbour; that jump is simply
marked as a blocked move.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["inflate_obstacles", "geodesic_distance", "shortest_path", "path_length_m"]

_SCALE = 1 << 26
"""Fixed-point units per cell of distance."""
_UNREACHED = 1 << 48
"""Fixed-point "infinity" (4.2 million cells)."""
_SEGMENT_OFFSET = 1 << 49
"""Per-segment offset of the line-sweep trick; must exceed any reachable value."""
_MAX_SIDE = 4096
_STEP_ORTHOGONAL = _SCALE
_STEP_DIAGONAL = round(math.sqrt(2.0) * _SCALE)


def _check_grid(traversable: torch.Tensor, name: str = "traversable") -> None:
    if traversable.dim() != 3 or traversable.dtype != torch.bool:
        raise ValueError(f"{name} must be a (B, H, W) bool tensor, got {tuple(traversable.shape)} {traversable.dtype}")


def _check_cells(cells: torch.Tensor, shape: tuple[int, int, int], name: str) -> None:
    B, H, W = shape
    if cells.shape != (B, 2) or cells.dtype != torch.long:
        raise ValueError(f"{name} must be a ({B}, 2) long tensor of (i, j) cells, got {tuple(cells.shape)} {cells.dtype}")
    if bool(((cells < 0) | (cells >= torch.tensor([H, W], device=cells.device))).any()):
        raise ValueError(f"{name} has cells outside the {H}x{W} grid")


def inflate_obstacles(blocked: torch.Tensor, radius_cells: int) -> torch.Tensor:
    """Dilate ``blocked`` (B, H, W) bool by a disc of ``radius_cells`` (cells with di^2 + dj^2 <= r^2).

    Beyond the map border counts as not blocked. Returns (B, H, W) bool.
    """
    _check_grid(blocked, "blocked")
    if radius_cells < 0:
        raise ValueError(f"radius_cells must be >= 0, got {radius_cells}")
    if radius_cells == 0:
        return blocked.clone()
    offsets = torch.arange(-radius_cells, radius_cells + 1, device=blocked.device)
    disc = (offsets[:, None] ** 2 + offsets[None, :] ** 2 <= radius_cells**2).to(torch.float32)
    hits = F.conv2d(blocked[:, None].to(torch.float32), disc[None, None], padding=radius_cells)
    return hits[:, 0] > 0.5


# ---------------------------------------------------------------------------------------------- sweeps
class _LineFamily:
    """All straight lines of one direction, laid out as contiguous rows of a (B, lines, length) tensor.

    ``stride`` is the flat-index step of one move: 1 (along j), W (along i), W + 1 (diagonal +i +j) or
    W - 1 (diagonal +i -j); ``grid_rows`` says the lines are simply the grid's rows (moves along j, no
    wrap-around). ``move_ok`` (B, H*W) says whether the move from each cell is allowed.
    """

    def __init__(
        self, move_ok: torch.Tensor, stride: int, step_cost: int, grid_rows: bool, shape: tuple[int, int, int]
    ) -> None:
        B, H, W = shape
        self.shape, self.stride, self.grid_rows = shape, stride, grid_rows
        if self.grid_rows:
            self.lines, self.length = H, W
        else:
            self.lines, self.length = stride, -(-(H * W) // stride)
        move_ok = self.to_lines(move_ok, fill=False)
        # move_into[p] = move from p - 1 to p is allowed; a disallowed one starts a new segment.
        move_into = torch.zeros_like(move_ok)
        move_into[..., 1:] = move_ok[..., :-1]
        segment = torch.cumsum(~move_into, dim=-1)
        position = torch.arange(self.length, device=move_ok.device)
        self.offset = position * step_cost + segment * _SEGMENT_OFFSET  # (B, lines, length) int64
        self.offset_flipped = self.offset.flip(-1)

    def to_lines(self, flat: torch.Tensor, fill) -> torch.Tensor:
        """(B, H*W) -> (B, lines, length) contiguous."""
        B, H, W = self.shape
        if self.grid_rows:
            return flat.view(B, H, W)
        padding = self.lines * self.length - H * W
        if padding:
            flat = torch.cat((flat, flat.new_full((B, padding), fill)), dim=1)
        return flat.view(B, self.length, self.lines).transpose(1, 2).contiguous()

    def to_flat(self, lines: torch.Tensor) -> torch.Tensor:
        """(B, lines, length) -> (B, H*W)."""
        B, H, W = self.shape
        if self.grid_rows:
            return lines.reshape(B, H * W)
        return lines.transpose(1, 2).reshape(B, -1)[:, : H * W]

    def sweep(self, distance: torch.Tensor) -> torch.Tensor:
        """Relax ``distance`` (B, H*W) fixed point along every line, forwards then backwards."""
        d = self.to_lines(distance, fill=_UNREACHED)
        forward = torch.cummin(d - self.offset, dim=-1).values + self.offset
        d = torch.minimum(d, forward)
        backward = torch.cummin(d.flip(-1) + self.offset_flipped, dim=-1).values.flip(-1) - self.offset
        d = torch.minimum(d, backward)
        return self.to_flat(d)


def _move_masks(traversable: torch.Tensor, connectivity: int) -> list[tuple[torch.Tensor, int, int, bool]]:
    """(move_ok (B, H*W), flat stride, step cost, lines are grid rows) for each line direction."""
    B, H, W = traversable.shape
    t = traversable
    down = torch.zeros_like(t)  # (i, j) -> (i + 1, j)
    down[:, :-1] = t[:, :-1] & t[:, 1:]
    right = torch.zeros_like(t)  # (i, j) -> (i, j + 1)
    right[:, :, :-1] = t[:, :, :-1] & t[:, :, 1:]
    families = [(right.view(B, -1), 1, _STEP_ORTHOGONAL, True), (down.view(B, -1), W, _STEP_ORTHOGONAL, False)]
    if connectivity == 8:
        # A diagonal move needs all four cells of its 2x2 block (no corner cutting).
        block = torch.zeros_like(t)  # block[i, j]: cells (i..i+1, j..j+1) all traversable
        block[:, :-1, :-1] = down[:, :-1, :-1] & down[:, :-1, 1:]
        down_right = block  # (i, j) -> (i + 1, j + 1)
        down_left = torch.zeros_like(t)  # (i, j) -> (i + 1, j - 1) uses the block starting at (i, j - 1)
        down_left[:, :, 1:] = block[:, :, :-1]
        if W > 1:  # a single column has no diagonal moves
            families.append((down_right.view(B, -1), W + 1, _STEP_DIAGONAL, False))
            families.append((down_left.view(B, -1), W - 1, _STEP_DIAGONAL, False))
    return families


def _geodesic_fixed_point(traversable: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    """Geodesic distance in fixed-point units, (B, H*W) int64, ``_UNREACHED`` where unreachable."""
    B, H, W = traversable.shape
    flat_start = start[:, 0] * W + start[:, 1]
    distance = torch.full((B, H * W), _UNREACHED, dtype=torch.long, device=traversable.device)
    start_ok = traversable.view(B, -1).gather(1, flat_start[:, None])
    distance.scatter_(1, flat_start[:, None], torch.where(start_ok, 0, _UNREACHED))
    families = [_LineFamily(*family, shape=(B, H, W)) for family in _move_masks(traversable, connectivity)]
    while True:
        previous = distance
        for family in families:
            distance = family.sweep(distance)
        if torch.equal(distance, previous):
            return distance


def geodesic_distance(traversable: torch.Tensor, start: torch.Tensor, connectivity: int = 8) -> torch.Tensor:
    """Exact shortest-path distance from ``start`` to every cell (method: module doc).

    Args:
        traversable: (B, H, W) bool, cells the agent may occupy.
        start: (B, 2) long (i, j) start cell per env.
        connectivity: 4 (unit moves) or 8 (plus sqrt(2) diagonals without corner cutting).

    Returns:
        (B, H, W) float32 distance in cells; ``inf`` where unreachable, and everywhere (start included)
        when the start cell itself is not traversable.
    """
    _check_grid(traversable)
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    B, H, W = traversable.shape
    if max(H, W) > _MAX_SIDE:
        raise ValueError(f"grids are limited to {_MAX_SIDE} cells a side, got {H}x{W}")
    _check_cells(start, (B, H, W), "start")
    fixed = _geodesic_fixed_point(traversable, start.to(traversable.device), connectivity)
    return _fixed_to_float(fixed).view(B, H, W).to(torch.float32)


def _fixed_to_float(fixed: torch.Tensor) -> torch.Tensor:
    return torch.where(fixed >= _UNREACHED, math.inf, fixed.to(torch.float64) / _SCALE)
