"""gleam_ms.ops.navigation: the bounded planner equals planning on the whole distance field; no trapped agent.

The reference below is the planner as it was before the search was bounded and the trap handled:
the whole geodesic field from the agent (``gleam_ms.ops.planning.geodesic_distance``, itself checked
against a heap Dijkstra in test_ops_planning.py), its descent (``shortest_path``), and traversable
cells that open only the agent's own cell inside the inflation zone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import devices
from test_ops_planning import heap_dijkstra

from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.ops.navigation import (REJECT_TOO_LONG, REJECT_UNREACHABLE, plan_moves, traversable_cells)
from gleam_ms.ops.planning import bounded_shortest_path, connected, geodesic_distance, inflate_obstacles, shortest_path

INFLATE = math.ceil((0.1 + 0.1) / 0.1 - 1e-9)  # the task's drone radius + planning margin at 0.1 m cells


def reference_traversable(state: torch.Tensor, start: torch.Tensor, inflate: int) -> torch.Tensor:
    traversable = (state == FREE) & ~inflate_obstacles(state == OCCUPIED, inflate)
    traversable[torch.arange(state.shape[0]), start[:, 0], start[:, 1]] = True
    return traversable


def reference_plan(state, start, goal, inflate, max_cells, connectivity):
    """(reason, lengths, paths, cost) of planning on the whole distance field (goals inside the map)."""
    traversable = reference_traversable(state, start, inflate)
    field = geodesic_distance(traversable, start, connectivity)
    env = torch.arange(state.shape[0], device=state.device)
    distance = field[env, goal[:, 0], goal[:, 1]]
    reason = torch.zeros_like(goal[:, 0])
    reason = torch.where(state[env, goal[:, 0], goal[:, 1]] == OCCUPIED, 2, reason)
    reason = torch.where((reason == 0) & torch.isinf(distance), 3, reason)
    reason = torch.where((reason == 0) & (distance > max_cells), 4, reason)
    paths, lengths, cost = shortest_path(traversable, start, goal, connectivity, distance=field)
    return reason, lengths, paths, cost, distance


def floor_state(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """(h, w) uint8 map codes: rooms off a corridor, doors 4-8 cells wide, furniture, unknown patches."""
    state = np.full((h, w), FREE, np.uint8)
    state[[0, -1], :] = state[:, [0, -1]] = OCCUPIED
    corridor = int(rng.integers(h // 3, 2 * h // 3))
    state[corridor - 4, :] = state[corridor + 4, :] = OCCUPIED
    for wall in np.cumsum(rng.integers(10, 22, w // 10)):
        if wall >= w - 1:
            break
        state[:, wall] = OCCUPIED
        state[corridor - 3 : corridor + 4, wall] = FREE
        for side in ((1, corridor - 4), (corridor + 5, h - 1)):
            if side[1] - side[0] > 10 and rng.random() < 0.9:
                door = int(rng.integers(side[0] + 1, side[1] - 9))
                state[door : door + int(rng.integers(4, 9)), wall] = FREE
    for c in np.linspace(4, w - 12, max(1, w // 14)).astype(int):  # room doors onto the corridor
        for row in (corridor - 4, corridor + 4):
            if rng.random() < 0.8:
                state[row, c : c + int(rng.integers(4, 8))] = FREE
    for _ in range(h * w // 300):  # furniture
        i, j = rng.integers(2, h - 4), rng.integers(2, w - 4)
        state[i : i + rng.integers(1, 4), j : j + rng.integers(1, 4)] = OCCUPIED
    for _ in range(h * w // 900):  # unseen patches
        i, j = rng.integers(0, h - 6), rng.integers(0, w - 6)
        state[i : i + rng.integers(2, 7), j : j + rng.integers(2, 7)] = UNKNOWN
    return state


def random_case(rng, h, w, batch):
    state = torch.tensor(np.stack([floor_state(h, w, rng) for _ in range(batch)]))
    open_cells = [np.argwhere(reference_traversable(state[b : b + 1], torch.zeros(1, 2, dtype=torch.long),
                                                    INFLATE)[0].numpy()) for b in range(batch)]
    start = torch.tensor(np.stack([cells[rng.integers(len(cells))] for cells in open_cells]))
    goal = torch.tensor(np.stack([cells[rng.integers(len(cells))] if rng.random() < 0.8
                                  else (rng.integers(h), rng.integers(w)) for cells in open_cells]))
    return state, start, goal


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("connectivity", [4, 8])
def test_plans_equal_planning_on_the_whole_field(device, connectivity):
    rng = np.random.default_rng(connectivity)
    counts = np.zeros(5, int)
    for trial in range(16):
        h, w = int(rng.integers(30, 70)), int(rng.integers(40, 160))
        state, start, goal = random_case(rng, h, w, 4)
        state, start, goal = state.to(device), start.to(device), goal.to(device)
        max_cells = float(rng.choice([200.0, 40.0, 25.5, 60.0]))
        # Open space has many equally short paths: the descent's tie-breaking must survive the cropping.
        assert bool(_has_traversable_neighbour_all(state, start))
        want = reference_plan(state, start, goal, INFLATE, max_cells, connectivity)
        plan = plan_moves(state, start, goal, inflate_cells=INFLATE, max_path_cells=max_cells,
                          connectivity=connectivity)
        assert torch.equal(plan.reason, want[0])
        assert torch.equal(plan.accepted, want[0] == 0)
        for b in range(4):
            counts[int(want[0][b])] += 1
            n = int(want[1][b]) if int(want[0][b]) == 0 else 0
            assert int(plan.lengths[b]) == n
            assert torch.equal(plan.paths[b, :n], want[2][b, :n]) and bool((plan.paths[b, n:] == -1).all())
            assert float(plan.path_cost_cells[b]) == (float(want[3][b]) if n else 0.0)
        # The distance at the goal is bit-identical where it is within the limit, inf elsewhere.
        traversable = traversable_cells(state, start, INFLATE)
        goal_distance = bounded_shortest_path(traversable, start, goal, max_cells, connectivity).goal_distance
        full = want[4]
        assert torch.equal(goal_distance, torch.where(full <= max_cells, full, math.inf))
    assert counts[0] > 10 and counts[REJECT_UNREACHABLE] > 0 and counts[REJECT_TOO_LONG] > 0, counts


def _has_traversable_neighbour_all(state, start):
    traversable = reference_traversable(state, start, INFLATE)
    padded = torch.nn.functional.pad(traversable, (1, 1, 1, 1))
    env = torch.arange(state.shape[0], device=state.device)
    i, j = start[:, 0] + 1, start[:, 1] + 1
    return (padded[env, i - 1, j] | padded[env, i + 1, j] | padded[env, i, j - 1] | padded[env, i, j + 1]).all()


@pytest.mark.parametrize("method", ["dijkstra", "sweep"])
def test_bounded_search_against_a_heap_dijkstra(method):
    """Independent oracle: distances within the limit, paths as long as them, nothing beyond."""
    rng = np.random.default_rng(5)
    for trial in range(6):
        state, start, goal = random_case(rng, 40, 90, 2)
        traversable = reference_traversable(state, start, INFLATE)
        max_cells = float(rng.choice([15.0, 35.0, 80.0]))
        paths, lengths, cost, goal_distance, farther = bounded_shortest_path(traversable, start, goal, max_cells, 8,
                                                                    method=method)
        for b in range(2):
            want = heap_dijkstra(traversable[b].numpy(), tuple(start[b].tolist()), 8)[tuple(goal[b].tolist())]
            if want <= max_cells:
                assert float(goal_distance[b]) == pytest.approx(want, abs=1e-4)
                assert float(cost[b]) == pytest.approx(want, abs=1e-4)
                n = int(lengths[b])
                assert paths[b, 0].tolist() == start[b].tolist() and paths[b, n - 1].tolist() == goal[b].tolist()
            else:
                assert math.isinf(float(goal_distance[b])) and int(lengths[b]) == 0
                assert bool((paths[b] == -1).all())
                assert bool(farther[b]) == np.isfinite(want)  # reachable, but farther than the limit
                assert bool(connected(traversable[b : b + 1], start[b : b + 1], goal[b : b + 1])) == np.isfinite(want)


def trap_state() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The trap of a just-arrived agent: a wall 0.3 m on one side, furniture 0.2 m on the other.

    0.1 m cells, inflation 2 cells: the wall (3 cells left of the agent) inflates the cells up to its
    left neighbour, the furniture (2 cells right) the agent's column, so every neighbour is inflated.
    The furniture is 7 cells long; a goal lies in the open room beyond it.
    """
    state = np.full((40, 40), FREE, np.uint8)
    state[[0, -1], :] = state[:, [0, -1]] = OCCUPIED
    agent = (20, 10)
    state[1:-1, agent[1] - 3] = OCCUPIED  # wall, 0.3 m to the agent's left
    state[agent[0] - 3 : agent[0] + 4, agent[1] + 2] = OCCUPIED  # furniture, 0.2 m to its right
    return torch.tensor(state)[None], torch.tensor([agent]), torch.tensor([[20, 30]])


