"""Open-plan houses: a cut-corner footprint split recursively at arbitrary positions (no grid).

Each split of a region puts a wall across it with one connection between its two halves, so every room is
reachable: a door, a wide opening, or (open plan) no wall at all. The largest room may get a free-standing
partition at an angle.
"""

from __future__ import annotations

import math

import numpy as np

from gleam_ms.scene_builders.diverse_plan import (FloorPlan, Room, clip_to_footprint, cut_corner_footprint,
                                                  exterior_walls, opening_record, place_opening)
from gleam_ms.scene_builders.procedural_rng import _u
from gleam_ms.scene_builders.wall_segments import WallSegment

__all__ = ["house_plan", "split_rooms"]

MIN_ROOM_M = 2.4


def split_rooms(rect: tuple, n_rooms: int, rng: np.random.Generator) -> tuple[list, list]:
    """Split ``rect`` into up to ``n_rooms`` rectangles: (leaf rects, splits as (axis, coord, lo, hi, left ids,
    right ids)) in split order."""
    leaves = [rect]
    splits = []
    members = {0: [0]}
    for _ in range(n_rooms - 1):
        order = np.argsort([-(r[2] - r[0]) * (r[3] - r[1]) for r in leaves])
        for k in order:
            x0, y0, x1, y1 = leaves[k]
            axis = 0 if (x1 - x0) >= (y1 - y0) else 1
            lo, hi = (x0, x1) if axis == 0 else (y0, y1)
            if hi - lo < 2 * MIN_ROOM_M:
                continue
            c = lo + (hi - lo) * _u(rng, 0.35, 0.65)
            c = min(max(c, lo + MIN_ROOM_M), hi - MIN_ROOM_M)
            a, b = ((x0, y0, c, y1), (c, y0, x1, y1)) if axis == 0 else ((x0, y0, x1, c), (x0, c, x1, y1))
            leaves[k] = a
            leaves.append(b)
            extent = (y0, y1) if axis == 0 else (x0, x1)
            splits.append((axis, c, extent[0], extent[1], k, len(leaves) - 1))
            break
        else:
            break
    return leaves, splits


def house_plan(rng: np.random.Generator, area_range=(50.0, 190.0)) -> FloorPlan:
    """A house of 3-8 rooms whose first split is often open plan (see the module doc)."""
    area = _u(rng, *area_range)
    aspect = _u(rng, 1.0, 1.8)
    w, d = math.sqrt(area * aspect), math.sqrt(area / aspect)
    t_ext, t_int = _u(rng, 0.08, 0.4), _u(rng, 0.08, 0.4)
    H = _u(rng, 2.2, 4.0)
    door_top = min(_u(rng, 2.0, 2.3), H - 0.1)
    max_leg = min(3.0, w / 4, d / 4)
    cuts = [(_u(rng, 1.2, max_leg) if rng.random() < 0.3 and max_leg > 1.2 else 0.0) for _ in range(4)]
    footprint = cut_corner_footprint(w, d, cuts)
    walls = exterior_walls(footprint, t_ext)
    n_rooms = int(np.clip(round(area / _u(rng, 16.0, 28.0)), 3, 8))
    leaves, splits = split_rooms((-w / 2, -d / 2, w / 2, d / 2), n_rooms, rng)
    rooms = [Room(r, "room") for r in leaves]

    split_walls = []
    for si, (axis, c, lo, hi, ka, kb) in enumerate(splits):
        a, b = ((c, lo), (c, hi)) if axis == 0 else ((lo, c), (hi, c))
        clipped = clip_to_footprint(a, b, footprint)
        if clipped is None:
            continue
        kind = "open" if si == 0 and rng.random() < 0.5 else ("wide" if rng.random() < 0.3 else "door")
        wall = WallSegment(clipped[0], clipped[1], t_int, extend=t_int / 2)
        split_walls.append((wall, kind, ka, kb))
    all_walls = walls + [sw[0] for sw in split_walls]
    doors = []
    kept = list(walls)
    # Openings after all walls exist, so that they keep clear of every junction. Later splits are inside
    # earlier halves, so a wall's two sides are connected below it either way.
    for wall, kind, ka, kb in split_walls:
        if kind == "open":
            doors.append({"centre": [float(v) for v in wall.point(wall.length / 2)], "width": wall.length,
                          "height": H, "kind": "open"})
            continue
        width = _u(rng, 1.4, min(3.0, wall.length - 0.6)) if kind == "wide" and wall.length > 2.2 else _u(rng, 0.85, 1.05)
        top = H if kind == "wide" and rng.random() < 0.5 else door_top
        op = place_opening(wall, (0.0, wall.length), width, top, all_walls, rng)
        if op is None:  # no room beside the junctions for a wide one: fall back to a door
            op = place_opening(wall, (0.0, wall.length), 0.85, door_top, all_walls, rng, margin=0.1)
        if op is None:
            raise RuntimeError("no space for a door in a split wall")
        wall.openings.append(op)
        doors.append(opening_record(wall, op, "wide" if op.u1 - op.u0 > 1.2 else "door"))
        kept.append(wall)
    for door in doors:
        for room in rooms:
            x0, y0, x1, y1 = room.rect
            cx, cy = door["centre"]
            if x0 - 0.5 <= cx <= x1 + 0.5 and y0 - 0.5 <= cy <= y1 + 0.5 and door["kind"] != "open":
                room.door_points.append((cx, cy))
    order = np.argsort([-r.area for r in rooms])
    kinds = ["living", "kitchen"] + ["bedroom"] * max(0, len(rooms) - 3) + ["study"]
    for k, r in zip(order, kinds):
        rooms[k].kind = r
    _add_partition(rooms[order[0]], kept, t_int, H, rng)
    return FloorPlan(footprint=footprint, walls=kept, rooms=rooms, ceiling_height=H, interior_thickness=t_int,
                     exterior_thickness=t_ext, doors=doors)


def _add_partition(room: Room, walls: list, thickness: float, H: float, rng: np.random.Generator) -> None:
    """A free-standing wall at an angle in a big room, its ends >= 1.2 m from the room's walls."""
    x0, y0, x1, y1 = room.rect
    span = min(x1 - x0, y1 - y0)
    if room.area < 20.0 or span < 4.6 or rng.random() < 0.4:
        return
    length = _u(rng, 1.2, span - 3.4)
    yaw = math.radians(_u(rng, 20.0, 70.0) + 90.0 * int(rng.integers(4)))
    cx, cy = (x0 + x1) / 2 + _u(rng, -0.3, 0.3), (y0 + y1) / 2 + _u(rng, -0.3, 0.3)
    half = np.array([math.cos(yaw), math.sin(yaw)]) * length / 2
    top = H if rng.random() < 0.5 else min(H, _u(rng, 1.9, 2.4))
    wall = WallSegment((cx - half[0], cy - half[1]), (cx + half[0], cy + half[1]), thickness, height=top)
    walls.append(wall)
