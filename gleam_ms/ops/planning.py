"""Grid planning, batched over envs: obstacle inflation, exact geodesic distance fields, shortest paths.

**Graph.** Cells are nodes; 4-connected moves cost 1; 8-connected adds diagonal moves of cost sqrt(2)
that may not cut corners (a diagonal move needs both cells it squeezes between traversable).

**Exact distances by line sweeps.** Along a straight line of cells with unit step cost w, the best
value reachable from behind is ``d'_p = min_{k <= p} (d_k + (p - k) w) = p w + cummin_k (d_k - k w)``,
one cumulative minimum for all lines of a direction at once. Blocked moves split lines into segments;
adding ``segment_id * OFFSET`` (OFFSET larger than any distance) to the subtracted term keeps the
minimum from leaking across a blocked move. Every line family (rows, columns, both diagonals) is swept
forwards and backwards, Gauss-Seidel style, until a whole cycle changes nothing. Every update is the
length of a real path and the fixpoint satisfies ``d_v <= d_u + w(u, v)`` on every edge, so it is
exactly Dijkstra's answer (Bellman-Ford optimality conditions). In obstacle-free space one cycle is
exact (the octile metric is the inf-convolution of the four line metrics); with obstacles a cycle is
needed per corner-to-corner leg of the longest shortest path (a 3x3-room house: about 9 cycles).

Distances are accumulated in fixed point: integers (1 cell = 2^k units, k chosen per call so every
intermediate stays below 2^53) held in float64, whose arithmetic on such integers is exact and on CPUs
about three times faster than int64's. So the offset trick and the "nothing changed" test are exact;
the only rounding is sqrt(2) to k bits (k is 27 for a 256x256 indoor map, about 1e-8 cells per
diagonal step). Limit: grids up to 4096 cells a side.

Diagonal lines are made contiguous by reading the flat (row-major) grid with stride W + 1 (or W - 1):
``flat.view(n, W + 1).T`` holds, in each row, cells ``c, c + W + 1, c + 2 (W + 1), ...``, which walk a
diagonal and, where they wrap past the right border, jump to a non-neighbour; that jump is simply
marked as a blocked move.

**Which method.** The sweeps are a few dozen full-grid passes of memory-bound work (each a handful of
kernels, batched over envs), which suits a GPU. On a CPU, SciPy's compiled Dijkstra does far less work
for one map, so ``method="auto"`` runs it for CPU tensors (one compiled call per env) and the sweeps
elsewhere; both are exact. Its graph is laid out directly in CSR form from the move masks (no COO
build, no sort), so SciPy's solve is most of its cost: on a 256x256 house it measured 1.3-1.5x faster
than a textbook COO build + ``csgraph.dijkstra`` (``benchmarks/bench_ops.py``, A/B in one process).

**Bounded search.** The task needs one path per step, and only up to its path limit, so
:func:`bounded_shortest_path` searches only the cells within the limit of the start (a path of length
d stays within Chebyshev distance d): SciPy's Dijkstra with ``limit=`` on a box around the start (first
sized a little above the goal's octile distance, then, only if the goal is connected but was not reached,
the full limit), or the sweeps on the bounding box of the limit disc, in the whole grid's fixed-point
units. The descent then runs on the box of the goal's distance. Where the goal is within the limit
the float32 distance and the path are bit-identical to the whole-field ones: Dijkstra's float64
value of a cell is the minimum of its neighbours' values plus the step, whatever the order or the
numbering, and every cell closer than the goal lies in the box. Whole fields (FBE's frontier
ranking) still come from :func:`geodesic_distance`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["inflate_obstacles", "geodesic_distance", "shortest_path", "paths_stay_within", "bounded_shortest_path",
           "connected", "path_length_m"]

_MAX_SIDE = 4096
_EXACT_LIMIT = 2.0**52
"""float64 holds every integer below 2^53 exactly; one bit of margin."""
_MIN_SCALE_BITS = 20


def _check_grid(traversable: torch.Tensor, name: str = "traversable") -> None:
    if traversable.dim() != 3 or traversable.dtype != torch.bool:
        raise ValueError(f"{name} must be a (B, H, W) bool tensor, got {tuple(traversable.shape)} {traversable.dtype}")


def _check_cells(cells: torch.Tensor, shape: tuple[int, int, int], name: str) -> None:
    B, H, W = shape
    if cells.shape != (B, 2) or cells.dtype != torch.long:
        raise ValueError(f"{name} must be a ({B}, 2) long tensor of (i, j) cells, "
                         f"got {tuple(cells.shape)} {cells.dtype}")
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
    # The disc is a stack of horizontal runs (half-width isqrt(r^2 - di^2) at row offset di): dilate
    # the rows by each half-width (one OR per width), then OR the runs shifted by their row offset.
    # Boolean ORs of shifted views: several times cheaper on CPU than a float convolution.
    r = radius_cells
    B, H, W = blocked.shape
    padded = blocked.new_zeros(B, H + 2 * r, W + 2 * r)
    padded[:, r : r + H, r : r + W] = blocked
    runs = [padded[:, :, r : r + W].clone()]  # runs[h]: dilated along rows by half-width h
    for h in range(1, r + 1):
        runs.append(runs[-1] | padded[:, :, r - h : r - h + W] | padded[:, :, r + h : r + h + W])
    out = blocked.new_zeros(B, H, W)
    for di in range(-r, r + 1):
        out |= runs[math.isqrt(r * r - di * di)][:, r + di : r + di + H]
    return out


# ---------------------------------------------------------------------------------------------- sweeps
def _move_masks(traversable, connectivity: int, zeros_like=torch.zeros_like) -> dict[tuple[int, int], torch.Tensor]:
    """Allowed moves (B, H, W) bool from each cell by offset (di, dj), for the forward half of the moves.

    Keys: (0, 1), (1, 0) and, for 8-connectivity, (1, 1) and (1, -1). The reverse move from the target
    cell is allowed exactly when the forward one is. ``traversable`` may be a NumPy array with
    ``zeros_like=np.zeros_like`` (the host descent of :func:`shortest_path`).
    """
    t = traversable
    down = zeros_like(t)
    down[:, :-1] = t[:, :-1] & t[:, 1:]
    right = zeros_like(t)
    right[:, :, :-1] = t[:, :, :-1] & t[:, :, 1:]
    moves = {(0, 1): right, (1, 0): down}
    if connectivity == 8:
        # A diagonal move needs all four cells of its 2x2 block (no corner cutting).
        block = zeros_like(t)  # block[i, j]: cells (i..i+1, j..j+1) all traversable
        block[:, :-1, :-1] = down[:, :-1, :-1] & down[:, :-1, 1:]
        down_left = zeros_like(t)  # (i, j) -> (i + 1, j - 1) lies in the block at (i, j - 1)
        down_left[:, :, 1:] = block[:, :, :-1]
        moves[(1, 1)] = block
        moves[(1, -1)] = down_left
    return moves


class _LineFamily:
    """All straight lines of one move direction, as contiguous rows of a (B, lines, length) tensor.

    Reading the flat row-major grid with the move's flat stride (1, W, W + 1 or W - 1) as
    ``flat.view(length, lines).T`` gives one line per row; moves along j use the grid's rows directly.
    ``move_ok`` (B, H*W) says whether the move from each cell is allowed (wrap-around jumps are not).
    """

    def __init__(self, move_ok: torch.Tensor, offset: tuple[int, int], shape: tuple[int, int, int]) -> None:
        B, H, W = shape
        self.shape = shape
        self.diagonal = offset[0] != 0 and offset[1] != 0
        self.grid_rows = offset == (0, 1)
        stride = offset[0] * W + offset[1]
        if self.grid_rows:
            self.lines, self.length = H, W
        else:
            self.lines, self.length = stride, -(-(H * W) // stride)
        self.size = self.lines * self.length
        move_ok = torch.cat((move_ok, move_ok.new_zeros(B, self.size - H * W)), dim=1)
        move_ok = self._view(move_ok)
        # move_into[p]: the move from p - 1 to p is allowed; a disallowed one starts a new segment.
        move_into = torch.zeros_like(move_ok)
        move_into[..., 1:] = move_ok[..., :-1]
        self.segment = torch.cumsum(~move_into, dim=-1)  # (B, lines, length) int64, from 1

    def _view(self, flat: torch.Tensor) -> torch.Tensor:
        """(B, >= size) -> (B, lines, length) view (strided unless grid rows)."""
        B = flat.shape[0]
        if self.grid_rows:
            return flat[:, : self.size].view(B, self.lines, self.length)
        return flat[:, : self.size].view(B, self.length, self.lines).transpose(1, 2)

    def prepare(self, step_cost: float, segment_offset: float, dtype: torch.dtype) -> None:
        position = torch.arange(self.length, device=self.segment.device, dtype=dtype)
        self.offset = position * step_cost + self.segment.to(dtype) * segment_offset
        del self.segment

    def sweep(self, distance: torch.Tensor) -> bool:
        """Relax ``distance`` ((B, >= size) fixed point, updated in place) along every line, both ways.

        Forward: ``d_p <- min_k (d_k - off_k) + off_p`` by one cummin (``off`` = position * cost +
        segment * OFFSET: no leak across segments because OFFSET exceeds every value). Backward: the same
        on the flipped lines with ``+ off``, and the forward result plus ``off`` is ``cummin + 2 off``.
        Returns whether anything changed.
        """
        lines = self._view(distance)
        scan = torch.cummin(lines - self.offset, dim=-1).values
        scan.add_(self.offset, alpha=2.0)
        scan = torch.cummin(scan.flip(-1), dim=-1).values.flip(-1)
        scan -= self.offset
        if torch.equal(scan, lines):
            return False
        lines.copy_(scan)
        return True


def _line_families(traversable: torch.Tensor, connectivity: int) -> list[_LineFamily]:
    B, H, W = traversable.shape
    moves = _move_masks(traversable, connectivity)
    if W == 1:  # a single column has no diagonal moves (and a zero anti-diagonal stride)
        moves = {offset: ok for offset, ok in moves.items() if offset[1] == 0}
    return [_LineFamily(ok.view(B, -1), offset, (B, H, W)) for offset, ok in moves.items()]


def _fixed_point_magnitude(traversable: torch.Tensor, families: list[_LineFamily]) -> tuple[float, float, float]:
    """(longest path, segment offset, largest intermediate value), in cells, of the sweeps on ``traversable``."""
    B = traversable.shape[0]
    longest_path_cells = float(traversable.view(B, -1).sum(1).max()) * math.sqrt(2.0) + 1.0
    longest_line = max(f.length for f in families)
    most_segments = max(int(f.segment.max()) for f in families)
    segment_offset_cells = longest_path_cells + longest_line * math.sqrt(2.0) + 2.0
    return longest_path_cells, segment_offset_cells, 2.0 * (most_segments + 1) * segment_offset_cells


def _sweep_magnitude(traversable: torch.Tensor, connectivity: int) -> float:
    """The largest intermediate value (cells) the sweeps would size their fixed point for on ``traversable``."""
    return _fixed_point_magnitude(traversable, _line_families(traversable, connectivity))[2]


def _geodesic_fixed_point(
    traversable: torch.Tensor, start: torch.Tensor, connectivity: int, min_magnitude_cells: float = 0.0
) -> tuple[torch.Tensor, float, float]:
    """Distances in fixed point: ((B, H*W) float64 integers, units per cell, unreached value).

    ``min_magnitude_cells`` sizes the fixed point for at least that magnitude: a crop of a larger grid
    passes the grid's (:func:`_sweep_magnitude`) to get the same units, hence the same distances.
    """
    B, H, W = traversable.shape
    families = _line_families(traversable, connectivity)
    # Size the fixed point so that every intermediate stays an exact float64 integer.
    longest_path_cells, segment_offset_cells, magnitude_cells = _fixed_point_magnitude(traversable, families)
    magnitude_cells = max(magnitude_cells, min_magnitude_cells)
    scale_bits = min(40, math.floor(math.log2(_EXACT_LIMIT / magnitude_cells)))
    if scale_bits < _MIN_SCALE_BITS:
        raise ValueError(f"grid {H}x{W} is too large for exact fixed-point distances")
    scale = float(2**scale_bits)
    unreached = math.ceil(longest_path_cells) * scale
    segment_offset = math.ceil(segment_offset_cells) * scale
    for family in families:
        cost = float(round(math.sqrt(2.0) * scale)) if family.diagonal else scale
        family.prepare(cost, segment_offset, torch.float64)

    padded_size = max(H * W, max(f.size for f in families))
    distance = torch.full((B, padded_size), unreached, dtype=torch.float64, device=traversable.device)
    flat_start = start[:, 0] * W + start[:, 1]
    start_ok = traversable.view(B, -1).gather(1, flat_start[:, None])
    distance.scatter_(1, flat_start[:, None], torch.where(start_ok, 0.0, unreached).to(torch.float64))
    # Gauss-Seidel over the families until a full cycle of sweeps changes nothing.
    quiet, index = 0, 0
    while quiet < len(families):
        quiet = 0 if families[index].sweep(distance) else quiet + 1
        index = (index + 1) % len(families)
    return distance[:, : H * W], scale, unreached


def _on_bounding_box(solve, traversable: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    """Run ``solve(box, local_start, connectivity) -> (B, h, w) float64`` on the bounding box of all
    traversable cells (early in an episode a small part of the map) and paste the result back."""
    B, H, W = traversable.shape
    result = torch.full((B, H, W), math.inf, dtype=torch.float64, device=traversable.device)
    found = _traversable_box(traversable, start)
    if found is None:
        return result
    (i0, i1, j0, j1), box, local_start = found
    result[:, i0:i1, j0:j1] = solve(box, local_start, connectivity)
    return result


def _traversable_box(traversable: torch.Tensor, start: torch.Tensor):
    """The bounding box of all traversable cells: ((i0, i1, j0, j1), box (B, h, w) bool, local start (B, 2)),
    or None when nothing is traversable."""
    rows = torch.nonzero(traversable.any(dim=2).any(dim=0))[:, 0]
    cols = torch.nonzero(traversable.any(dim=1).any(dim=0))[:, 0]
    if rows.numel() == 0:
        return None
    i0, i1, j0, j1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    box = traversable[:, i0:i1, j0:j1]
    # A start outside the box is not traversable, so its env's answer is all inf: clamp the start into
    # the box and clear that env's box so that the clamped start cannot land on a traversable cell.
    low = torch.tensor([i0, j0], device=start.device)
    high = torch.tensor([i1 - 1, j1 - 1], device=start.device)
    inside = ((start >= low) & (start <= high)).all(dim=1)
    local_start = torch.minimum(torch.maximum(start, low), high) - low
    return (i0, i1, j0, j1), box & inside[:, None, None], local_start


def _geodesic_sweeps_box(box: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    fixed, scale, unreached = _geodesic_fixed_point(box, start, connectivity)
    return torch.where(fixed >= unreached, math.inf, fixed / scale).view(box.shape)


def _geodesic_sweeps(traversable: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    """(B, H, W) float64 distances by line sweeps, run on the bounding box of all traversable cells."""
    return _on_bounding_box(_geodesic_sweeps_box, traversable, start, connectivity)


def _forward_edge_table(H: int, W: int, connectivity: int) -> tuple[np.ndarray, np.ndarray]:
    """Target cell (int32) and cost of every cell's forward moves, (H*W*k,) each, k = 2 or 4.

    Moves are ordered by flat offset (+1, +W for 4-connectivity; +1, +W-1, +W, +W+1 for 8), so each
    cell's targets come out sorted. Targets of moves that leave the grid are garbage; the move masks
    drop them. The table of the first H rows depends on W only, so one cached table (rows rounded up
    to 64) serves every height: the bounding box of an episode's map, and the boxes of the bounded
    search, rarely change width between calls.
    """
    targets, costs = _forward_edge_rows(-(-H // 64) * 64, W, connectivity)
    n = H * W * (2 if connectivity == 4 else 4)
    return targets[:n], costs[:n]


@functools.lru_cache(maxsize=8)
def _forward_edge_rows(H: int, W: int, connectivity: int) -> tuple[np.ndarray, np.ndarray]:
    offsets = [1, W] if connectivity == 4 else [1, W - 1, W, W + 1]
    costs = [1.0, 1.0] if connectivity == 4 else [1.0, math.sqrt(2.0), 1.0, math.sqrt(2.0)]
    targets = (np.arange(H * W, dtype=np.int32)[:, None] + np.array(offsets, np.int32)).ravel()
    return targets, np.tile(np.array(costs), H * W)


def _grid_graph(traversable: np.ndarray, connectivity: int):
    """Upper-triangular CSR graph (scipy.sparse) of one (H, W) bool map, one node per cell in raster order.

    Built straight in CSR layout with no COO step and no sort: the allowed forward moves are an
    (H, W, k) bool array whose raster order is already the CSR order (row = source cell, columns
    sorted), so the edge arrays are two boolean selections of a cached table, and the row pointers
    a cumulative sum of per-cell move counts (the k bools of a cell read as one integer and summed by
    a multiply-shift). Blocked cells are isolated nodes; Dijkstra never reaches them.
    """
    from scipy.sparse import csr_matrix

    t = traversable
    H, W = t.shape
    k = 2 if connectivity == 4 else 4
    allowed = np.zeros((H, W, k), bool)
    allowed[:, :-1, 0] = t[:, :-1] & t[:, 1:]  # +1
    down = allowed[:, :, 1] if k == 2 else allowed[:, :, 2]  # +W
    down[:-1] = t[:-1] & t[1:]
    if k == 4:
        allowed[:-1, :-1, 3] = down[:-1, :-1] & down[:-1, 1:]  # +W+1: all four cells of the 2x2 block
        allowed[:-1, 1:, 1] = allowed[:-1, :-1, 3]  # +W-1: the block to the left
    # Sum the k 0/1 bytes of each cell at once: (bytes as one integer) * 0x0101... has their sum in
    # its top byte.
    word, multiplier, shift = (np.uint16, 0x0101, 8) if k == 2 else (np.uint32, 0x01010101, 24)
    counts = (allowed.view(word).ravel() * word(multiplier)) >> word(shift)
    indptr = np.empty(H * W + 1, np.int32)
    indptr[0] = 0
    np.cumsum(counts, out=indptr[1:])
    targets, costs = _forward_edge_table(H, W, connectivity)
    keep = allowed.ravel()
    return csr_matrix((costs[keep], targets[keep], indptr), shape=(H * W, H * W))


def _geodesic_dijkstra(traversable: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    """(B, H, W) float64 distances by SciPy's compiled Dijkstra, one call per env.

    The graph is built directly in CSR form (:func:`_grid_graph`), which costs about a sixth of a
    textbook COO build; SciPy's solve is then most of the time. (One call on a block-diagonal graph of
    the whole batch was measured twice as slow at B = 16: the large graph misses the caches.)
    """
    from scipy.sparse.csgraph import dijkstra

    B, H, W = traversable.shape
    cells = traversable.cpu().numpy()
    start_np = start.cpu().numpy()
    distance = np.full((B, H * W), np.inf)
    for b in np.flatnonzero(cells[np.arange(B), start_np[:, 0], start_np[:, 1]]):  # one compiled call per env
        graph = _grid_graph(cells[b], connectivity)
        distance[b] = dijkstra(graph, directed=False, indices=int(start_np[b, 0] * W + start_np[b, 1]),
                               min_only=True)
    return torch.from_numpy(distance).view(B, H, W).to(traversable.device)


GEODESIC_METHODS = ("auto", "sweep", "dijkstra")


def _geodesic_float64(traversable: torch.Tensor, start: torch.Tensor, connectivity: int, method: str) -> torch.Tensor:
    """(B, H, W) float64 distances in cells, inf where unreachable (inputs already checked)."""
    if method not in GEODESIC_METHODS:
        raise ValueError(f"method must be one of {GEODESIC_METHODS}, got {method!r}")
    if method == "dijkstra" or (method == "auto" and traversable.device.type == "cpu"):
        return _on_bounding_box(_geodesic_dijkstra, traversable, start, connectivity)
    return _geodesic_sweeps(traversable, start, connectivity)


def _check_connectivity(connectivity: int) -> None:
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")


def geodesic_distance(
    traversable: torch.Tensor, start: torch.Tensor, connectivity: int = 8, method: str = "auto"
) -> torch.Tensor:
    """Exact shortest-path distance from ``start`` to every cell (graph and methods: module doc).

    Args:
        traversable: (B, H, W) bool, cells the agent may occupy.
        start: (B, 2) long (i, j) start cell per env.
        connectivity: 4 (unit moves) or 8 (plus sqrt(2) diagonals without corner cutting).
        method: "sweep" (batched torch line sweeps, any device), "dijkstra" (SciPy on the CPU, one
            compiled call per env) or "auto" (Dijkstra for CPU tensors, sweeps otherwise). Both are exact
            (they agree to 1e-5).

    Returns:
        (B, H, W) float32 distance in cells, on ``traversable``'s device; ``inf`` where unreachable, and
        everywhere (start included) when the start cell itself is not traversable.
    """
    _check_grid(traversable)
    _check_connectivity(connectivity)
    B, H, W = traversable.shape
    if max(H, W) > _MAX_SIDE:
        raise ValueError(f"grids are limited to {_MAX_SIDE} cells a side, got {H}x{W}")
    _check_cells(start, (B, H, W), "start")
    return _geodesic_float64(traversable, start.to(traversable.device), connectivity, method).to(torch.float32)


# ---------------------------------------------------------------------------------------------- paths
def _neighbour_moves(traversable, connectivity: int,
                     zeros_like=torch.zeros_like) -> list[tuple[int, int, float, torch.Tensor]]:
    """(di, dj, cost, allowed (B, H, W) bool) for every move from a cell to its neighbour (i+di, j+dj), in a fixed
    order (``zeros_like``: as for :func:`_move_masks`)."""
    result = []
    for (di, dj), forward in _move_masks(traversable, connectivity, zeros_like).items():
        cost = math.sqrt(2.0) if di and dj else 1.0
        result.append((di, dj, cost, forward))
        # The reverse move (-di, -dj) from cell c is the forward move of cell c - (di, dj).
        backward = zeros_like(forward)
        src_i = slice(max(di, 0), forward.shape[1] + min(di, 0))
        dst_i = slice(max(-di, 0), forward.shape[1] + min(-di, 0))
        src_j = slice(max(dj, 0), forward.shape[2] + min(dj, 0))
        dst_j = slice(max(-dj, 0), forward.shape[2] + min(-dj, 0))
        backward[:, src_i, src_j] = forward[:, dst_i, dst_j]
        result.append((-di, -dj, cost, backward))
    return result


def shortest_path(
    traversable: torch.Tensor,
    start: torch.Tensor,
    goal: torch.Tensor,
    connectivity: int = 8,
    distance: torch.Tensor | None = None,
    method: str = "auto",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One shortest path per env from ``start`` to ``goal``, by descending the distance field.

    Every cell's predecessor is the neighbour minimising ``distance[n] + cost(n -> cell)`` (ties: the
    first in a fixed neighbour order); all envs then walk back from their goal together.

    Args:
        traversable: (B, H, W) bool.
        start, goal: (B, 2) long (i, j) cells.
        connectivity: 4 or 8 (see module doc).
        distance: optional (B, H, W) geodesic distance from ``start`` (as returned by
            :func:`geodesic_distance`), to avoid computing it again.
        method: how to compute the distance when it is not given (see :func:`geodesic_distance`).

    Returns:
        paths: (B, Lmax, 2) long cells from start to goal, padded with -1.
        lengths: (B,) long number of cells on each path (1 when start == goal, 0 when unreachable).
        cost: (B,) float32 sum of step costs in cells (equals the geodesic distance), inf if unreachable.
    """
    _check_grid(traversable)
    _check_connectivity(connectivity)
    B, H, W = traversable.shape
    device = traversable.device
    _check_cells(start, (B, H, W), "start")
    _check_cells(goal, (B, H, W), "goal")
    start, goal = start.to(device), goal.to(device)
    if distance is None:
        field = _geodesic_float64(traversable, start, connectivity, method)
    else:
        if distance.shape != (B, H, W):
            raise ValueError(f"distance must be ({B}, {H}, {W}), got {tuple(distance.shape)}")
        field = distance.to(device, torch.float64)

    parent = _descent_parents(field, traversable, connectivity)
    flat_start = start[:, 0] * W + start[:, 1]
    flat_goal = goal[:, 0] * W + goal[:, 1]
    parent.scatter_(1, flat_start[:, None], flat_start[:, None])  # the walk stops at the start

    goal_distance = field.view(B, -1).gather(1, flat_goal[:, None])[:, 0]
    reachable = torch.isfinite(goal_distance) & traversable.view(B, -1).gather(1, flat_goal[:, None])[:, 0]
    # Every step costs >= 1, so a path has at most floor(distance) + 1 cells.
    max_cells = int(goal_distance[reachable].max().floor()) + 2 if bool(reachable.any()) else 1
    walk = _walk_back(parent, torch.where(reachable, flat_goal, flat_start), max_cells)
    arrived = walk[:, -1] == flat_start
    if bool((reachable & ~arrived).any()):
        raise ValueError("distance is not a distance field from start over traversable")

    lengths = torch.where(reachable, (walk != flat_start[:, None]).sum(1) + 1, 0)
    position = torch.arange(max_cells, device=device)
    from_start = (lengths[:, None] - 1 - position).clamp_min(0)  # reverse: start first
    ordered = walk.gather(1, from_start)
    valid = position < lengths[:, None]
    paths = torch.stack((ordered // W, ordered % W), dim=-1)
    paths = torch.where(valid[..., None], paths, -1)
    paths = paths[:, : max(int(lengths.max()), 1)] if B > 0 else paths
    cost = path_length_m(paths, lengths, 1.0)
    cost = torch.where(reachable, cost, math.inf)
    return paths, lengths, cost


def paths_stay_within(traversable: torch.Tensor, start: torch.Tensor, allowed: torch.Tensor,
                      distance: torch.Tensor, connectivity: int = 8) -> torch.Tensor:
    """(B, H, W) bool: the cells whose :func:`shortest_path` from ``start`` (the same descent of ``distance``, the
    same tie rule) runs through ``allowed`` (B, H, W) bool cells only; the start cell itself need not be allowed.
    Unreachable cells are False.

    One descent gives every cell its predecessor, so all paths form one tree rooted at the start. Pointer
    doubling then ANDs ``allowed`` along every root path at once: after k rounds each cell holds the AND over
    itself and its next 2^k - 1 ancestors, and the start is a fixed point, so log2 of the longest path suffices.
    """
    _check_grid(traversable)
    _check_grid(allowed, "allowed")
    _check_connectivity(connectivity)
    B, H, W = traversable.shape
    _check_cells(start, (B, H, W), "start")
    field = distance.to(traversable.device, torch.float64)
    reachable = (torch.isfinite(field) & traversable).view(B, -1)
    flat_start = (start[:, 0] * W + start[:, 1]).to(traversable.device)[:, None]
    parent = _descent_parents(field, traversable, connectivity).to(traversable.device)
    itself = torch.arange(H * W, device=traversable.device).expand(B, -1)
    parent = torch.where(reachable, parent, itself)  # an unreachable cell's "predecessor" may lie off the grid
    parent.scatter_(1, flat_start, flat_start)
    within = allowed.reshape(B, -1) & reachable
    within.scatter_(1, flat_start, reachable.gather(1, flat_start))
    longest = float(field.view(B, -1)[reachable].max()) if bool(reachable.any()) else 0.0
    span = 1
    while span <= longest + 1:  # a path of distance d has at most floor(d) + 1 cells
        within = within & within.gather(1, parent)
        parent = parent.gather(1, parent)
        span *= 2
    return within.view(B, H, W)


def _descent_parents(field: torch.Tensor, traversable: torch.Tensor, connectivity: int) -> torch.Tensor:
    """(B, H * W) long: every cell's best predecessor on the distance ``field`` (B, H, W) float64, as a flat cell.

    A running minimum of ``field[n] + cost(n -> cell)`` over the moves in a fixed order, replaced only on a strictly
    smaller value: the first minimum wins, as an argmin would (a stacked argmin over the move axis is about ten
    times slower on CPU). On CPU the same float64 operations run on NumPy arrays (one microsecond an operation
    against several for a tensor op on these small crops; ``tests/test_ops_planning.py`` compares the two).
    """
    if field.device.type == "cpu":
        return torch.from_numpy(_descent_parents_numpy(field.numpy(), traversable.numpy(), connectivity))
    return _descent_parents_torch(field, traversable, connectivity)


def _descent_parents_torch(field: torch.Tensor, traversable: torch.Tensor, connectivity: int) -> torch.Tensor:
    """:func:`_descent_parents` as tensor ops (any device)."""
    B, H, W = field.shape
    padded = F.pad(field, (1, 1, 1, 1), value=math.inf)
    best_value, best_step = None, None
    for di, dj, cost, allowed in _neighbour_moves(traversable, connectivity):
        neighbour = padded[:, 1 + di : 1 + di + H, 1 + dj : 1 + dj + W]
        candidate = torch.where(allowed, neighbour + cost, math.inf)
        if best_value is None:
            best_value = candidate
            best_step = torch.full((B, H, W), di * W + dj, dtype=torch.long, device=field.device)
            continue
        better = candidate < best_value
        best_value = torch.minimum(best_value, candidate)
        best_step.masked_fill_(better, di * W + dj)
    flat_index = torch.arange(H * W, device=field.device).view(1, H, W)
    return (flat_index + best_step).view(B, H * W)


def _descent_parents_numpy(field: np.ndarray, traversable: np.ndarray, connectivity: int) -> np.ndarray:
    """:func:`_descent_parents` on NumPy arrays: the same moves, order, float64 sums and tie rule."""
    B, H, W = field.shape
    padded = np.full((B, H + 2, W + 2), np.inf)  # not np.pad, which costs more than the whole descent here
    padded[:, 1:-1, 1:-1] = field
    best_value, best_step = None, None
    for di, dj, cost, allowed in _neighbour_moves(traversable, connectivity, np.zeros_like):
        neighbour = padded[:, 1 + di : 1 + di + H, 1 + dj : 1 + dj + W]
        candidate = np.where(allowed, neighbour + cost, np.inf)
        if best_value is None:
            best_value = candidate
            best_step = np.full((B, H, W), di * W + dj, dtype=np.int64)
            continue
        best_step[candidate < best_value] = di * W + dj
        np.minimum(best_value, candidate, out=best_value)
    return (np.arange(H * W).reshape(1, H, W) + best_step).reshape(B, H * W)


def _walk_back(parent: torch.Tensor, first: torch.Tensor, cells: int) -> torch.Tensor:
    """(B, cells) long: from the flat cells ``first`` (B,), ``cells`` steps along ``parent`` (B, H * W) long.

    On CPU a host loop over NumPy arrays (a path step costs a fraction of a microsecond there, against one gather
    launch per step on tensors); elsewhere one batched gather per step. The same cells either way.
    """
    if parent.device.type == "cpu":
        parent_np, cell_np = parent.numpy(), first.numpy()
        walk = np.empty((parent_np.shape[0], cells), dtype=np.int64)
        for env, (row, cell) in enumerate(zip(parent_np, cell_np.tolist())):
            for step in range(cells):
                walk[env, step] = cell
                cell = row[cell]
        return torch.from_numpy(walk)
    walk = torch.empty(parent.shape[0], cells, dtype=torch.long, device=parent.device)
    current = first
    for step in range(cells):
        walk[:, step] = current
        current = parent.gather(1, current[:, None])[:, 0]
    return walk


# ----------------------------------------------------------------------------------------- bounded paths
def _search_limit(max_cost: float) -> float:
    """float64 search radius keeping every distance whose float32 value is <= float32(``max_cost``).

    Callers compare float32 distances with the limit (as :func:`geodesic_distance` returns them), so a
    distance a hair above ``max_cost`` in float64 may still round onto it; the margin keeps those.
    """
    return float(np.float32(max_cost)) * (1.0 + 2.0**-20)


def _box_around(cells: np.ndarray, radius: int, H: int, W: int) -> tuple[int, int, int, int]:
    """(i0, i1, j0, j1): the grid part within Chebyshev ``radius`` of any of ``cells`` (K, 2)."""
    low, high = cells.min(axis=0) - radius, cells.max(axis=0) + radius + 1
    return max(int(low[0]), 0), min(int(high[0]), H), max(int(low[1]), 0), min(int(high[1]), W)


def _square_around(cell: np.ndarray, radius: int, H: int, W: int) -> tuple[int, int, int, int]:
    """A box of side min(2 radius + 1, grid side) holding every cell within Chebyshev ``radius`` of
    ``cell``: shifted inside the grid rather than clipped, so its shape (and the cached edge table of
    :func:`_grid_graph`) does not change as the agent moves near a border."""
    side_i, side_j = min(2 * radius + 1, H), min(2 * radius + 1, W)
    i0 = min(max(int(cell[0]) - radius, 0), H - side_i)
    j0 = min(max(int(cell[1]) - radius, 0), W - side_j)
    return i0, i0 + side_i, j0, j0 + side_j


def _limited_dijkstra(cells: np.ndarray, start: np.ndarray, goal: np.ndarray, limit: float, connectivity: int):
    """Distances from ``start`` up to ``limit`` on one (H, W) bool map.

    Returns ((i0, i1, j0, j1), (h, w) float64 distances on that box, whether start and goal are
    connected at all).

    SciPy's Dijkstra cannot stop at a goal, so it runs on the box that holds every cell within the
    search radius (a path of length d stays within Chebyshev distance d), with ``limit=`` ending the
    search there: first with a radius a little above the octile distance to the goal (most goals need
    no long detour), then, if the goal was not reached, with the full ``limit``. Distances up to the
    radius are final, so both give the full-field values there.
    """
    from scipy.sparse.csgraph import dijkstra

    H, W = cells.shape
    di, dj = np.abs(goal - start)
    octile = max(di, dj) + (math.sqrt(2.0) - 1.0) * min(di, dj)
    first = min(limit, 16.0 * math.ceil((1.5 * octile + 8.0) / 16.0))  # steps of 16: few box shapes
    for radius in (first, limit) if first < limit else (limit,):
        if radius > first and not _connected_cells(cells, start, goal):
            return box, distance, False  # unreachable at any length: the longer search cannot find it
        box = _square_around(start, math.ceil(radius) + 1, H, W)
        i0, i1, j0, j1 = box
        sub = cells[i0:i1, j0:j1]
        local = start - (i0, j0)
        distance = dijkstra(_grid_graph(sub, connectivity), directed=False,
                            indices=int(local[0] * sub.shape[1] + local[1]), limit=radius,
                            min_only=True).reshape(sub.shape)
        gi, gj = goal - (i0, j0)
        if 0 <= gi < sub.shape[0] and 0 <= gj < sub.shape[1] and np.isfinite(distance[gi, gj]):
            return box, distance, True
    # Not within the limit: connected when the first search already proved it (before the second).
    return box, distance, radius > first or _connected_cells(cells, start, goal)


def _limited_fields_dijkstra(traversable: torch.Tensor, start: torch.Tensor, goal: torch.Tensor, limit: float,
                             connectivity: int, box: tuple[int, int, int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, h, w) float64 distances up to ``limit`` on ``box`` by SciPy, one search per env, inf elsewhere,
    and (B,) bool: start and goal connected at all."""
    i0, i1, j0, j1 = box
    B = traversable.shape[0]
    cells = traversable.cpu().numpy()
    start_np, goal_np = start.cpu().numpy(), goal.cpu().numpy()
    field = np.full((B, i1 - i0, j1 - j0), np.inf)
    # A goal that is not traversable is unreachable (unless it is the start): no search.
    searched = cells[np.arange(B), start_np[:, 0], start_np[:, 1]]
    searched &= cells[np.arange(B), goal_np[:, 0], goal_np[:, 1]] | (start_np == goal_np).all(1)
    linked = np.zeros(B, bool)
    for b in np.flatnonzero(searched):
        (a0, a1, c0, c1), distance, linked[b] = _limited_dijkstra(cells[b], start_np[b], goal_np[b], limit,
                                                                  connectivity)
        # The square may reach past the union box where it was shifted inside the grid: clip.
        k0, k1, l0, l1 = max(a0, i0), min(a1, i1), max(c0, j0), min(c1, j1)
        field[b, k0 - i0 : k1 - i0, l0 - j0 : l1 - j0] = distance[k0 - a0 : k1 - a0, l0 - c0 : l1 - c0]
    device = traversable.device
    return torch.from_numpy(field).to(device), torch.from_numpy(linked).to(device)


def _limited_fields_sweeps(traversable: torch.Tensor, start: torch.Tensor, limit: float, connectivity: int,
                           box: tuple[int, int, int, int]) -> torch.Tensor:
    """(B, h, w) float64 distances on ``box`` by the line sweeps, in the units of the full-grid sweeps."""
    B = traversable.shape[0]
    i0, i1, j0, j1 = box
    field = torch.full((B, i1 - i0, j1 - j0), math.inf, dtype=torch.float64, device=traversable.device)
    found = _traversable_box(traversable, start)
    if found is None:
        return field
    (t0, t1, u0, u1), whole, _ = found
    # The crop sizes its fixed point as the whole-grid solve would (same units, same distances).
    magnitude = _sweep_magnitude(whole, connectivity)
    a0, a1, c0, c1 = max(i0, t0), min(i1, t1), max(j0, u0), min(j1, u1)
    if a0 >= a1 or c0 >= c1:
        return field
    crop = traversable[:, a0:a1, c0:c1]
    low = torch.tensor([a0, c0], device=start.device)
    high = torch.tensor([a1 - 1, c1 - 1], device=start.device)
    inside = ((start >= low) & (start <= high)).all(dim=1)
    crop = crop & inside[:, None, None]  # a start outside the crop is not traversable: all inf
    local_start = torch.minimum(torch.maximum(start, low), high) - low
    fixed, scale, unreached = _geodesic_fixed_point(crop, local_start, connectivity, magnitude)
    distance = torch.where(fixed >= unreached, math.inf, fixed / scale).view(crop.shape)
    field[:, a0 - i0 : a1 - i0, c0 - j0 : c1 - j0] = distance
    return field


def _within_limit_float32(field: torch.Tensor, limit: float) -> torch.Tensor:
    """``torch.where(field <= limit, field, inf)`` as float32; on CPU by NumPy (torch.where takes 10x longer there)."""
    if field.device.type == "cpu":
        values = field.numpy()
        return torch.from_numpy(np.where(values <= limit, values, np.inf).astype(np.float32))
    return torch.where(field <= limit, field, math.inf).to(torch.float32)


class BoundedPaths(NamedTuple):
    """Result of :func:`bounded_shortest_path` (each field has the batch as its first dimension)."""

    paths: torch.Tensor
    """(B, L, 2) long cells from start to goal, padded with -1; all -1 where the goal is not within."""
    lengths: torch.Tensor
    """(B,) long number of cells on each path (0 where the goal is not within the limit)."""
    cost: torch.Tensor
    """(B,) float32 sum of step costs in cells; inf where the goal is not within the limit."""
    goal_distance: torch.Tensor
    """(B,) float32 geodesic distance to the goal where it is within the limit (bit-identical to
    :func:`geodesic_distance`'s value there); inf elsewhere."""
    farther: torch.Tensor
    """(B,) bool: the goal is reachable but not within the limit (False: within, or unreachable)."""


def bounded_shortest_path(
    traversable: torch.Tensor,
    start: torch.Tensor,
    goal: torch.Tensor,
    max_cost: float,
    connectivity: int = 8,
    method: str = "auto",
) -> BoundedPaths:
    """:func:`shortest_path` for goals within ``max_cost`` of the start, searching no farther than that.

    The search covers only the cells within the path limit (on CPU tensors, SciPy's Dijkstra with
    ``limit=``, first with a radius just above the goal's octile distance; elsewhere the line sweeps on
    the bounding box of the limit disc), so its cost follows the limit, not the map. Where the goal is
    within ``max_cost``, distance, path and cost are those of :func:`geodesic_distance` and
    :func:`shortest_path` on the whole grid (the same float32 field and tie-breaking).

    Args:
        traversable: (B, H, W) bool.
        start, goal: (B, 2) long (i, j) cells.
        max_cost: path-length limit in cells; a goal whose float32 distance exceeds it counts as beyond.
        connectivity: 4 or 8 (see module doc).
        method: "auto", "dijkstra" or "sweep" (as in :func:`geodesic_distance`).

    Returns:
        :class:`BoundedPaths`: paths, lengths and cost as :func:`shortest_path`'s where the goal is
        within the limit, the goal's distance, and which goals beyond the limit are reachable at all
        (a connectivity label, computed only for goals the search did not reach).
    """
    _check_grid(traversable)
    _check_connectivity(connectivity)
    if method not in GEODESIC_METHODS:
        raise ValueError(f"method must be one of {GEODESIC_METHODS}, got {method!r}")
    if not max_cost >= 0:
        raise ValueError(f"max_cost must be a number >= 0, got {max_cost}")
    B, H, W = traversable.shape
    if max(H, W) > _MAX_SIDE:
        raise ValueError(f"grids are limited to {_MAX_SIDE} cells a side, got {H}x{W}")
    device = traversable.device
    _check_cells(start, (B, H, W), "start")
    _check_cells(goal, (B, H, W), "goal")
    start, goal = start.to(device), goal.to(device)
    limit = _search_limit(min(max_cost, 2.0 * H * W))  # no path is longer than sqrt(2) per cell
    box = _box_around(start.cpu().numpy(), math.ceil(limit) + 1, H, W) if B else (0, H, 0, W)
    i0, i1, j0, j1 = box
    if method == "dijkstra" or (method == "auto" and device.type == "cpu"):
        field, linked = _limited_fields_dijkstra(traversable, start, goal, limit, connectivity, box)
    else:
        field, linked = _limited_fields_sweeps(traversable, start, limit, connectivity, box), None
    # float32 as geodesic_distance returns it, so that the descent breaks ties as on the full field.
    field = _within_limit_float32(field, limit)

    low = torch.tensor([i0, j0], device=device)
    local_goal = goal - low
    in_box = ((local_goal >= 0) & (local_goal < torch.tensor([i1 - i0, j1 - j0], device=device))).all(dim=1)
    env = torch.arange(B, device=device)
    local_goal = torch.where(in_box[:, None], local_goal, start - low)
    goal_distance = torch.where(in_box, field[env, local_goal[:, 0], local_goal[:, 1]], math.inf)
    within = torch.isfinite(goal_distance)
    # The descent needs only the cells closer than the goal (and their neighbours): a path of length
    # d stays within Chebyshev distance d of the start.
    reach = torch.where(within, goal_distance, 0.0).floor().long() + 2
    reach_np, start_np = reach.cpu().numpy(), start.cpu().numpy()
    k0 = max(int((start_np[:, 0] - reach_np).min()), i0) if B else i0
    k1 = min(int((start_np[:, 0] + reach_np).max()) + 1, i1) if B else i1
    l0 = max(int((start_np[:, 1] - reach_np).min()), j0) if B else j0
    l1 = min(int((start_np[:, 1] + reach_np).max()) + 1, j1) if B else j1
    field = field[:, k0 - i0 : k1 - i0, l0 - j0 : l1 - j0]
    low = torch.tensor([k0, l0], device=device)
    # Envs whose goal is beyond the limit walk a path from the start to itself; it is masked below.
    local_goal = torch.where(within[:, None], goal, start) - low
    paths, lengths, cost = shortest_path(traversable[:, k0:k1, l0:l1].contiguous(), start - low, local_goal,
                                         connectivity, distance=field)
    valid = within[:, None] & (torch.arange(paths.shape[1], device=device)[None] < lengths[:, None])
    paths = torch.where(valid[..., None], paths + low, -1)
    lengths = torch.where(within, lengths, 0)
    cost = torch.where(within, cost, math.inf)
    if linked is None:  # the sweeps saw only the crop: label the grid where the goal was not reached
        linked = within.clone()
        if bool((~within).any()):
            which = torch.nonzero(~within)[:, 0]
            linked[which] = connected(traversable[which], start[which], goal[which])
    return BoundedPaths(paths, lengths, cost, goal_distance, linked & ~within)


def connected(traversable: torch.Tensor, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(B,) bool: some path joins ``start`` and ``goal`` (B, 2) over ``traversable`` (B, H, W), at any length.

    Both connectivities join the same cells (a diagonal move needs its two side cells, which make a
    4-connected detour), so this labels 4-connected components (SciPy, on the host).
    """
    _check_grid(traversable)
    B, H, W = traversable.shape
    _check_cells(start, (B, H, W), "start")
    _check_cells(goal, (B, H, W), "goal")
    cells = traversable.cpu().numpy()
    start_np, goal_np = start.cpu().numpy(), goal.cpu().numpy()
    result = np.array([_connected_cells(cells[b], start_np[b], goal_np[b]) for b in range(B)], bool)
    return torch.from_numpy(result).to(traversable.device)


def _connected_cells(cells: np.ndarray, start: np.ndarray, goal: np.ndarray) -> bool:
    """Whether ``start`` and ``goal`` (i, j) lie in one 4-connected component of ``cells`` (H, W) bool."""
    from scipy.ndimage import label

    if not (cells[start[0], start[1]] and cells[goal[0], goal[1]]):
        return False
    labels, _ = label(cells)  # default structure: 4-connectivity
    return bool(labels[start[0], start[1]] == labels[goal[0], goal[1]])


def path_length_m(paths: torch.Tensor, lengths: torch.Tensor, cell_size_m: float) -> torch.Tensor:
    """Length in metres of padded cell paths ``paths`` (B, L, 2) with ``lengths`` (B,) cells -> (B,) float32.

    Sums the Euclidean length of every step (1 or sqrt(2) cells for grid moves) times ``cell_size_m``.
    """
    if paths.dim() != 3 or paths.shape[2] != 2 or lengths.shape != paths.shape[:1]:
        raise ValueError(f"paths must be (B, L, 2) with lengths (B,), got {tuple(paths.shape)}, {tuple(lengths.shape)}")
    if paths.shape[1] < 2:
        return torch.zeros(paths.shape[0], dtype=torch.float32, device=paths.device)
    step = (paths[:, 1:] - paths[:, :-1]).to(torch.float64)
    step_length = step.norm(dim=-1)
    real_step = torch.arange(1, paths.shape[1], device=paths.device) < lengths[:, None]
    return ((step_length * real_step).sum(1) * cell_size_m).to(torch.float32)