def test_an_agent_boxed_in_by_inflation_can_leave():
    state, start, goal = trap_state()
    inflated = inflate_obstacles(state == OCCUPIED, INFLATE)[0]
    i, j = start[0].tolist()
    assert bool(inflated[i - 1 : i + 2, j - 1 : j + 2].all()), "the scene must trap the agent"
    assert int(reference_plan(state, start, goal, INFLATE, 200.0, 8)[0]) == REJECT_UNREACHABLE  # as before

    plan = plan_moves(state, start, goal, inflate_cells=INFLATE, max_path_cells=200.0, connectivity=8)
    assert bool(plan.accepted[0]), f"goal rejected with reason {int(plan.reason[0])}"
    path = plan.paths[0, : int(plan.lengths[0])]
    assert path[0].tolist() == [i, j] and path[-1].tolist() == goal[0].tolist()
    cells = state[0, path[:, 0], path[:, 1]]
    assert bool((cells == FREE).all()), "the way out is known free"
    # The least inflated way: the escape keeps 1 cell of clearance (the largest below the inflation).
    assert not bool(inflate_obstacles(state == OCCUPIED, 1)[0, path[:, 0], path[:, 1]].any())
    # Only the way out is opened, not the whole strip along the wall: far from the agent nothing changes.
    opened = traversable_cells(state, start, INFLATE)[0] & ~reference_traversable(state, start, INFLATE)[0]
    rows = torch.nonzero(opened)[:, 0]
    assert int(rows.min()) >= i - 5 and int(rows.max()) <= i + 5


