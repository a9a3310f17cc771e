"""gleam_ms.ops.planning: distances equal to a heap Dijkstra, valid shortest paths, which paths keep to a set of
cells, disc inflation."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
import torch
from conftest import devices

from gleam_ms.ops.planning import geodesic_distance, inflate_obstacles, path_length_m, paths_stay_within, shortest_path

SQRT2 = math.sqrt(2.0)


def moves(connectivity: int) -> list[tuple[int, int, float]]:
    orthogonal = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0)]
    diagonal = [(1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2)]
    return orthogonal + (diagonal if connectivity == 8 else [])


def move_allowed(trav: np.ndarray, i: int, j: int, di: int, dj: int) -> bool:
    H, W = trav.shape
    a, b = i + di, j + dj
    if not (0 <= a < H and 0 <= b < W and trav[i, j] and trav[a, b]):
        return False
    return not (di and dj) or (trav[a, j] and trav[i, b])  # no corner cutting


def heap_dijkstra(trav: np.ndarray, start: tuple[int, int], connectivity: int) -> np.ndarray:
    dist = np.full(trav.shape, np.inf)
    if not trav[start]:
        return dist
    dist[start] = 0.0
    queue = [(0.0, start)]
    while queue:
        d, (i, j) = heapq.heappop(queue)
        if d > dist[i, j]:
            continue
        for di, dj, cost in moves(connectivity):
            if move_allowed(trav, i, j, di, dj) and d + cost < dist[i + di, j + dj]:
                dist[i + di, j + dj] = d + cost
                heapq.heappush(queue, (d + cost, (i + di, j + dj)))
    return dist


def rooms_map(size: int, seed: int) -> np.ndarray:
    """Rooms with doors and furniture: the realistic case with many turns."""
    rng = np.random.default_rng(seed)
    trav = np.ones((size, size), bool)
    trav[[0, -1], :] = trav[:, [0, -1]] = False
    for c in (size // 3, 2 * size // 3):
        trav[c, :] = trav[:, c] = False
        for lo, hi in ((1, size // 3), (size // 3 + 1, 2 * size // 3), (2 * size // 3 + 1, size - 1)):
            door = rng.integers(lo, hi - 3)
            trav[c, door : door + 3] = True
            door = rng.integers(lo, hi - 3)
            trav[door : door + 3, c] = True
    for _ in range(8):
        i, j = rng.integers(2, size - 6, 2)
        trav[i : i + rng.integers(1, 5), j : j + rng.integers(1, 5)] = False
    return trav


def assert_same_distances(got: torch.Tensor, want: np.ndarray) -> None:
    got = got.cpu().numpy()
    assert np.array_equal(np.isinf(got), np.isinf(want))
    finite = np.isfinite(want)
    np.testing.assert_allclose(got[finite], want[finite], atol=1e-4, rtol=0)


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("method", ["sweep", "dijkstra", "auto"])
def test_geodesic_distance_equals_dijkstra(device, connectivity, method):
    rng = np.random.default_rng(connectivity)
    for trial in range(4):
        H, W = rng.integers(1, 17, 2) if trial else (13, 1)  # include a single column
        B = 3
        trav = rng.random((B, H, W)) > rng.uniform(0.1, 0.45)
        starts = np.stack([rng.integers(0, H, B), rng.integers(0, W, B)], 1)
        trav[0, starts[0, 0], starts[0, 1]] = True
        trav[2, starts[2, 0], starts[2, 1]] = False  # blocked start: inf everywhere
        got = geodesic_distance(torch.tensor(trav, device=device), torch.tensor(starts, device=device),
                                connectivity, method=method)
        assert got.dtype == torch.float32 and got.device.type == device and got.shape == (B, H, W)
        for b in range(B):
            assert_same_distances(got[b], heap_dijkstra(trav[b], tuple(starts[b]), connectivity))


@pytest.mark.parametrize("method", ["sweep", "dijkstra"])
def test_geodesic_distance_on_rooms(method):
    trav = np.stack([rooms_map(48, 0), rooms_map(48, 1)])
    starts = np.array([[5, 5], [40, 30]])
    trav[np.arange(2), starts[:, 0], starts[:, 1]] = True
    got = geodesic_distance(torch.tensor(trav), torch.tensor(starts), 8, method=method)
    for b in range(2):
        assert_same_distances(got[b], heap_dijkstra(trav[b], tuple(starts[b]), 8))


def assert_valid_path(trav, path, length, cost, start, goal, distance, connectivity):
    cells = path[:length].tolist()
    assert cells[0] == list(start) and cells[-1] == list(goal)
    assert torch.all(path[length:] == -1)
    total = 0.0
    for (i, j), (a, b) in zip(cells[:-1], cells[1:]):
        di, dj = a - i, b - j
        assert (di, dj) in [(m[0], m[1]) for m in moves(connectivity)], "steps go to a neighbour"
        assert move_allowed(trav, i, j, di, dj), "traversable, no corner cutting"
        total += SQRT2 if di and dj else 1.0
    assert cost == pytest.approx(total, abs=1e-4) and cost == pytest.approx(distance, abs=1e-4)


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("connectivity", [4, 8])
def test_shortest_paths_are_valid_and_as_long_as_the_distance(device, connectivity):
    trav = np.stack([rooms_map(30, s) for s in range(4)])
    starts = np.array([[3, 3], [25, 25], [15, 4], [7, 7]])
    goals = np.array([[26, 26], [3, 27], [15, 4], [12, 12]])  # env 2: start == goal
    trav[np.arange(4), starts[:, 0], starts[:, 1]] = True
    trav[np.arange(3), goals[:3, 0], goals[:3, 1]] = True
    trav[3, 10:15, 10:15] = False
    trav[3, 12, 12] = True  # env 3: goal walled in, unreachable
    trav[3, 11, 11] = False
    t = torch.tensor(trav, device=device)
    paths, lengths, cost = shortest_path(t, torch.tensor(starts, device=device), torch.tensor(goals, device=device),
                                         connectivity)
    assert paths.dtype == torch.long and lengths.dtype == torch.long and paths.device.type == device
    for b in range(3):
        distance = heap_dijkstra(trav[b], tuple(starts[b]), connectivity)[tuple(goals[b])]
        assert_valid_path(trav[b], paths[b].cpu(), int(lengths[b]), float(cost[b]), starts[b], goals[b], distance,
                          connectivity)
    assert int(lengths[2]) == 1 and float(cost[2]) == 0.0
    assert int(lengths[3]) == 0 and math.isinf(float(cost[3])) and torch.all(paths[3] == -1)
    # A distance field computed once can be passed in.
    field = geodesic_distance(t, torch.tensor(starts, device=device), connectivity)
    again = shortest_path(t, torch.tensor(starts, device=device), torch.tensor(goals, device=device), connectivity,
                          distance=field)
    assert torch.equal(again[1], lengths) and torch.allclose(again[2], cost)
    metres = path_length_m(paths, lengths, 0.1)
    assert torch.allclose(metres[:3], cost[:3] * 0.1, atol=1e-5) and float(metres[3]) == 0.0


@pytest.mark.parametrize("connectivity", [4, 8])
def test_paths_stay_within_says_which_shortest_paths_keep_to_the_allowed_cells(connectivity):
    """Every cell's answer equals walking the path :func:`shortest_path` returns to it, cell by cell."""
    size = 18
    trav = rooms_map(size, 3)
    start = (4, 4)
    trav[start] = True
    rng = np.random.default_rng(1)
    allowed = rng.random((size, size)) > 0.08
    allowed[start] = False  # the start cell need not be allowed
    t, s = torch.tensor(trav)[None], torch.tensor([start])
    field = geodesic_distance(t, s, connectivity)
    got = paths_stay_within(t, s, torch.tensor(allowed)[None], field, connectivity)[0].numpy()
    cells = np.argwhere(np.ones((size, size), bool))
    n = len(cells)
    paths, lengths, _ = shortest_path(t.expand(n, -1, -1), s.expand(n, -1), torch.tensor(cells), connectivity,
                                      distance=field.expand(n, -1, -1))
    for k, (i, j) in enumerate(cells):
        walk = paths[k, : int(lengths[k])].tolist()
        want = bool(walk) and all(allowed[a, b] or (a, b) == start for a, b in walk)
        assert bool(got[i, j]) == want, (i, j, walk)
    closed = trav & ~allowed
    closed[start] = False
    assert got.any() and got[start] and not got[closed].any()  # a path ends at its own cell
    assert not got[~trav].any()


