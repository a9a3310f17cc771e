"""Corridors-and-rooms floors: offices (one corridor) and institutional floors (two corridors, 500-2,000 m^2).

The floor is a stack of bands along y: room bands and corridors running the full length. Room bands are cut
into rooms of drawn widths (no grid); a few become open zones (a wide opening or no wall to the corridor) or
halls. Every room opens onto a corridor; with two corridors, the middle band's first and last rooms open onto
both, so the corridors form a loop.
"""

from __future__ import annotations

import math

import numpy as np

from gleam_ms.scene_builders.diverse_plan import (FloorPlan, Room, clip_to_footprint, cut_corner_footprint,
                                                  exterior_walls, opening_record, place_opening)
from gleam_ms.scene_builders.procedural_rng import _u
from gleam_ms.scene_builders.wall_segments import WallSegment

__all__ = ["corridor_plan"]


def _room_widths(length: float, lo: float, hi: float, hall_p: float, rng: np.random.Generator) -> list[float]:
    """Widths summing to ``length``, each >= ``lo``: a remainder too narrow for a room joins the last one."""
    widths, left = [], length
    while left > 1e-9:
        w = _u(rng, 6.0, 14.0) if rng.random() < hall_p else _u(rng, lo, hi)
        if left - w < lo:
            w = left
        widths.append(w)
        left -= w
    return widths


def corridor_plan(rng: np.random.Generator, institutional: bool) -> FloorPlan:
    """An office floor (about 120-450 m^2) or, with ``institutional``, a two-corridor floor of 500-2,000 m^2."""
    t_ext, t_int = _u(rng, 0.08, 0.4), _u(rng, 0.08, 0.4)
    H = _u(rng, 2.4, 4.0) if institutional else _u(rng, 2.2, 3.6)
    door_top = min(_u(rng, 2.0, 2.3), H - 0.1)
    if institutional:
        bands = [("rooms", _u(rng, 4.0, 7.0)), ("corridor", _u(rng, 1.8, 3.2)), ("rooms", _u(rng, 5.0, 11.0)),
                 ("corridor", _u(rng, 1.8, 3.2)), ("rooms", _u(rng, 4.0, 7.0))]
        depth = sum(b[1] for b in bands)
        length = float(np.clip(_u(rng, 500.0, 2000.0) / depth, 20.0, 75.0))
        room_w, hall_p = (3.0, 7.0), 0.12
    else:
        bands = [("rooms", _u(rng, 3.0, 5.5)), ("corridor", _u(rng, 1.5, 2.6)), ("rooms", _u(rng, 3.0, 5.5))]
        depth = sum(b[1] for b in bands)
        length = _u(rng, 14.0, 32.0)
        room_w, hall_p = (2.6, 5.0), 0.08
    max_leg = min(2.5, bands[0][1] * 0.6, bands[-1][1] * 0.6)
    cuts = [(_u(rng, 1.0, max_leg) if rng.random() < 0.3 else 0.0) for _ in range(4)]
    footprint = cut_corner_footprint(length, depth, cuts)
    walls = exterior_walls(footprint, t_ext)
    x0, x1 = -length / 2, length / 2

    # band boundaries (long walls) and room divisions (short walls)
    y = -depth / 2
    band_rows, long_walls = [], []
    for k, (kind, size) in enumerate(bands):
        band_rows.append((kind, y, y + size))
        if k:
            seg = clip_to_footprint((x0, y), (x1, y), footprint)
            long_walls.append(WallSegment(seg[0], seg[1], t_int, extend=t_int / 2))
        y += size
    rooms, division_walls, plan_rooms = [], [], []
    for k, (kind, y0, y1) in enumerate(band_rows):
        if kind == "corridor":
            plan_rooms.append((Room((x0, y0, x1, y1), "corridor"), k))
            continue
        xs = np.cumsum([x0] + _room_widths(length, *room_w, hall_p, rng))
        xs[-1] = x1
        for i in range(len(xs) - 1):
            seg = clip_to_footprint((xs[i], y0), (xs[i], y1), footprint) if i else None
            if seg is not None:
                division_walls.append(WallSegment(seg[0], seg[1], t_int, extend=t_int / 2))
            w = xs[i + 1] - xs[i]
            kind_r = "hall" if w >= 6.0 else ("ward" if institutional and rng.random() < 0.3 else "office")
            plan_rooms.append((Room((xs[i], y0, xs[i + 1], y1), kind_r), k))
    all_walls = walls + long_walls + division_walls
    doors = []
    # long wall k-1 lies below band k: wall index of the boundary between band k and k+1 is k
    middle = [r for r, k in plan_rooms if k == 2 and band_rows[k][0] == "rooms" and institutional]
    for room, k in plan_rooms:
        if room.kind == "corridor":
            continue
        sides = []
        if k + 1 < len(band_rows) and band_rows[k + 1][0] == "corridor":
            sides.append(long_walls[k])
        if k > 0 and band_rows[k - 1][0] == "corridor":
            sides.append(long_walls[k - 1])
        if middle and (room is middle[0] or room is middle[-1]):
            chosen = sides  # the corridor loop
        else:
            chosen = [sides[int(rng.integers(len(sides)))]]
        for wall in chosen:
            u_lo = (room.rect[0] - wall.a[0]) if abs(wall.direction[0]) > 0.5 else 0.0
            u_range = (u_lo, u_lo + room.rect[2] - room.rect[0])
            wide = room.kind == "hall" or rng.random() < 0.15
            width = _u(rng, 1.4, min(3.5, u_range[1] - u_range[0] - 0.8)) if wide else _u(rng, 0.85, 1.05)
            top = H if wide and rng.random() < 0.5 else door_top
            op = place_opening(wall, u_range, width, top, all_walls, rng)
            if op is None:
                op = place_opening(wall, u_range, 0.85, door_top, all_walls, rng, margin=0.1)
            if op is None:
                raise RuntimeError("no space for an office door")
            wall.openings.append(op)
            rec = opening_record(wall, op, "wide" if op.u1 - op.u0 > 1.2 else "door")
            doors.append(rec)
            room.door_points.append(tuple(rec["centre"]))
        rooms.append(room)
    corridors = [r for r, _ in plan_rooms if r.kind == "corridor"]
    for c in corridors:
        cy0, cy1 = c.rect[1], c.rect[3]
        c.door_points = [tuple(d["centre"]) for d in doors if cy0 - 0.5 <= d["centre"][1] <= cy1 + 0.5]
    return FloorPlan(footprint=footprint, walls=walls + long_walls + division_walls, rooms=rooms + corridors,
                     ceiling_height=H, interior_thickness=t_int, exterior_thickness=t_ext, doors=doors)