def test_an_agent_boxed_in_by_unknown_space_stays():
    state, start, goal = trap_state()
    i, j = start[0].tolist()
    state[0, i - 1 : i + 2, j - 1 : j + 2] = UNKNOWN
    state[0, i, j] = FREE
    traversable = traversable_cells(state, start, INFLATE)
    assert int(traversable[0].sum()) == int(reference_traversable(state, start, INFLATE)[0].sum())
    plan = plan_moves(state, start, goal, inflate_cells=INFLATE, max_path_cells=200.0)
    assert int(plan.reason[0]) == REJECT_UNREACHABLE


def scalar_unseen(state: np.ndarray) -> np.ndarray:
    """Unknown cells not closed by a 3 x 3 closing of the known cells, one cell at a time (window clipped at the
    map's edge)."""
    h, w = state.shape
    known = state != UNKNOWN

    def window(i, j):
        return [(a, b) for a in range(i - 1, i + 2) for b in range(j - 1, j + 2) if 0 <= a < h and 0 <= b < w]

    grown = np.array([[any(known[a, b] for a, b in window(i, j)) for j in range(w)] for i in range(h)])
    closed = np.array([[all(grown[a, b] for a, b in window(i, j)) for j in range(w)] for i in range(h)])
    return ~known & ~closed


def test_unseen_space_leaves_out_the_gaps_between_rays():
    from gleam_ms.ops.navigation import unseen_space

    rng = np.random.default_rng(3)
    state = np.full((30, 40), FREE, np.uint8)
    state[rng.random(state.shape) < 0.08] = UNKNOWN  # one-cell gaps between far rays
    state[5:12, 20:31] = UNKNOWN  # space the map has not seen
    state[0:3, 0:4] = UNKNOWN  # the same, at the map's edge
    state[20, 5:9] = OCCUPIED
    got = unseen_space(torch.as_tensor(state)[None])[0].numpy()
    want = scalar_unseen(state)
    assert np.array_equal(got, want)
    assert want[6:11, 21:30].all() and want[0:2, 0:3].all()
    speckle = (state[15:, :] == UNKNOWN).sum()
    assert speckle > 20 and want[15:, :].sum() <= 0.05 * speckle


def test_paths_keep_the_drone_off_unknown_cells():
    """With an unknown-cell clearance k, every cell of every accepted path between the agent's own and the goal has
    no unseen cell (:func:`scalar_unseen`) in its (2k+1)^2 square (a scalar check per cell); without it, some paths
    on the same maps graze unseen space. The goal itself is spared (a frontier goal borders unseen space)."""
    rng = np.random.default_rng(7)
    grazing = {0: 0, 1: 0}
    accepted = 0
    for trial in range(6):
        state, start, goal = random_case(rng, 48, 96, 4)
        for k in (0, 1):
            plan = plan_moves(state, start, goal, inflate_cells=INFLATE, max_path_cells=200.0,
                              unknown_clearance_cells=k)
            for b in range(state.shape[0]):
                unseen = scalar_unseen(state[b].numpy())
                cells = plan.paths[b, 1 : int(plan.lengths[b]) - 1].tolist()
                accepted += int(k == 1 and len(cells) > 5)
                for i, j in cells:
                    grazing[k] += int(bool(unseen[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2].any()))
    assert grazing[1] == 0 and grazing[0] > 0
    assert accepted >= 5  # the check covers real paths
