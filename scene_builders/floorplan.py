"""Floor plans on a coarse cell grid: the interior boundary, then the room program split by seeded growth.

Each tree level of the room program splits its region: rectangles grow from spread-out seeds along free edges
in proportion to their ratio, then L-shaped growth fills the rest; the best of a few candidates (area ratios,
compactness) is kept. Every room is a 4-connected union of cells.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from scipy import ndimage

from gleam_ms.scene_builders.grid_shift import shift_grid
from gleam_ms.scene_builders.room_programs import _Leaf, _leaves

_DIRS = ((1, 0), (-1, 0), (0, 1), (0, -1))
"""The four grid neighbours (dx, dy)."""

# ---------------------------------------------------------------------------------------------------------------
# Interior boundary
# ---------------------------------------------------------------------------------------------------------------


def _connected(mask: np.ndarray) -> bool:
    _, n = ndimage.label(mask)
    return n == 1


def _interior_boundary(n_rooms: int, rng: np.random.Generator) -> np.ndarray:
    """Bool (nx, ny) interior cells: a rectangle with a few corner cuts, kept 4-connected."""
    lo = max(2, int(np.floor(np.sqrt(n_rooms) * 3 - 1)))
    hi = int(np.floor(np.sqrt(n_rooms) * 3 + 2)) - 1
    nx, ny = (int(v) for v in rng.integers(lo, hi + 1, size=2))
    inside = np.ones((nx, ny), bool)
    n_cuts = int(round(rng.beta(0.5 * n_rooms, 6) * 10))
    min_cells = max(2 * n_rooms, int(0.6 * nx * ny))
    for _ in range(n_cuts):
        corner = int(rng.integers(4))
        cx = int(rng.integers(1, min(nx - 1, 6) + 1))
        cy = int(rng.integers(1, min(ny - 1, 6 // cx) + 1))
        trial = inside.copy()
        xs = slice(0, cx) if corner in (0, 3) else slice(nx - cx, nx)
        ys = slice(0, cy) if corner in (0, 1) else slice(ny - cy, ny)
        trial[xs, ys] = False
        if trial.sum() >= min_cells and _connected(trial):
            inside = trial
    return inside

# ---------------------------------------------------------------------------------------------------------------
# Room growth
# ---------------------------------------------------------------------------------------------------------------


def _grow(region: np.ndarray, ratios: np.ndarray, rng: np.random.Generator) -> Optional[np.ndarray]:
    """Split ``region`` among ``len(ratios)`` children; returns an int map (-1 outside region) or None."""
    k = len(ratios)
    cells = np.argwhere(region)
    if len(cells) < k:
        return None
    lab = np.full(region.shape, -1, np.int32)
    if k == 1:
        lab[region] = 0
        return lab
    targets = ratios / ratios.sum() * len(cells)
    # seeds, spread out: later seeds weighted by squared distance to the earlier ones
    seeds = [cells[rng.integers(len(cells))]]
    for _ in range(1, k):
        d = np.min([np.abs(cells - s).sum(1) for s in seeds], axis=0).astype(np.float64)
        w = d**2
        if w.sum() <= 0:
            return None
        seeds.append(cells[rng.choice(len(cells), p=w / w.sum())])
    rects = []
    for c, s in enumerate(seeds):
        lab[s[0], s[1]] = c
        rects.append([s[0], s[0] + 1, s[1], s[1] + 1])
    area = np.ones(k)
    free = region & (lab < 0)
    # rectangular growth
    active = list(range(k))
    while active:
        w = ratios[active] / ratios[active].sum()
        c = active[int(rng.choice(len(active), p=w))]
        if area[c] >= targets[c]:
            active.remove(c)
            continue
        x0, x1, y0, y1 = rects[c]
        # longest side first (growing perpendicular to it keeps the rectangle squarish ... ProcTHOR grows along
        # the longest free edge); random tie break
        order = list(rng.permutation(4))
        order.sort(key=lambda d: -((y1 - y0) if _DIRS[d][0] else (x1 - x0)))
        grown = False
        for d in order:
            dx, dy = _DIRS[d]
            if dx:
                xi = x1 if dx > 0 else x0 - 1
                if xi < 0 or xi >= region.shape[0]:
                    continue
                strip = (slice(xi, xi + 1), slice(y0, y1))
            else:
                yi = y1 if dy > 0 else y0 - 1
                if yi < 0 or yi >= region.shape[1]:
                    continue
                strip = (slice(x0, x1), slice(yi, yi + 1))
            if free[strip].all():
                lab[strip] = c
                free[strip] = False
                area[c] += free[strip].size
                if dx > 0:
                    rects[c][1] += 1
                elif dx < 0:
                    rects[c][0] -= 1
                elif dy > 0:
                    rects[c][3] += 1
                else:
                    rects[c][2] -= 1
                grown = True
                break
        if not grown:
            active.remove(c)
    # L-shaped growth: fill the rest, strip by strip of cells adjacent to one room in one direction
    while free.any():
        options = []
        for c in range(k):
            mine = lab == c
            for dx, dy in _DIRS:
                cand = shift_grid(mine, dx, dy) & free
                n = int(cand.sum())
                if n:
                    options.append((c, cand, n))
        if not options:
            return None
        deficit = np.array([max(targets[c] - area[c], 0.0) + 0.05 * ratios[c] for c, _, _ in options])
        o = options[int(rng.choice(len(options), p=deficit / deficit.sum()))]
        c, cand, n = o
        lab[cand] = c
        free &= ~cand
        area[c] += n
    return lab


def _shape_cost(mask: np.ndarray) -> float:
    """Room shape penalty: unfilled bounding box, plus aspect ratios beyond 2."""
    idx = np.argwhere(mask)
    ext = idx.max(0) - idx.min(0) + 1
    fill = len(idx) / float(ext[0] * ext[1])
    aspect = max(ext) / min(ext)
    return (1.0 - fill) + 0.15 * max(0.0, aspect - 2.0)


def _plan(region: np.ndarray, children: tuple, rng: np.random.Generator, n_candidates: int):
    """Top-down partition: best of ``n_candidates`` splits of this level, then each meta child on its own.
    Returns (list of (leaf, mask) in tree order, cost) or None."""
    ratios = np.array([c.ratio for c in children], np.float64)
    total = float(region.sum())
    cands = []
    for _ in range(n_candidates):
        lab = _grow(region, ratios, rng)
        if lab is None:
            continue
        cost = 0.0
        ok = True
        for ci, child in enumerate(children):
            m = lab == ci
            n = int(m.sum())
            need = 1 if isinstance(child, _Leaf) else len(_leaves(child.children))
            if n < need:
                ok = False
                break
            cost += abs(n / total - ratios[ci] / ratios.sum())
            if isinstance(child, _Leaf):
                cost += 0.3 * _shape_cost(m)
                if child.room_type != "Bathroom" and n < 2:
                    cost += 0.3
            elif n < 2 * need:
                cost += 0.2
        if ok:
            cands.append((cost, len(cands), lab))
    cands.sort(key=lambda c: (c[0], c[1]))
    for cost, _, lab in cands:
        parts = []
        ok = True
        for ci, child in enumerate(children):
            m = lab == ci
            if isinstance(child, _Leaf):
                parts.append((child, m))
                continue
            sub = _plan(m, child.children, rng, n_candidates)
            if sub is None:
                ok = False
                break
            parts.extend(sub[0])
            cost += 0.5 * sub[1]
        if ok:
            return parts, cost
    return None


def _floor_plan(children: tuple, n_rooms: int, rng: np.random.Generator, n_candidates: int):
    """Boundary and room partition, retried with fresh boundaries in the rare case the growth fails.
    Returns (room grid, leaf of each room index) or None."""
    for _attempt in range(20):
        inside = _interior_boundary(n_rooms, rng)
        plan = _plan(inside, children, rng, n_candidates)
        if plan is not None:
            return _room_grid(plan[0], inside.shape)
    return None


def _room_grid(parts: list, shape: tuple) -> tuple[np.ndarray, list[_Leaf]]:
    """Rasterise the plan's (leaf, mask) parts into an int room grid (-1 outside), cropped to the used cells."""
    grid = np.full(shape, -1, np.int32)
    room_leaf: list[_Leaf] = []
    for r, (leaf, m) in enumerate(parts):
        grid[m] = r
        room_leaf.append(leaf)
    used_i = np.flatnonzero((grid >= 0).any(1))
    used_j = np.flatnonzero((grid >= 0).any(0))
    grid = np.ascontiguousarray(grid[used_i[0] : used_i[-1] + 1, used_j[0] : used_j[-1] + 1])
    return grid, room_leaf


def _rects_of_mask(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Greedy decomposition of a bool (nx, ny) mask into cell rectangles (i0, i1, j0, j1), exclusive ends."""
    m = mask.copy()
    out = []
    while m.any():
        i0, j0 = (int(v) for v in np.argwhere(m)[0])
        j1 = j0
        while j1 < m.shape[1] and m[i0, j1]:
            j1 += 1
        i1 = i0 + 1
        while i1 < m.shape[0] and m[i1, j0:j1].all():
            i1 += 1
        m[i0:i1, j0:j1] = False
        out.append((i0, i1, j0, j1))
    return out

