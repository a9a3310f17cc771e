"""Furniture and clutter of several primitives for the diverse families.

A piece is built in its own frame: footprint ``w`` x ``d`` centred at the origin, its back along -y (the side
that goes against a wall). Parts are axis-aligned boxes ``(x0, x1, y0, y1, z0, z1)`` or turned boxes
``("turned", cx, cy, length, width, z0, z1, yaw)`` (plant foliage). Pieces that reach into the flight band
(shelves, plants, lamps, hanging lamps, cabinets) are what makes the clutter at flight height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gleam_ms.scene_builders.procedural_rng import _u

__all__ = ["Piece", "PIECES", "ROOM_PIECES"]

LEG = 0.05


@dataclass
class Piece:
    name: str
    w: float
    d: float
    parts: list
    placement: str
    """"wall" (back against a wall), "centre", "corner" or "hanging" (from the ceiling, over free floor)."""

    @property
    def top(self) -> float:
        return max(p[5] if p[0] != "turned" else p[6] for p in self.parts)


def _legs(w, d, z1, inset=0.03):
    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * (w / 2 - inset - LEG / 2), sy * (d / 2 - inset - LEG / 2)
            out.append((cx - LEG / 2, cx + LEG / 2, cy - LEG / 2, cy + LEG / 2, 0.0, z1))
    return out


def table(rng, w=None, d=None) -> Piece:
    w = w or _u(rng, 0.9, 1.8)
    d = d or _u(rng, 0.6, 1.0)
    h = _u(rng, 0.7, 0.78)
    return Piece("table", w, d, _legs(w, d, h - 0.04) + [(-w / 2, w / 2, -d / 2, d / 2, h - 0.04, h)], "centre")


def chair_parts(cx: float, cy: float, facing: int, s: float = 0.45) -> list:
    """A chair of seat size ``s`` at (cx, cy) whose back is on side ``facing`` (-1: -y, +1: +y)."""
    parts = [(cx + a, cx + b, cy + c, cy + e, z0, z1) for (a, b, c, e, z0, z1) in _legs(s, s, 0.42)]
    parts.append((cx - s / 2, cx + s / 2, cy - s / 2, cy + s / 2, 0.42, 0.46))
    by = cy + facing * (s / 2 - 0.02)
    parts.append((cx - s / 2, cx + s / 2, by - 0.02, by + 0.02, 0.46, 0.92))
    return parts


def dining_set(rng) -> Piece:
    t = table(rng)
    n = max(1, int(t.w // 0.6))
    parts = list(t.parts)
    xs = (np.arange(n) - (n - 1) / 2) * (t.w / n)
    for x in xs:
        parts += chair_parts(float(x), -t.d / 2 - 0.3, -1)
        parts += chair_parts(float(x), t.d / 2 + 0.3, +1)
    return Piece("dining_set", t.w, t.d + 1.2, parts, "centre")


def desk_with_chair(rng) -> Piece:
    w, d, h = _u(rng, 1.1, 1.6), _u(rng, 0.6, 0.8), _u(rng, 0.72, 0.76)
    parts = _legs(w, d, h - 0.03) + [(-w / 2, w / 2, -d / 2, d / 2, h - 0.03, h)]
    parts.append((-0.25, 0.25, -d / 2 + 0.05, -d / 2 + 0.1, h, h + 0.4))  # a monitor, below the band
    parts += chair_parts(0.0, d / 2 + 0.25, +1)
    return Piece("desk", w, d + 0.75, parts, "wall")


def shelf(rng) -> Piece:
    w, d, h = _u(rng, 0.6, 1.4), _u(rng, 0.3, 0.45), _u(rng, 1.7, 2.2)
    parts = [(-w / 2, -w / 2 + 0.03, -d / 2, d / 2, 0.0, h), (w / 2 - 0.03, w / 2, -d / 2, d / 2, 0.0, h),
             (-w / 2, w / 2, -d / 2, -d / 2 + 0.02, 0.0, h)]
    for z in np.linspace(0.05, h - 0.03, int(h // 0.38) + 1):
        parts.append((-w / 2, w / 2, -d / 2, d / 2, float(z), float(z) + 0.03))
    return Piece("shelf", w, d, parts, "wall")


def cabinet(rng) -> Piece:
    w, d, h = _u(rng, 0.5, 1.6), _u(rng, 0.4, 0.65), _u(rng, 1.6, 2.2)
    return Piece("cabinet", w, d, [(-w / 2, w / 2, -d / 2, d / 2, 0.0, h)], "wall")


def counter_with_wall_units(rng) -> Piece:
    """A kitchen counter with cabinets hanging on the wall above it, through the flight band."""
    w = _u(rng, 1.6, 3.2)
    parts = [(-w / 2, w / 2, -0.3, 0.3, 0.0, 0.9), (-w / 2, w / 2, -0.3, 0.05, _u(rng, 1.35, 1.45), 2.1)]
    return Piece("counter", w, 0.6, parts, "wall")


def sofa(rng) -> Piece:
    w, d = _u(rng, 1.6, 2.4), _u(rng, 0.8, 0.95)
    parts = [(-w / 2, w / 2, -d / 2, d / 2, 0.1, 0.45), (-w / 2, w / 2, -d / 2, -d / 2 + 0.2, 0.45, 0.85),
             (-w / 2, -w / 2 + 0.18, -d / 2, d / 2, 0.45, 0.62), (w / 2 - 0.18, w / 2, -d / 2, d / 2, 0.45, 0.62)]
    return Piece("sofa", w, d, parts, "wall")


def bed(rng, hospital: bool = False) -> Piece:
    w, d = (_u(rng, 0.9, 1.0), 2.1) if hospital else (_u(rng, 0.9, 1.8), _u(rng, 1.95, 2.1))
    z = 0.6 if hospital else 0.45
    parts = _legs(w, d, z - 0.15) + [(-w / 2, w / 2, -d / 2, d / 2, z - 0.15, z),
                                     (-w / 2, w / 2, -d / 2, -d / 2 + 0.06, 0.0, _u(rng, 0.9, 1.2))]
    if hospital:
        parts += [(-w / 2, -w / 2 + 0.03, -0.5, 0.5, z, z + 0.3), (w / 2 - 0.03, w / 2, -0.5, 0.5, z, z + 0.3)]
    return Piece("bed", w, d, parts, "wall")


def plant(rng) -> Piece:
    pot, top = _u(rng, 0.3, 0.45), _u(rng, 1.3, 1.9)
    leaf = _u(rng, 0.5, 0.8)
    parts = [(-pot / 2, pot / 2, -pot / 2, pot / 2, 0.0, _u(rng, 0.3, 0.45))]
    parts.append((-0.02, 0.02, -0.02, 0.02, parts[0][5], top - 0.6))
    # foliage: boxes turned against each other, shrinking upwards
    for k, z0 in enumerate(np.linspace(top - 0.6, top - 0.2, 3)):
        size = leaf * (1.0 - 0.25 * k)
        parts.append(("turned", 0.0, 0.0, size, size, float(z0), float(z0) + 0.2 if k < 2 else top,
                      math.radians(45.0 * ((k + 1) % 2) + _u(rng, -10, 10))))
    return Piece("plant", leaf, leaf, parts, "corner")


def floor_lamp(rng) -> Piece:
    shade, bottom = _u(rng, 0.35, 0.5), _u(rng, 1.25, 1.38)
    parts = [(-0.15, 0.15, -0.15, 0.15, 0.0, 0.03), (-0.02, 0.02, -0.02, 0.02, 0.03, bottom),
             (-shade / 2, shade / 2, -shade / 2, shade / 2, bottom, max(bottom + 0.3, 1.65))]
    return Piece("floor_lamp", shade, shade, parts, "corner")


def hanging_lamp(rng, ceiling: float) -> Piece:
    """A shade hanging on a cord; the shade spans the flight band, the cord is above it."""
    shade, bottom = _u(rng, 0.3, 0.6), _u(rng, 1.25, 1.45)
    top = max(bottom + 0.3, 1.65)
    parts = [(-shade / 2, shade / 2, -shade / 2, shade / 2, bottom, top),
             (-0.02, 0.02, -0.02, 0.02, top, ceiling)]
    return Piece("hanging_lamp", shade, shade, parts, "hanging")


def coffee_table(rng) -> Piece:
    return table(rng, _u(rng, 0.8, 1.2), _u(rng, 0.5, 0.7))


PIECES = {"table": table, "dining_set": dining_set, "desk": desk_with_chair, "shelf": shelf, "cabinet": cabinet,
          "counter": counter_with_wall_units, "sofa": sofa, "bed": bed, "hospital_bed": lambda r: bed(r, True),
          "plant": plant, "floor_lamp": floor_lamp, "coffee_table": coffee_table}

ROOM_PIECES = {
    "living": ["sofa", "coffee_table", "shelf", "shelf", "plant", "plant", "floor_lamp", "hanging_lamp"],
    "kitchen": ["counter", "dining_set", "cabinet", "hanging_lamp", "plant"],
    "bedroom": ["bed", "cabinet", "shelf", "floor_lamp", "plant"],
    "study": ["desk", "shelf", "plant", "floor_lamp"],
    "room": ["shelf", "plant"],
    "office": ["desk", "desk", "shelf", "cabinet", "plant", "hanging_lamp"],
    "ward": ["hospital_bed", "hospital_bed", "cabinet", "plant"],
    "hall": ["dining_set", "dining_set", "dining_set", "shelf", "shelf", "plant", "plant", "hanging_lamp",
             "hanging_lamp"],
    "corridor": ["plant", "plant", "cabinet"],
}
"""What each room kind gets, in placement order (pieces that do not fit are skipped)."""
