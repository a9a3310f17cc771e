"""Procedural apartments made of axis-aligned boxes, following the room programs of GLEAM's ProcTHOR subsets.

Our own numpy implementation of the ProcTHOR *idea* (no ``procthor`` dependency):

1. **Interior boundary.** A coarse grid of about ``sqrt(n_rooms) * 3`` cells per side with a few corner cuts
   (``round(Beta(0.5 n, 6) * 10)`` cuts of at most 6 cells each; the interior must stay 4-connected). One cell is
   ``U(1.6, 2.2)`` m, so a single door always fits on a cell edge.
2. **Floor plan.** The room program is a tree of meta rooms and leaf rooms with area ratios (the ProcTHOR-10K
   specs). Each tree level splits its region by seeded growth: rectangles grow along free edges in proportion to
   their ratio, then L-shaped growth fills the rest. The best of a few candidates (area ratios, compactness)
   is kept. Every room is a 4-connected union of cells.
3. **Doors.** Kitchen-living pairs are open plan (no wall) or a wide opening; public rooms (kitchen, living room)
   connect to adjacent public rooms; a bathroom flagged private gets one door, from a room of its own meta
   room when possible; bedrooms connect to an adjacent public room; a fix-up adds doors until every room is
   reachable. No exterior door: the building is closed.
4. **Walls** of real thickness sit centred on the cell edges between different rooms (or the outside), merged
   into long boxes, split around door holes (>= 0.9 m wide, 2.0-2.3 m high) with a lintel above.
5. **Slabs.** Floor (top at z = 0) and ceiling (bottom at ``ceiling_height``, 2.5-3.0 m) cover the footprint,
   as a few rectangles (cut corners stay outside).
6. **Furniture** per room type, as boxes or compound boxes at realistic sizes (beds, sofas, tables with legs,
   chairs, shelves, wardrobes, kitchen counters with wall cabinets, fridges, toilets ...), against walls or in the
   room centre. Door approaches stay clear, the footprint budget keeps most of the floor free, and pieces that
   reach flight height (1.5 m) are only accepted if every door of the room stays reachable at flight height.

Everything is deterministic in ``(program, seed)``.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy import ndimage

from gleam_ms.scene import SceneGeometry

__all__ = [
    "PROGRAMS",
    "PROGRAM_NUM_ROOMS",
    "ApartmentConfig",
    "generate_apartment",
    "scene_name",
]

# ---------------------------------------------------------------------------------------------------------------
# Room programs (facts from ProcTHOR-10K's room specs: room types, ratios, nesting, private bathrooms)
# ---------------------------------------------------------------------------------------------------------------

PUBLIC_TYPES = ("Kitchen", "LivingRoom")


@dataclass(frozen=True)
class _Leaf:
    ratio: float
    room_type: str
    private: bool = False  # bathroom that prefers a door from its own meta room only


@dataclass(frozen=True)
class _Meta:
    ratio: float
    children: tuple


def _L(ratio, room_type, private=False):
    return _Leaf(float(ratio), room_type, private)


def _M(ratio, *children):
    return _Meta(float(ratio), tuple(children))


def _bed_bath(r_bed=2, r_bath=1, ratio=1):
    return _M(ratio, _L(r_bed, "Bedroom"), _L(r_bath, "Bathroom", True))


PROGRAMS: dict[str, tuple] = {
    "4-room": (
        _bed_bath(2, 1, ratio=2),
        _M(2, _L(3, "Kitchen"), _L(2, "LivingRoom")),
    ),
    "5-room": (
        _bed_bath(2, 1, ratio=2),
        _L(2, "Bedroom"),
        _M(2, _L(3, "Kitchen"), _L(2, "LivingRoom")),
    ),
    "2-bed-2-bath": (
        _bed_bath(2, 1, ratio=2),
        _bed_bath(2, 1, ratio=2),
        _M(2, _L(3, "Kitchen"), _L(2, "LivingRoom")),
    ),
    "7-room-3-bed": (
        _M(3, _M(2, _L(3, "Kitchen"), _L(3, "LivingRoom")), _M(1, _L(2, "LivingRoom"), _L(1, "Bathroom", True))),
        _M(2, _L(2, "Bedroom"), _L(2, "Bedroom"), _L(2, "Bedroom")),
    ),
    "8-room-3-bed": (
        _M(4, _M(2, _L(3, "Kitchen"), _L(3, "LivingRoom")), _M(1, _L(2, "LivingRoom"), _L(1, "Bathroom", True))),
        _M(1, _L(1, "Bedroom")),
        _M(1, _L(1, "Bedroom")),
        _M(2, _L(1, "Bedroom"), _L(1, "Bathroom", True)),
    ),
    "12-room": (
        _M(2, _M(1, _L(3, "Kitchen"), _L(3, "LivingRoom")), _bed_bath()),
        _M(3, _bed_bath(), _bed_bath(), _bed_bath()),
    ),
    "12-room-3-bed": (
        _M(1, _M(1, _L(3, "Kitchen"), _L(3, "LivingRoom")), _M(1, _L(1, "LivingRoom"), _L(1, "LivingRoom"))),
        _M(1, _bed_bath(), _bed_bath(), _bed_bath()),
    ),
}
"""Program name -> top-level children (meta rooms / leaf rooms)."""


def _leaves(children) -> list[_Leaf]:
    out = []
    for c in children:
        out.extend([c] if isinstance(c, _Leaf) else _leaves(c.children))
    return out


PROGRAM_NUM_ROOMS: dict[str, int] = {p: len(_leaves(t)) for p, t in PROGRAMS.items()}
"""Leaf rooms per program: 4, 5, 6, 7, 8, 10, 10."""


@dataclass(frozen=True)
class ApartmentConfig:
    """Knobs of the generator (defaults give ProcTHOR-like houses)."""

    cell_scale_range: tuple[float, float] = (1.6, 2.2)
    wall_thickness_m: float = 0.12
    ceiling_height_range: tuple[float, float] = (2.5, 3.0)
    slab_thickness_m: float = 0.05
    door_width_range: tuple[float, float] = (0.9, 1.05)
    wide_opening_width_range: tuple[float, float] = (1.2, 1.6)
    door_height_range: tuple[float, float] = (2.0, 2.2)
    furniture: bool = True
    max_footprint_fraction: float = 0.35
    """Furniture footprint budget per room (fraction of the room's floor)."""
    floorplan_candidates: int = 5


def scene_name(program: str, seed: int) -> str:
    return f"procthor-{program}-{int(seed)}"


# ---------------------------------------------------------------------------------------------------------------
# 1. Interior boundary
# ---------------------------------------------------------------------------------------------------------------


def _connected(mask: np.ndarray) -> bool:
    _, n = ndimage.label(mask)
    return n == 1


def _interior_boundary(n_rooms: int, rng: np.random.Generator) -> np.ndarray:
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
# 2. Floor plan by seeded growth
# ---------------------------------------------------------------------------------------------------------------

_DIRS = ((1, 0), (-1, 0), (0, 1), (0, -1))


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
                cand = _shift(mine, dx, dy) & free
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


def _shift(m: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """out[i, j] = m[i - dx, j - dy] (zero fill, no wrap)."""
    out = np.zeros_like(m)
    nx, ny = m.shape
    out[max(dx, 0) : nx + min(dx, 0), max(dy, 0) : ny + min(dy, 0)] = m[max(-dx, 0) : nx + min(-dx, 0),
                                                                        max(-dy, 0) : ny + min(-dy, 0)]
    return out


def _shape_cost(mask: np.ndarray) -> float:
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


# ---------------------------------------------------------------------------------------------------------------
# 3. Doors
# ---------------------------------------------------------------------------------------------------------------


def _shared_edges(grid: np.ndarray) -> dict:
    """(a, b) with a < b (outside = -1) -> list of unit edges ('x', i, j) [line x = i, span y in [j, j+1]] or
    ('y', i, j) [line y = j, span x in [i, i+1]]."""
    nx, ny = grid.shape
    g = np.full((nx + 2, ny + 2), -1, np.int32)
    g[1:-1, 1:-1] = grid
    out: dict = {}
    # vertical lines between (i-1, j) and (i, j) in grid coords -> line x = i
    a, b = g[:-1, 1:-1], g[1:, 1:-1]
    for i, j in np.argwhere(a != b):
        key = (min(a[i, j], b[i, j]), max(a[i, j], b[i, j]))
        out.setdefault((int(key[0]), int(key[1])), []).append(("x", int(i), int(j)))
    a, b = g[1:-1, :-1], g[1:-1, 1:]
    for i, j in np.argwhere(a != b):
        key = (min(a[i, j], b[i, j]), max(a[i, j], b[i, j]))
        out.setdefault((int(key[0]), int(key[1])), []).append(("y", int(i), int(j)))
    return out


class _UF:
    def __init__(self, n):
        self.p = list(range(n))

    def find(self, a):
        while self.p[a] != a:
            self.p[a] = self.p[self.p[a]]
            a = self.p[a]
        return a

    def union(self, a, b):
        self.p[self.find(a)] = self.find(b)


# ---------------------------------------------------------------------------------------------------------------
# 6. Furniture catalogue: parts in a local frame (x along the wall in [-w/2, w/2], y away from the wall in
#    [0, d], z up); (x0, x1, y0, y1, z0, z1)
# ---------------------------------------------------------------------------------------------------------------


@dataclass
class _Piece:
    name: str
    w: float
    d: float
    parts: list
    tall: bool  # reaches the flight-height band


def _table_parts(w, d, h, leg=0.05, top=0.04):
    parts = [(-w / 2, w / 2, 0, d, h - top, h)]
    for sx in (-1, 1):
        for sy in (0, 1):
            x = sx * (w / 2 - leg)
            y = leg if sy == 0 else d - leg
            parts.append((x - leg / 2, x + leg / 2, y - leg / 2, y + leg / 2, 0.0, h - top))
    return parts


def _chair_parts(s=0.45, seat=0.46, back=0.9):
    return [(-s / 2, s / 2, 0.0, s, 0.0, seat), (-s / 2, s / 2, 0.0, 0.06, seat, back)]


def _u(rng, a, b):
    return float(rng.uniform(a, b))


def _make_piece(kind: str, rng: np.random.Generator) -> _Piece:
    if kind == "bed":
        w = _u(rng, 1.4, 1.8) if rng.random() < 0.7 else _u(rng, 0.9, 1.1)
        d = _u(rng, 1.95, 2.1)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0.08, d, 0.0, _u(rng, 0.45, 0.6)),
                                   (-w / 2, w / 2, 0.0, 0.08, 0.0, _u(rng, 0.9, 1.2))], False)
    if kind == "wardrobe":
        w, d, h = _u(rng, 1.0, 2.0), _u(rng, 0.55, 0.62), _u(rng, 1.9, 2.2)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], True)
    if kind == "nightstand":
        w, d, h = _u(rng, 0.4, 0.55), _u(rng, 0.35, 0.45), _u(rng, 0.45, 0.6)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], False)
    if kind == "dresser":
        w, d, h = _u(rng, 0.8, 1.4), _u(rng, 0.4, 0.5), _u(rng, 0.75, 1.0)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], False)
    if kind == "desk":
        w, d, h = _u(rng, 1.0, 1.4), _u(rng, 0.55, 0.7), _u(rng, 0.72, 0.76)
        parts = _table_parts(w, d, h)
        parts += [(-0.225, 0.225, d - 0.1, d + 0.35, 0.0, 0.46), (-0.225, 0.225, d + 0.29, d + 0.35, 0.46, 0.9)]
        return _Piece(kind, w, d + 0.35, parts, False)
    if kind == "bookshelf":
        w, d, h = _u(rng, 0.8, 1.2), _u(rng, 0.3, 0.4), _u(rng, 1.75, 2.1)
        if rng.random() < 0.5:
            return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], True)
        b = 0.03
        parts = [(-w / 2, w / 2, 0, b, 0, h), (-w / 2, -w / 2 + b, 0, d, 0, h), (w / 2 - b, w / 2, 0, d, 0, h)]
        n_shelves = int(rng.integers(3, 5))
        for k in range(n_shelves + 1):
            z = k * (h - b) / n_shelves
            parts.append((-w / 2 + b, w / 2 - b, b, d, z, z + b))
        return _Piece(kind, w, d, parts, True)
    if kind == "armchair":
        s = _u(rng, 0.75, 0.9)
        return _Piece(kind, s, s, [(-s / 2, s / 2, 0.15, s, 0, 0.45), (-s / 2, s / 2, 0, 0.15, 0, _u(rng, 0.8, 1.0)),
                                   (-s / 2, -s / 2 + 0.12, 0.15, s, 0.45, 0.62), (s / 2 - 0.12, s / 2, 0.15, s, 0.45, 0.62)], False)
    if kind == "sofa":
        w, d = _u(rng, 1.7, 2.4), _u(rng, 0.85, 0.95)
        a = 0.18
        return _Piece(kind, w, d, [(-w / 2 + a, w / 2 - a, 0.2, d, 0, 0.45), (-w / 2, w / 2, 0, 0.2, 0, _u(rng, 0.8, 0.95)),
                                   (-w / 2, -w / 2 + a, 0.2, d, 0, 0.62), (w / 2 - a, w / 2, 0.2, d, 0, 0.62)], False)
    if kind == "tv_stand":
        w, d, h = _u(rng, 1.2, 1.8), _u(rng, 0.4, 0.5), _u(rng, 0.45, 0.55)
        tw = min(w - 0.1, _u(rng, 1.0, 1.4))
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h), (-tw / 2, tw / 2, 0.12, 0.2, h, h + _u(rng, 0.6, 0.8))], False)
    if kind == "floor_lamp":
        return _Piece(kind, 0.4, 0.4, [(-0.15, 0.15, 0.05, 0.35, 0, 0.03), (-0.015, 0.015, 0.185, 0.215, 0.03, 1.45),
                                       (-0.2, 0.2, 0.0, 0.4, 1.45, _u(rng, 1.65, 1.8))], True)
    if kind == "plant":
        h = _u(rng, 1.0, 1.8)
        return _Piece(kind, 0.5, 0.5, [(-0.18, 0.18, 0.07, 0.43, 0, 0.4), (-0.25, 0.25, 0.0, 0.5, 0.4, h)], h > 1.35)
    if kind == "counter":
        w, d = _u(rng, 1.8, 3.0), 0.62
        parts = [(-w / 2, w / 2, 0, d, 0, 0.9)]
        tall = False
        if rng.random() < 0.7:
            parts.append((-w / 2, w / 2, 0, 0.35, _u(rng, 1.4, 1.5), _u(rng, 2.0, 2.2)))
            tall = True
        return _Piece(kind, w, d, parts, tall)
    if kind == "fridge":
        w, d, h = _u(rng, 0.65, 0.9), _u(rng, 0.65, 0.75), _u(rng, 1.7, 1.95)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], True)
    if kind == "pantry":
        w, d, h = _u(rng, 0.5, 0.8), _u(rng, 0.55, 0.62), _u(rng, 2.0, 2.2)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], True)
    if kind == "toilet":
        return _Piece(kind, 0.42, 0.7, [(-0.2, 0.2, 0.0, 0.2, 0.0, 0.8), (-0.19, 0.19, 0.2, 0.7, 0.0, 0.42)], False)
    if kind == "vanity":
        w = _u(rng, 0.6, 1.2)
        parts = [(-w / 2, w / 2, 0, 0.5, 0, 0.85)]
        if rng.random() < 0.8:
            mw = min(w, _u(rng, 0.5, 0.9))
            parts.append((-mw / 2, mw / 2, 0, 0.03, 1.1, _u(rng, 1.7, 1.9)))
        return _Piece(kind, w, 0.5, parts, len(parts) > 1)
    if kind == "bathtub":
        w, d = _u(rng, 1.5, 1.7), _u(rng, 0.7, 0.8)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, 0.55)], False)
    if kind == "shower":
        s = _u(rng, 0.8, 1.0)
        return _Piece(kind, s, s, [(-s / 2, s / 2, 0, s, 0, 2.0)], True)
    if kind == "cabinet":
        w, d, h = _u(rng, 0.4, 0.6), _u(rng, 0.3, 0.4), _u(rng, 1.6, 1.9)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], True)
    if kind == "side_table":
        w, d, h = _u(rng, 0.4, 0.6), _u(rng, 0.4, 0.6), _u(rng, 0.45, 0.75)
        return _Piece(kind, w, d, _table_parts(w, d, h, leg=0.04, top=0.03), False)
    if kind == "stool":
        s = _u(rng, 0.35, 0.42)
        return _Piece(kind, s, s, [(-s / 2, s / 2, 0, s, 0, _u(rng, 0.6, 0.75))], False)
    if kind == "coffee_table":
        w, d, h = _u(rng, 0.9, 1.2), _u(rng, 0.5, 0.7), _u(rng, 0.4, 0.48)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)] if rng.random() < 0.5 else _table_parts(w, d, h), False)
    if kind == "dining_set":
        w, d = _u(rng, 1.2, 1.8), _u(rng, 0.8, 0.95)
        cs = 0.45
        parts = [(x0, x1, y0 + cs + 0.05, y1 + cs + 0.05, z0, z1) for (x0, x1, y0, y1, z0, z1) in _table_parts(w, d, 0.75)]
        n_side = 2 if w > 1.4 else 1
        xs = [(-w / 4), (w / 4)] if n_side == 2 else [0.0]
        total = d + 2 * cs + 0.1
        for x in xs:
            # chairs on both long sides, backs outward
            for (x0, x1, y0, y1, z0, z1) in _chair_parts(cs):
                parts.append((x + x0, x + x1, y0, y1, z0, z1))
                parts.append((x + x0, x + x1, total - y1, total - y0, z0, z1))
        return _Piece(kind, w, total, parts, False)
    raise ValueError(kind)