def test_planning_rejects_bad_input():
    trav = torch.ones(2, 5, 5, dtype=torch.bool)
    start = torch.tensor([[0, 0], [4, 4]])
    with pytest.raises(ValueError, match="outside"):
        geodesic_distance(trav, torch.tensor([[0, 0], [5, 0]]))
    with pytest.raises(ValueError):
        geodesic_distance(trav.float(), start)
    with pytest.raises(ValueError):
        geodesic_distance(trav, start.float())
    with pytest.raises(ValueError):
        geodesic_distance(trav, start, connectivity=6)
    with pytest.raises(ValueError):
        geodesic_distance(trav, start, method="astar")
    with pytest.raises(ValueError, match="outside"):
        shortest_path(trav, start, torch.tensor([[0, 0], [0, -1]]))
    with pytest.raises(ValueError):
        shortest_path(trav, start, start, distance=torch.zeros(2, 4, 4))
    with pytest.raises(ValueError):
        inflate_obstacles(trav, -1)


@pytest.mark.parametrize("device", devices())
def test_inflate_obstacles_is_a_disc_dilation(device):
    rng = np.random.default_rng(3)
    blocked = rng.random((2, 15, 17)) < 0.04
    for radius in (0, 1, 2, 3):
        got = inflate_obstacles(torch.tensor(blocked, device=device), radius).cpu().numpy()
        want = np.zeros_like(blocked)
        for b, i, j in zip(*np.nonzero(blocked)):
            for a in range(15):
                for c in range(17):
                    if (a - i) ** 2 + (c - j) ** 2 <= radius**2:
                        want[b, a, c] = True
        assert np.array_equal(got, want)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_host_descent_picks_the_tensor_descents_parents(connectivity):
    """On CPU shortest_path finds every cell's predecessor on NumPy arrays; its parents (ties included: fields of
    whole numbers tie often) are those of the tensor ops that run on other devices."""
    from gleam_ms.ops.planning import _descent_parents_numpy, _descent_parents_torch

    trav = np.stack([rooms_map(24, s) for s in range(3)])
    trav[2] = np.random.default_rng(5).random((24, 24)) < 0.7  # scattered obstacles: many equal detours
    starts = torch.tensor([[3, 3], [20, 20], [12, 12]])
    trav[np.arange(3), starts[:, 0], starts[:, 1]] = True
    t = torch.tensor(trav)
    field = geodesic_distance(t, starts, connectivity).to(torch.float64)
    whole = torch.where(torch.isfinite(field), field.round(), field)  # ties everywhere
    for distance in (field, whole):
        expected = _descent_parents_torch(distance, t, connectivity)
        assert torch.equal(torch.from_numpy(_descent_parents_numpy(distance.numpy(), trav, connectivity)), expected)
