"""Doors: which adjacent rooms connect (open plan, wide opening or door) and where each door hole sits.

Kitchen-living pairs are open plan or a wide opening; public rooms connect to adjacent public rooms; a private
bathroom gets one door, from a room of its own meta room when possible; bedrooms connect to an adjacent public
room; a fix-up adds doors until every room is reachable. No exterior door: the building is closed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gleam_ms.scene_builders.procedural_rng import _u
from gleam_ms.scene_builders.room_programs import PUBLIC_TYPES, _Leaf

if TYPE_CHECKING:
    from gleam_ms.scene_builders.procedural import ApartmentConfig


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


def _choose_connections(adj: dict, room_types: list[str], room_leaf: list[_Leaf], parent_of: list[int],
                        rng: np.random.Generator) -> dict:
    """(a, b) -> "open" | "wide" | "door" for pairs of adjacent rooms; every room ends up reachable."""
    n_rooms = len(room_types)
    connections: dict = {}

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
    return connections


def _place_doors(connections: dict, adj: dict, s: float, t: float, H: float, off: np.ndarray,
                 rng: np.random.Generator, cfg: ApartmentConfig) -> tuple[set, dict, list]:
    """Door holes on one shared unit edge per connection (open plan: every shared edge stays open).

    Returns (open edges, holes: unit edge -> (u0, u1, height) along the edge in metres from its start,
    door metadata in world coordinates).
    """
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
    return open_edges, holes, doors_meta