# (kind, probability, placement) per room type, in placement order
_ROOM_FURNITURE = {
    "Bedroom": [("bed", 1.0, "wall"), ("wardrobe", 0.8, "wall"), ("nightstand", 0.7, "wall"), ("desk", 0.5, "wall"),
                ("dresser", 0.4, "wall"), ("bookshelf", 0.4, "wall"), ("plant", 0.3, "wall"), ("armchair", 0.2, "wall")],
    "LivingRoom": [("sofa", 1.0, "wall"), ("tv_stand", 0.9, "wall"), ("coffee_table", 0.7, "middle"),
                   ("bookshelf", 0.6, "wall"), ("armchair", 0.6, "wall"), ("floor_lamp", 0.5, "wall"),
                   ("dining_set", 0.3, "middle"), ("plant", 0.5, "wall"), ("cabinet", 0.3, "wall")],
    "Kitchen": [("counter", 1.0, "wall"), ("fridge", 0.9, "wall"), ("dining_set", 0.6, "middle"),
                ("counter", 0.5, "wall"), ("pantry", 0.4, "wall"), ("plant", 0.2, "wall")],
    "Bathroom": [("toilet", 1.0, "wall"), ("vanity", 0.9, "wall"), ("bathtub", 0.5, "wall"), ("shower", 0.4, "wall"),
                 ("cabinet", 0.3, "wall")],
}
# extra clutter drawn (with repeats) until the room's object target is met
_ROOM_EXTRAS = {
    "Bedroom": ["plant", "bookshelf", "armchair", "dresser", "cabinet", "floor_lamp", "side_table"],
    "LivingRoom": ["armchair", "plant", "bookshelf", "side_table", "floor_lamp", "cabinet", "sofa", "tv_stand"],
    "Kitchen": ["counter", "side_table", "plant", "pantry", "cabinet", "stool"],
    "Bathroom": ["cabinet", "plant", "side_table"],
}


