"""The floor plan shared by the diverse layout families: footprint, walls, rooms, doors, exterior gaps.

Everything is in the house's own frame (xy centred on the footprint). The footprint is a convex polygon: a
rectangle whose corners may be cut at an angle, so the cut walls are angled. Rooms are axis-aligned rectangles
(the part outside a cut corner is not floor space; furniture checks the polygon). Interior walls may sit
anywhere (no grid) and free-standing partitions at any angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from gleam_ms.scene_builders.wall_segments import Opening, WallSegment, junctions_on

__all__ = ["Room", "FloorPlan", "cut_corner_footprint", "exterior_walls", "place_opening", "clip_to_footprint",
           "inside_footprint"]


@dataclass
class Room:
    rect: tuple
    """(x0, y0, x1, y1) between wall centre lines."""
    kind: str
    door_points: list = field(default_factory=list)
    """(x, y) centres of the openings into this room (kept clear of furniture)."""

    @property
    def area(self) -> float:
        x0, y0, x1, y1 = self.rect
        return (x1 - x0) * (y1 - y0)


@dataclass
class FloorPlan:
    footprint: np.ndarray
    """(P, 2) convex polygon, counter-clockwise, on the exterior walls' centre lines."""
    walls: list
    rooms: list
    ceiling_height: float
    interior_thickness: float
    exterior_thickness: float
    doors: list = field(default_factory=list)
    """Dicts: centre (x, y), width, height, kind ("door", "wide", "open")."""
    exterior_gaps: list = field(default_factory=list)
    """Dicts: centre (x, y), width, height, outward normal (x, y): the deliberate openings to the outside."""


def cut_corner_footprint(w: float, d: float, cuts: list) -> np.ndarray:
    """Rectangle ``w`` x ``d`` centred at 0 with corner k (0: -x-y, 1: +x-y, 2: +x+y, 3: -x+y) cut by legs
    ``cuts[k]`` (0 for a square corner): a counter-clockwise convex polygon."""
    corners = [(-w / 2, -d / 2), (w / 2, -d / 2), (w / 2, d / 2), (-w / 2, d / 2)]
    pts = []
    for k, (cx, cy) in enumerate(corners):
        leg = cuts[k]
        if leg <= 0:
            pts.append((cx, cy))
            continue
        prev_c, next_c = corners[k - 1], corners[(k + 1) % 4]
        to_prev = np.subtract(prev_c, (cx, cy)) / np.linalg.norm(np.subtract(prev_c, (cx, cy)))
        to_next = np.subtract(next_c, (cx, cy)) / np.linalg.norm(np.subtract(next_c, (cx, cy)))
        pts.append(tuple(np.add((cx, cy), leg * to_prev)))
        pts.append(tuple(np.add((cx, cy), leg * to_next)))
    return np.asarray(pts, np.float64)


def exterior_walls(footprint: np.ndarray, thickness: float) -> list[WallSegment]:
    """One wall per polygon edge; ends extended by a full thickness (the footprint is convex, so the excess
    sticks out of the building, never into it)."""
    n = len(footprint)
    return [WallSegment(tuple(footprint[k]), tuple(footprint[(k + 1) % n]), thickness, exterior=True,
                        extend=thickness) for k in range(n)]


def inside_footprint(footprint: np.ndarray, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: points at least ``margin`` inside the convex counter-clockwise polygon."""
    xy = np.atleast_2d(np.asarray(xy, np.float64))
    ok = np.ones(len(xy), bool)
    for k in range(len(footprint)):
        a, b = footprint[k], footprint[(k + 1) % len(footprint)]
        e = (b - a) / np.linalg.norm(b - a)
        inward = np.array([-e[1], e[0]])
        ok &= (xy - a) @ inward >= margin
    return ok


def clip_to_footprint(a: tuple, b: tuple, footprint: np.ndarray) -> Optional[tuple]:
    """The part of segment a-b inside the convex footprint (None if none)."""
    p, d = np.asarray(a, np.float64), np.subtract(b, a, dtype=np.float64)
    t0, t1 = 0.0, 1.0
    for k in range(len(footprint)):
        q, r = footprint[k], footprint[(k + 1) % len(footprint)]
        e = r - q
        inward = np.array([-e[1], e[0]])
        num, den = (p - q) @ inward, d @ inward
        if abs(den) < 1e-12:
            if num < 0:
                return None
            continue
        t = -num / den
        if den > 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
    if t1 - t0 < 1e-6:
        return None
    return tuple(p + t0 * d), tuple(p + t1 * d)


def place_opening(wall: WallSegment, u_range: tuple, width: float, top: float, walls: list,
                  rng: np.random.Generator, margin: float = 0.15) -> Optional[Opening]:
    """An opening of ``width`` in ``wall`` within ``u_range`` (distances along it), clear of the walls that meet
    it (their half thickness plus ``margin``) and of its ends; None if it does not fit."""
    lo, hi = max(u_range[0], 0.0), min(u_range[1], wall.length)
    blocked = [(u - h - margin, u + h + margin) for u, h in junctions_on(wall, walls)]
    blocked += [(-1e9, margin), (wall.length - margin, 1e9)]
    blocked += [(o.u0 - margin, o.u1 + margin) for o in wall.openings]
    # free intervals of [lo, hi] minus the blocked ones
    free = [(lo, hi)]
    for (b0, b1) in blocked:
        free = [piece for (f0, f1) in free for piece in ((f0, min(f1, b0)), (max(f0, b1), f1)) if piece[1] > piece[0]]
    fits = [(f0, f1) for (f0, f1) in free if f1 - f0 >= width]
    if not fits:
        return None
    f0, f1 = fits[int(rng.integers(len(fits)))]
    u0 = float(rng.uniform(f0, f1 - width))
    return Opening(u0, u0 + width, top)


def opening_record(wall: WallSegment, op: Opening, kind: str) -> dict:
    centre = wall.point((op.u0 + op.u1) / 2)
    d = wall.direction
    return {"centre": [float(centre[0]), float(centre[1])], "width": float(op.u1 - op.u0),
            "height": float(op.top), "kind": kind, "normal": [float(d[1]), float(-d[0])],
            "angle_deg": float(math.degrees(math.atan2(d[1], d[0])))}
