"""Walls as centre-line segments at any angle, with openings, turned into boxes.

A wall runs from ``a`` to ``b`` (local xy, metres) with a thickness; openings are intervals of the distance
along it, each up to a top height (a lintel closes the wall above; a top at or over the wall height leaves a
full-height gap). Ends are extended by ``extend`` so that corners close.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from gleam_ms.scene_builders.oriented_boxes import OrientedBoxes

__all__ = ["Opening", "WallSegment", "add_wall", "junctions_on"]


@dataclass
class Opening:
    """A hole in a wall: ``u0 .. u1`` metres from the wall's start, from the floor up to ``top``."""

    u0: float
    u1: float
    top: float


@dataclass
class WallSegment:
    a: tuple
    b: tuple
    thickness: float
    exterior: bool = False
    extend: float = 0.0
    """Metres added beyond both ends (half a thickness closes a right-angled corner)."""
    openings: list = field(default_factory=list)
    height: Optional[float] = None
    """Top of the wall; None: up to the ceiling (partitions may stop below it)."""

    @property
    def length(self) -> float:
        return float(math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1]))

    @property
    def direction(self) -> np.ndarray:
        d = np.subtract(self.b, self.a, dtype=np.float64)
        return d / max(np.linalg.norm(d), 1e-12)

    def point(self, u: float) -> np.ndarray:
        return np.asarray(self.a, np.float64) + u * self.direction

    @property
    def axis_aligned(self) -> bool:
        return abs(self.a[0] - self.b[0]) < 1e-9 or abs(self.a[1] - self.b[1]) < 1e-9


def add_wall(wall: WallSegment, height: float, out: OrientedBoxes, kind: str = "wall") -> None:
    """Boxes of ``wall`` from the floor to ``height``: pieces between the openings and a lintel over each."""
    yaw = math.atan2(wall.b[1] - wall.a[1], wall.b[0] - wall.a[0])
    height = height if wall.height is None else min(height, wall.height)
    pieces = []
    start = -wall.extend
    for op in sorted(wall.openings, key=lambda o: o.u0):
        pieces.append((start, op.u0, 0.0, height))
        pieces.append((op.u0, op.u1, min(op.top, height), height))
        start = op.u1
    pieces.append((start, wall.length + wall.extend, 0.0, height))
    for (u0, u1, z0, z1) in pieces:
        if u1 - u0 > 1e-6 and z1 - z0 > 1e-6:
            cx, cy = wall.point((u0 + u1) / 2)
            out.add_turned(float(cx), float(cy), u1 - u0, wall.thickness, z0, z1, yaw, kind)


def junctions_on(wall: WallSegment, others: list) -> list[tuple[float, float]]:
    """(distance along ``wall``, half thickness of the other wall) where another wall's centre line touches it."""
    out = []
    p0, d = np.asarray(wall.a, np.float64), wall.direction
    n = np.array([-d[1], d[0]])
    for o in others:
        if o is wall:
            continue
        for end in (o.a, o.b):
            rel = np.subtract(end, p0)
            if abs(rel @ n) <= wall.thickness / 2 + 1e-6 and -1e-6 <= rel @ d <= wall.length + 1e-6:
                out.append((float(rel @ d), o.thickness / 2))
    return out