# ---------------------------------------------------------------------------------------------------------------
# The generator
# ---------------------------------------------------------------------------------------------------------------


def _rng_for(program: str, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(seed) >> 32,
                                                         zlib.crc32(program.encode())]))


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


def generate_apartment(program: str, seed: int, config: Optional[ApartmentConfig] = None) -> SceneGeometry:
    """One procedural apartment of ``program`` (see :data:`PROGRAMS`), deterministic in ``(program, seed)``."""
    if program not in PROGRAMS:
        raise ValueError(f"unknown program {program!r}; valid: {sorted(PROGRAMS)}")
    cfg = config or ApartmentConfig()
    rng = _rng_for(program, seed)
    children = PROGRAMS[program]
    leaves = _leaves(children)
    n_rooms = len(leaves)

    # 1-2. boundary and floor plan (retry with fresh boundaries in the rare case the growth fails)
    for _attempt in range(20):
        inside = _interior_boundary(n_rooms, rng)
        plan = _plan(inside, children, rng, cfg.floorplan_candidates)
        if plan is not None:
            break
    else:  # pragma: no cover - practically unreachable
        raise RuntimeError(f"floor plan failed for {program} seed {seed}")
    parts = plan[0]
    grid = np.full(inside.shape, -1, np.int32)
    room_leaf: list[_Leaf] = []
    for r, (leaf, m) in enumerate(parts):
        grid[m] = r
        room_leaf.append(leaf)
    used_i = np.flatnonzero((grid >= 0).any(1))
    used_j = np.flatnonzero((grid >= 0).any(0))
    grid = np.ascontiguousarray(grid[used_i[0] : used_i[-1] + 1, used_j[0] : used_j[-1] + 1])
    nx, ny = grid.shape
    # meta-room membership: leaves listed in tree order, siblings of a private bathroom = same parent
    parent_of = _parent_ids(children)
    # ``parts`` come out in tree order too, so index r matches _leaves order
    room_types = [lf.room_type for lf in room_leaf]

    s = _u(rng, *cfg.cell_scale_range)
    t = cfg.wall_thickness_m
    H = cfg.ceiling_height_range[0] + (cfg.ceiling_height_range[1] - cfg.ceiling_height_range[0]) * float(rng.beta(1.5, 3.0))
    off = np.array([nx * s / 2.0, ny * s / 2.0])  # centre the footprint

    # 3. connections
    edges = _shared_edges(grid)
    adj = {k: v for k, v in edges.items() if k[0] >= 0}
    connections: dict = {}  # (a, b) -> "open" | "wide" | "door"

    def public(r):
        return room_types[r] in PUBLIC_TYPES

    for (a, b) in sorted(adj):
        ta, tb = room_types[a], room_types[b]
        if {ta, tb} == {"Kitchen", "LivingRoom"}:
            connections[(a, b)] = "open" if rng.random() < 0.5 else "wide"
        elif public(a) and public(b):
            connections[(a, b)] = "wide" if rng.random() < 0.5 else "door"
    for r in range(n_rooms):
        if room_types[r] == "Bathroom":
            nbrs = [p for p in adj if r in p]
            if not nbrs:
                continue
            other = lambda p: p[0] if p[1] == r else p[1]  # noqa: E731

            def pref(p):
                o = other(p)
                same_meta = parent_of[o] == parent_of[r]
                score = (2 if (same_meta and room_leaf[r].private) else 0) + (1 if public(o) or room_types[o] == "Bedroom" else 0)
                return score - (3 if room_types[o] == "Bathroom" else 0)

            best = max(pref(p) for p in nbrs)
            cands = [p for p in nbrs if pref(p) == best]
            connections[cands[int(rng.integers(len(cands)))]] = "door"
        elif room_types[r] == "Bedroom":
            cands = [p for p in adj if r in p and public(p[0] if p[1] == r else p[1])]
            if cands:
                connections[cands[int(rng.integers(len(cands)))]] = "door"
    uf = _UF(n_rooms)
    for (a, b) in connections:
        uf.union(a, b)
    door_count = {r: 0 for r in range(n_rooms)}
    for (a, b) in connections:
        door_count[a] += 1
        door_count[b] += 1
    while len({uf.find(r) for r in range(n_rooms)}) > 1:
        cands = [p for p in adj if uf.find(p[0]) != uf.find(p[1])]

        def cost(p):
            c = 0.0
            for r in p:
                if room_types[r] == "Bathroom":
                    c += 2.0 + door_count[r]
                elif not public(r):
                    c += 0.5
            return c

        best = min(cost(p) for p in cands)
        cands = [p for p in cands if cost(p) == best]
        p = cands[int(rng.integers(len(cands)))]
        connections[p] = "door"
        door_count[p[0]] += 1
        door_count[p[1]] += 1
        uf.union(*p)

    # door holes: unit edge -> (u0, u1, height) along the edge, metres from the edge start
    open_edges = set()
    holes: dict = {}
    doors_meta = []
    for (a, b), kind in sorted(connections.items()):
        shared = sorted(adj[(a, b)])
        if kind == "open":
            open_edges.update(shared)
            doors_meta.append({"rooms": [a, b], "kind": "open"})
            continue
        e = shared[int(rng.integers(len(shared)))]
        margin = t / 2 + 0.12
        wr = cfg.wide_opening_width_range if kind == "wide" else cfg.door_width_range
        w = min(_u(rng, *wr), s - 2 * margin)
        c = _u(rng, margin + w / 2, s - margin - w / 2)
        h = _u(rng, *cfg.door_height_range) + (0.1 if kind == "wide" else 0.0)
        h = min(h, H - 0.2)
        holes[e] = (c - w / 2, c + w / 2, h)
        ax, i, j = e
        if ax == "x":
            cxy = (i * s, j * s + c)
        else:
            cxy = (i * s + c, j * s)
        doors_meta.append({"rooms": [a, b], "kind": kind, "axis": ax, "width": w, "height": h,
                           "centre": [cxy[0] - off[0], cxy[1] - off[1]]})

    boxes: list = []
    kinds: list = []

    def add(x0, x1, y0, y1, z0, z1, kind):
        boxes.append(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2))
        kinds.append(kind)

    # 4. walls: merge unit wall edges per line into runs, split at holes
    wall_edges = set()
    for (a, b), lst in edges.items():
        for e in lst:
            if e not in open_edges:
                wall_edges.add(e)
    for ax in ("x", "y"):
        lines: dict = {}
        for (a_, i, j) in wall_edges:
            if a_ != ax:
                continue
            line, pos = (i, j) if ax == "x" else (j, i)
            lines.setdefault(line, []).append(pos)
        for line in sorted(lines):
            pos = sorted(lines[line])
            runs = []
            start = prev = pos[0]
            for p in pos[1:]:
                if p != prev + 1:
                    runs.append((start, prev + 1))
                    start = p
                prev = p
            runs.append((start, prev + 1))
            L = line * s
            for (p0, p1) in runs:
                cuts = []
                for p in range(p0, p1):
                    e = (ax, line, p) if ax == "x" else (ax, p, line)
                    if e in holes:
                        u0, u1, h = holes[e]
                        cuts.append((p * s + u0, p * s + u1, h))
                a0 = p0 * s - t / 2
                pieces = []
                for (c0, c1, h) in cuts:
                    pieces.append((a0, c0, 0.0, H))
                    pieces.append((c0, c1, h, H))
                    a0 = c1
                pieces.append((a0, p1 * s + t / 2, 0.0, H))
                for (q0, q1, z0, z1) in pieces:
                    if q1 - q0 <= 1e-6 or z1 - z0 <= 1e-6:
                        continue
                    if ax == "x":
                        add(L - t / 2, L + t / 2, q0, q1, z0, z1, "wall")
                    else:
                        add(q0, q1, L - t / 2, L + t / 2, z0, z1, "wall")

    # 5. floor and ceiling slabs over the footprint (+ half a wall thickness so exterior walls sit on them)
    footprint_rects = []
    for (i0, i1, j0, j1) in _rects_of_mask(grid >= 0):
        x0, x1, y0, y1 = i0 * s, i1 * s, j0 * s, j1 * s
        footprint_rects.append([x0 - off[0], y0 - off[1], x1 - off[0], y1 - off[1]])
        add(x0 - t / 2, x1 + t / 2, y0 - t / 2, y1 + t / 2, -cfg.slab_thickness_m, 0.0, "floor")
        add(x0 - t / 2, x1 + t / 2, y0 - t / 2, y1 + t / 2, H, H + cfg.slab_thickness_m, "ceiling")

    # 6. furniture
    rooms_meta = []
    n_furniture = 0
    for r in range(n_rooms):
        m = grid == r
        rects = [[i0 * s - off[0], j0 * s - off[1], i1 * s - off[0], j1 * s - off[1]] for (i0, i1, j0, j1) in _rects_of_mask(m)]
        rooms_meta.append({"id": r, "type": room_types[r], "rects": rects, "area_m2": float(m.sum() * s * s),
                           "cells": [[int(i), int(j)] for i, j in np.argwhere(m)]})
        if cfg.furniture:
            placed = _furnish_room(r, grid, s, t, room_types[r], wall_edges, holes, open_edges, rng, cfg)
            for (x0, x1, y0, y1, z0, z1) in placed:
                add(x0, x1, y0, y1, z0, z1, "furniture")
            n_furniture += len(placed)

    arr = np.asarray(boxes, np.float64)
    arr[:, 0] -= off[0]
    arr[:, 1] -= off[1]
    arr = arr.astype(np.float32)
    lo = (arr[:, :3] - arr[:, 3:]).min(0)
    hi = (arr[:, :3] + arr[:, 3:]).max(0)
    meta = {
        "source": "procedural",
        "program": program,
        "seed": int(seed),
        "num_rooms": n_rooms,
        "room_types": room_types,
        "rooms": rooms_meta,
        "doors": doors_meta,
        "ceiling_height_m": float(H),
        "cell_scale_m": float(s),
        "wall_thickness_m": float(t),
        "floor_area_m2": float((grid >= 0).sum() * s * s),
        "footprint_rects": footprint_rects,
        "grid_shape": [int(nx), int(ny)],
        "grid_origin_xy": [float(-off[0]), float(-off[1])],
        "num_furniture_boxes": int(n_furniture),
    }
    return SceneGeometry(name=scene_name(program, seed), boxes=arr, box_kinds=kinds,
                         bounds=np.stack([lo, hi]).astype(np.float32), metadata=meta)


