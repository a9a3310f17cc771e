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
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["inflate_obstacles", "geodesic_distance", "shortest_path", "path_length_m"]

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
    offsets = torch.arange(-radius_cells, radius_cells + 1, device=blocked.device)
    disc = (offsets[:, None] ** 2 + offsets[None, :] ** 2 <= radius_cells**2).to(torch.float32)
    hits = F.conv2d(blocked[:, None].to(torch.float32), disc[None, None], padding=radius_cells)
    return hits[:, 0] > 0.5


# ---------------------------------------------------------------------------------------------- sweeps
def _move_masks(traversable: torch.Tensor, connectivity: int) -> dict[tuple[int, int], torch.Tensor]:
    """Allowed moves (B, H, W) bool from each cell by offset (di, dj), for the forward half of the moves.

    Keys: (0, 1), (1, 0) and, for 8-connectivity, (1, 1) and (1, -1). The reverse move from the target
    cell is allowed exactly when the forward one is.
    """
    t = traversable
    down = torch.zeros_like(t)
    down[:, :-1] = t[:, :-1] & t[:, 1:]
    right = torch.zeros_like(t)
    right[:, :, :-1] = t[:, :, :-1] & t[:, :, 1:]
    moves = {(0, 1): right, (1, 0): down}
    if connectivity == 8:
        # A diagonal move needs all four cells of its 2x2 block (no corner cutting).
        block = torch.zeros_like(t)  # block[i, j]: cells (i..i+1, j..j+1) all traversable
        block[:, :-1, :-1] = down[:, :-1, :-1] & down[:, :-1, 1:]
        down_left = torch.zeros_like(t)  # (i, j) -> (i + 1, j - 1) lies in the block at (i, j - 1)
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


def _geodesic_fixed_point(
    traversable: torch.Tensor, start: torch.Tensor, connectivity: int
) -> tuple[torch.Tensor, float, float]:
    """Distances in fixed point: ((B, H*W) float64 integers, units per cell, unreached value)."""
    B, H, W = traversable.shape
    shape = (B, H, W)
    moves = _move_masks(traversable, connectivity)
    if W == 1:  # a single column has no diagonal moves (and a zero anti-diagonal stride)
        moves = {offset: ok for offset, ok in moves.items() if offset[1] == 0}
    families = [_LineFamily(ok.view(B, -1), offset, shape) for offset, ok in moves.items()]

    # Size the fixed point so that every intermediate stays an exact float64 integer.
    longest_path_cells = float(traversable.view(B, -1).sum(1).max()) * math.sqrt(2.0) + 1.0
    longest_line = max(f.length for f in families)
    most_segments = max(int(f.segment.max()) for f in families)
    segment_offset_cells = longest_path_cells + longest_line * math.sqrt(2.0) + 2.0
    magnitude_cells = 2.0 * (most_segments + 1) * segment_offset_cells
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
    rows = torch.nonzero(traversable.any(dim=2).any(dim=0))[:, 0]
    cols = torch.nonzero(traversable.any(dim=1).any(dim=0))[:, 0]
    if rows.numel() == 0:
        return result
    i0, i1, j0, j1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    box = traversable[:, i0:i1, j0:j1]
    # A start outside the box is not traversable, so its env's answer is all inf: clamp the start into
    # the box and clear that env's box so that the clamped start cannot land on a traversable cell.
    low = torch.tensor([i0, j0], device=start.device)
    high = torch.tensor([i1 - 1, j1 - 1], device=start.device)
    inside = ((start >= low) & (start <= high)).all(dim=1)
    local_start = torch.minimum(torch.maximum(start, low), high) - low
    box = box & inside[:, None, None]
    result[:, i0:i1, j0:j1] = solve(box, local_start, connectivity)
    return result


def _geodesic_sweeps_box(box: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    fixed, scale, unreached = _geodesic_fixed_point(box, start, connectivity)
    return torch.where(fixed >= unreached, math.inf, fixed / scale).view(box.shape)


def _geodesic_sweeps(traversable: torch.Tensor, start: torch.Tensor, connectivity: int) -> torch.Tensor:
    """(B, H, W) float64 distances by line sweeps, run on the bounding box of all traversable cells."""
    return _on_bounding_box(_geodesic_sweeps_box, traversable, start, connectivity)


@functools.lru_cache(maxsize=8)
def _forward_edge_table(H: int, W: int, connectivity: int) -> tuple[np.ndarray, np.ndarray]:
    """Target cell (int32) and cost of every cell's forward moves, (H*W*k,) each, k = 2 or 4.

    Moves are ordered by flat offset (+1, +W for 4-connectivity; +1, +W-1, +W, +W+1 for 8), so each
    cell's targets come out sorted. Targets of moves that leave the grid are garbage; the move masks
    drop them. Cached: the bounding box of an episode's map rarely changes between calls.
    """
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
def _neighbour_moves(traversable: torch.Tensor, connectivity: int) -> list[tuple[int, int, float, torch.Tensor]]:
    """(di, dj, cost, allowed (B, H, W) bool) for every move from a cell to its neighbour (i+di, j+dj)."""
    result = []
    for (di, dj), forward in _move_masks(traversable, connectivity).items():
        cost = math.sqrt(2.0) if di and dj else 1.0
        result.append((di, dj, cost, forward))
        # The reverse move (-di, -dj) from cell c is the forward move of cell c - (di, dj).
        backward = torch.zeros_like(forward)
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

    # Best predecessor of every cell.
    padded = F.pad(field, (1, 1, 1, 1), value=math.inf)
    candidates, steps = [], []
    for di, dj, cost, allowed in _neighbour_moves(traversable, connectivity):
        neighbour = padded[:, 1 + di : 1 + di + H, 1 + dj : 1 + dj + W]
        candidates.append(torch.where(allowed, neighbour + cost, math.inf))
        steps.append(di * W + dj)
    best = torch.stack(candidates).argmin(dim=0)  # (B, H, W) index into the move list
    flat_index = torch.arange(H * W, device=device).view(1, H, W)
    parent = (flat_index + torch.tensor(steps, device=device)[best]).view(B, H * W)
    flat_start = start[:, 0] * W + start[:, 1]
    flat_goal = goal[:, 0] * W + goal[:, 1]
    parent.scatter_(1, flat_start[:, None], flat_start[:, None])  # the walk stops at the start

    goal_distance = field.view(B, -1).gather(1, flat_goal[:, None])[:, 0]
    reachable = torch.isfinite(goal_distance) & traversable.view(B, -1).gather(1, flat_goal[:, None])[:, 0]
    # Every step costs >= 1, so a path has at most floor(distance) + 1 cells.
    max_cells = int(goal_distance[reachable].max().floor()) + 2 if bool(reachable.any()) else 1
    walk = torch.empty(B, max_cells, dtype=torch.long, device=device)
    current = torch.where(reachable, flat_goal, flat_start)
    for step in range(max_cells):
        walk[:, step] = current
        current = parent.gather(1, current[:, None])[:, 0]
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
