"""Step-stage cost against scene size: planning on synthetic office floors (no simulator).

    python benchmarks/bench_scaling.py [--repeats 3] [--goals 30] [--threads 1]

Generates explored office floors (a map state of known-free, occupied and a few unknown cells: rows
of offices off corridors, doors, furniture) from 12 x 12 m up to 60 x 60 m at 0.1 m cells, including
the 25 x 57.5 m (250 x 575 cells) floor of the issue's hospital mesh, and times the task's planning
call per step (``plan_moves`` with the task's inflation and 20 m path limit) on goals drawn like the
task's actions (within the 6.4 m translation range of the agent). Two columns, interleaved goal by
goal so a busy machine slows both alike:

* bounded: ``plan_moves`` (search stops at the path limit, descent on the goal's box);
* whole field: the same plan from the whole geodesic field (``geodesic_distance`` +
  ``shortest_path``), which is what ``plan_moves`` computed before the search was bounded.

Both must give the same reasons and paths; the script checks it. Times are process CPU ms (median
and 90th percentile), one torch thread.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from gleam_ms.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.navigation import plan_moves, traversable_cells
from gleam_ms.planning import geodesic_distance, shortest_path

CELL_M = 0.1
INFLATE = 2  # ceil((drone radius 0.1 + margin 0.1) / 0.1)
MAX_PATH_CELLS = 200.0  # 20 m
TRANSLATION_CELLS = 64  # 6.4 m


def office_floor(h: int, w: int, seed: int = 0) -> np.ndarray:
    """(h, w) uint8 map codes of an explored office floor: corridors every ~9 m, offices 3-5 m wide."""
    rng = np.random.default_rng(seed)
    state = np.full((h, w), OCCUPIED, np.uint8)
    state[1:-1, 1:-1] = FREE
    for top in range(1, h - 1, 90):  # a band of offices, a 2 m corridor, offices
        corridor = min(top + 40, h - 22)
        if corridor < top + 2:
            break
        state[corridor - 1, :] = state[corridor + 20, :] = OCCUPIED
        if top > 1:
            state[top - 1, :] = OCCUPIED
        for row0, row1 in ((top, corridor - 1), (corridor + 21, min(top + 89, h - 1))):
            if row1 - row0 < 12:
                continue
            j = 1 + int(rng.integers(0, 20))
            while j < w - 30:
                state[row0:row1, j] = OCCUPIED  # office partition
                door = int(rng.integers(j + 3, j + 20))
                doorway_row = corridor - 1 if row1 == corridor - 1 else corridor + 20
                state[doorway_row, door : door + 9] = FREE
                j += int(rng.integers(30, 50))
        state[corridor : corridor + 20, :: 150] = FREE  # corridors run through
    for _ in range(h * w // 400):  # furniture
        i, j = int(rng.integers(2, h - 6)), int(rng.integers(2, w - 6))
        state[i : i + int(rng.integers(2, 6)), j : j + int(rng.integers(2, 6))] = OCCUPIED
    for _ in range(h * w // 2000):  # corners the cameras missed
        i, j = int(rng.integers(0, h - 8)), int(rng.integers(0, w - 8))
        state[i : i + int(rng.integers(2, 8)), j : j + int(rng.integers(2, 8))] = UNKNOWN
    return state


def whole_field_plan(state, start, goal):
    """The plan from the whole distance field: (reason, lengths, paths)."""
    traversable = traversable_cells(state, start, INFLATE)
    field = geodesic_distance(traversable, start)
    env = torch.arange(state.shape[0])
    distance = field[env, goal[:, 0], goal[:, 1]]
    reason = torch.zeros_like(goal[:, 0])
    reason = torch.where(state[env, goal[:, 0], goal[:, 1]] == OCCUPIED, 2, reason)
    reason = torch.where((reason == 0) & torch.isinf(distance), 3, reason)
    reason = torch.where((reason == 0) & (distance > MAX_PATH_CELLS), 4, reason)
    paths, lengths, _ = shortest_path(traversable, start, goal, distance=field)
    return reason, lengths, paths


def case(h: int, w: int, goals: int, seed: int):
    state = torch.tensor(office_floor(h, w, seed))[None]
    rng = np.random.default_rng(seed)
    open_cells = np.argwhere(traversable_cells(state, torch.zeros(1, 2, dtype=torch.long), INFLATE)[0].numpy()[1:])
    open_cells[:, 0] += 1
    pairs = []
    for _ in range(goals):
        start = open_cells[rng.integers(len(open_cells))]
        goal = start + rng.integers(-TRANSLATION_CELLS, TRANSLATION_CELLS + 1, 2)
        goal = np.clip(goal, 0, [h - 1, w - 1])
        pairs.append((torch.tensor(start[None]), torch.tensor(goal[None])))
    return state, pairs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--goals", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    sizes = [(120, 120), (250, 250), (250, 575), (400, 400), (600, 600)]
    print(f"planning per step vs map size: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}, torch threads {torch.get_num_threads()}, {args.goals} goals x "
          f"{args.repeats}, inflation {INFLATE} cells, limit {MAX_PATH_CELLS:.0f} cells; process CPU ms")
    print(f"{'map cells':>14}{'floor (m)':>14}{'bounded med':>13}{'p90':>8}{'whole med':>11}{'p90':>8}"
          f"{'speed-up':>10}  reasons (ok/outside/obstacle/unreachable/too long)")
    for h, w in sizes:
        state, pairs = case(h, w, args.goals, seed=h + w)
        bounded, whole = [], []
        counts = np.zeros(5, int)
        for repeat in range(args.repeats):
            for start, goal in pairs:
                t = time.process_time()
                plan = plan_moves(state, start, goal, inflate_cells=INFLATE, max_path_cells=MAX_PATH_CELLS)
                bounded.append(time.process_time() - t)
                t = time.process_time()
                reason, lengths, paths = whole_field_plan(state, start, goal)
                whole.append(time.process_time() - t)
                if repeat == 0:
                    n = int(lengths[0]) if int(reason[0]) == 0 else 0
                    same = torch.equal(plan.reason, reason) and int(plan.lengths[0]) == n
                    if not (same and torch.equal(plan.paths[0, :n], paths[0, :n])):
                        raise SystemExit(f"bounded and whole-field plans differ on {h}x{w}, start {start.tolist()}")
                    counts[int(reason[0])] += 1
        b_med, w_med = 1000 * statistics.median(bounded), 1000 * statistics.median(whole)
        b_p90, w_p90 = 1000 * float(np.percentile(bounded, 90)), 1000 * float(np.percentile(whole, 90))
        print(f"{f'{h} x {w}':>14}{f'{h * CELL_M:.0f} x {w * CELL_M:.1f}':>14}{b_med:>13.1f}{b_p90:>8.1f}"
              f"{w_med:>11.1f}{w_p90:>8.1f}{w_med / b_med:>9.1f}x  {'/'.join(map(str, counts))}")


if __name__ == "__main__":
    main()