def _parent_ids(children, parent=-1, counter=None) -> list[int]:
    """For every leaf in tree order, an id of its parent meta room (-1 = top level)."""
    if counter is None:
        counter = [0]
    out = []
    for c in children:
        if isinstance(c, _Leaf):
            out.append(parent)
        else:
            counter[0] += 1
            out.extend(_parent_ids(c.children, counter[0], counter))
    return out


# ---------------------------------------------------------------------------------------------------------------
# furniture placement on a fine per-room grid
# ---------------------------------------------------------------------------------------------------------------

_RES = 0.05


def _furnish_room(r, grid, s, t, room_type, wall_edges, holes, open_edges, rng, cfg) -> list:
    m = grid == r
    idx = np.argwhere(m)
    (ci0, cj0), (ci1, cj1) = idx.min(0), idx.max(0) + 1
    ox, oy = ci0 * s, cj0 * s
    nxf = int(np.ceil((ci1 - ci0) * s / _RES))
    nyf = int(np.ceil((cj1 - cj0) * s / _RES))
    xc = ox + (np.arange(nxf) + 0.5) * _RES
    yc = oy + (np.arange(nyf) + 0.5) * _RES
    gpad = np.pad(grid == r, 1, constant_values=False)  # coarse membership, padded: index -1 -> row 0

    def in_room(dx, dy):
        """(nxf, nyf): is (fine centre + (dx, dy)) inside room r (separable lookup)."""
        i = np.clip(np.floor((xc + dx) / s).astype(np.int64) + 1, 0, gpad.shape[0] - 1)
        j = np.clip(np.floor((yc + dy) / s).astype(np.int64) + 1, 0, gpad.shape[1] - 1)
        return gpad[i[:, None], j[None, :]]

    g_free = t / 2 + 0.005
    g = t / 2 + 0.06  # back of a wall piece: 0.06 m off the wall face, clear of the free-mask margin
    free = np.ones((nxf, nyf), bool)
    for dx in (-g_free, 0.0, g_free):
        for dy in (-g_free, 0.0, g_free):
            free &= in_room(dx, dy)
    room_free = free.copy()
    # what the ground truth will call navigable near walls: wall half thickness + drone radius + raster slack
    g_nav = t / 2 + 0.25
    nav_free = np.ones((nxf, nyf), bool)
    for dx in (-g_nav, 0.0, g_nav):
        for dy in (-g_nav, 0.0, g_nav):
            nav_free &= in_room(dx, dy)
    keep = np.zeros_like(free)  # door approaches and open-plan edges
    approach_cells = []

    def rect_slice(x0, x1, y0, y1):
        i0 = max(0, int(np.floor((x0 - ox) / _RES)))
        i1 = min(nxf, int(np.ceil((x1 - ox) / _RES)))
        j0 = max(0, int(np.floor((y0 - oy) / _RES)))
        j1 = min(nyf, int(np.ceil((y1 - oy) / _RES)))
        return slice(i0, max(i0, i1)), slice(j0, max(j0, j1))

    # room boundary edges: (axis, line, pos, inward normal)
    wall_sides = []
    for (i, j) in idx:
        for (dx, dy) in _DIRS:
            ni, nj = i + dx, j + dy
            outside = not (0 <= ni < grid.shape[0] and 0 <= nj < grid.shape[1]) or grid[ni, nj] != r
            if not outside:
                continue
            if dx:
                e = ("x", int(i + (dx > 0)), int(j))
            else:
                e = ("y", int(i), int(j + (dy > 0)))
            normal = (-dx, -dy)
            if e in open_edges:
                # keep a strip along open-plan edges clear
                if dx:
                    xl = e[1] * s
                    sl = rect_slice(xl - 0.6, xl + 0.6, j * s, (j + 1) * s)
                else:
                    yl = e[2] * s
                    sl = rect_slice(i * s, (i + 1) * s, yl - 0.6, yl + 0.6)
                keep[sl] = True
                approach_cells.append(sl)
                continue
            if e in holes:
                u0, u1, _h = holes[e]
                if dx:
                    xl = e[1] * s
                    sl = rect_slice(xl - 0.95, xl + 0.95, j * s + u0 - 0.15, j * s + u1 + 0.15)
                else:
                    yl = e[2] * s
                    sl = rect_slice(i * s + u0 - 0.15, i * s + u1 + 0.15, yl - 0.95, yl + 0.95)
                keep[sl] = True
                approach_cells.append(sl)
            wall_sides.append((e, normal))
    wall_sides.sort()
    placeable = free & ~keep
    furn = np.zeros_like(free)
    tall_block = np.zeros_like(free)
    area_budget = cfg.max_footprint_fraction * float(m.sum() * s * s)
    used = 0.0
    room_area = float(m.sum() * s * s)
    max_objects = int(np.clip(round(room_area / 3.0 * _u(rng, 0.8, 1.2)), 3, 14))
    out = []
    n_obj = 0
    plan = [(k, p, w) for (k, p, w) in _ROOM_FURNITURE[room_type]]
    extras = _ROOM_EXTRAS[room_type]
    plan += [(extras[int(rng.integers(len(extras)))], 1.0, "wall") for _ in range(max_objects)]
    for kind, prob, where in plan:
        if n_obj >= max_objects:
            break
        if rng.random() > prob:
            continue
        piece = _make_piece(kind, rng)
        if used + piece.w * piece.d > area_budget:
            continue
        for _try in range(24):
            if where == "wall":
                if not wall_sides:
                    break
                (ax, li, lj), (nxn, nyn) = wall_sides[int(rng.integers(len(wall_sides)))]
                if ax == "x":
                    line = li * s
                    a0, a1 = lj * s, (lj + 1) * s
                else:
                    line = lj * s
                    a0, a1 = li * s, (li + 1) * s
                mode = rng.random()
                if mode < 0.25:
                    ca = a0 + g + piece.w / 2
                elif mode < 0.5:
                    ca = a1 - g - piece.w / 2
                else:
                    ca = _u(rng, a0, a1)
                face = line + g * (nxn if ax == "x" else nyn)
                # local -> world: along axis tangent, depth along the inward normal
                if ax == "x":
                    P = np.array([face, ca])
                    nvec = np.array([nxn, 0.0])
                    tvec = np.array([0.0, 1.0])
                else:
                    P = np.array([ca, face])
                    nvec = np.array([0.0, nyn])
                    tvec = np.array([1.0, 0.0])
            else:
                if rng.random() < 0.5:
                    tvec, nvec = np.array([1.0, 0.0]), np.array([0.0, 1.0])
                else:
                    tvec, nvec = np.array([0.0, 1.0]), np.array([1.0, 0.0])
                P = np.array([_u(rng, ox, ox + nxf * _RES), _u(rng, oy, oy + nyf * _RES)]) - nvec * piece.d / 2
            wb = []
            for (x0, x1, y0, y1, z0, z1) in piece.parts:
                c0 = P + x0 * tvec + y0 * nvec
                c1 = P + x1 * tvec + y1 * nvec
                lo = np.minimum(c0, c1)
                hi = np.maximum(c0, c1)
                wb.append((lo[0], hi[0], lo[1], hi[1], z0, z1))
            fb = np.array(wb)
            fx0, fx1 = fb[:, 0].min(), fb[:, 1].max()
            fy0, fy1 = fb[:, 2].min(), fb[:, 3].max()
            clear = 0.5 if where == "middle" else 0.0
            sl = rect_slice(fx0 - clear, fx1 + clear, fy0 - clear, fy1 + clear)
            if sl[0].stop - sl[0].start <= 0 or sl[1].stop - sl[1].start <= 0:
                continue
            fs = rect_slice(fx0, fx1, fy0, fy1)
            if fx0 < ox or fy0 < oy or fx1 > ox + nxf * _RES or fy1 > oy + nyf * _RES:
                continue
            if not placeable[fs].all() or furn[sl].any():
                continue
            if where == "middle" and not room_free[sl].all():
                continue
            if piece.tall:
                tb = tall_block.copy()
                tb[rect_slice(fx0 - 0.25, fx1 + 0.25, fy0 - 0.25, fy1 + 0.25)] = True
                nav = nav_free & ~tb
                lab, _n = ndimage.label(nav)
                ids = set()
                ok = True
                for a_sl in approach_cells:
                    v = lab[a_sl][nav[a_sl]]
                    if v.size == 0:
                        ok = False
                        break
                    ids.update(np.unique(v).tolist())
                if not ok or len(ids) > 1:
                    continue
                if approach_cells and nav.sum() > 0:
                    main = lab == next(iter(ids))
                    if main.sum() < 0.93 * nav.sum():
                        continue
                tall_block = tb
            furn[rect_slice(fx0 - 0.05, fx1 + 0.05, fy0 - 0.05, fy1 + 0.05)] = True
            used += piece.w * piece.d
            out.extend(wb)
            n_obj += 1
            break
    return out
