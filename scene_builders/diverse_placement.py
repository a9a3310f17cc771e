"""Placing the diverse families' furniture: against walls, in corners, in the middle, hanging from the ceiling.

Rules: inside the room and the footprint polygon, clear of the room's openings (0.9 m), of other pieces, and of
the furniture budget (35 % of the room's floor). A piece that reaches the flight band is only kept if, in a
0.1 m raster of what the band holds (grown by the drone radius and a margin), the room's openings stay in one
free component and no more than 0.3 m^2 of the room is cut off.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from gleam_ms.scene_builders.diverse_furniture import PIECES, ROOM_PIECES, Piece, hanging_lamp
from gleam_ms.scene_builders.diverse_plan import FloorPlan, Room, inside_footprint
from gleam_ms.scene_builders.oriented_boxes import OrientedBoxes
from gleam_ms.scene_builders.procedural_rng import _u

__all__ = ["furnish", "BandRaster"]

BAND = (1.4, 1.6)
CLEARANCE_M = 0.2  # drone radius 0.1 m plus a margin
DOOR_CLEARANCE_M = 0.9
BUDGET = 0.35
TRIES = 14


class BandRaster:
    """0.1 m cells over the house; True where the band holds something within ``CLEARANCE_M``."""

    def __init__(self, footprint: np.ndarray, cell: float = 0.1):
        self.cell = cell
        lo, hi = footprint.min(0) - 0.5, footprint.max(0) + 0.5
        self.origin = lo
        self.shape = tuple(int(v) for v in np.ceil((hi - lo) / cell))
        cx = lo[0] + (np.arange(self.shape[0]) + 0.5) * cell
        cy = lo[1] + (np.arange(self.shape[1]) + 0.5) * cell
        self.cx, self.cy = cx, cy
        xy = np.stack(np.meshgrid(cx, cy, indexing="ij"), -1).reshape(-1, 2)
        self.blocked = ~inside_footprint(footprint, xy).reshape(self.shape)

    def cell_of(self, xy) -> tuple[int, int]:
        i, j = np.floor((np.asarray(xy, np.float64) - self.origin) / self.cell).astype(int)
        return int(np.clip(i, 0, self.shape[0] - 1)), int(np.clip(j, 0, self.shape[1] - 1))

    def marks(self, rows: np.ndarray) -> np.ndarray:
        """Cells within ``CLEARANCE_M`` of the rows (K, 7) that cross the band."""
        out = np.zeros(self.shape, bool)
        for (x, y, z, hx, hy, hz, yaw) in rows:
            if z + hz <= BAND[0] or z - hz >= BAND[1]:
                continue
            c, s = math.cos(yaw), math.sin(yaw)
            rx = abs(c) * hx + abs(s) * hy + CLEARANCE_M
            ry = abs(s) * hx + abs(c) * hy + CLEARANCE_M
            i0, i1 = np.searchsorted(self.cx, [x - rx, x + rx])
            j0, j1 = np.searchsorted(self.cy, [y - ry, y + ry])
            if i0 >= i1 or j0 >= j1:
                continue
            dx, dy = self.cx[i0:i1, None] - x, self.cy[None, j0:j1] - y
            u, v = c * dx + s * dy, -s * dx + c * dy
            out[i0:i1, j0:j1] |= (np.abs(u) <= hx + CLEARANCE_M) & (np.abs(v) <= hy + CLEARANCE_M)
        return out


def _turn(parts: list, k: int, x: float, y: float) -> OrientedBoxes:
    """Parts turned by k quarter turns about the piece centre and moved to (x, y)."""
    out = OrientedBoxes()
    for p in parts:
        if p[0] == "turned":
            _, cx, cy, length, width, z0, z1, yaw = p
            for _ in range(k):
                cx, cy = -cy, cx
            out.add_turned(x + cx, y + cy, length, width, z0, z1, yaw + k * math.pi / 2, "furniture")
            continue
        x0, x1, y0, y1, z0, z1 = p
        for _ in range(k):
            x0, x1, y0, y1 = -y1, -y0, x0, x1
        out.add(x + x0, x + x1, y + y0, y + y1, z0, z1, "furniture")
    return out


def _candidate(piece: Piece, room: Room, half_wall: float, rng: np.random.Generator):
    """(x, y, quarter turns, back point) of a random pose of ``piece`` in ``room``, or None if it cannot fit."""
    x0, y0, x1, y1 = room.rect
    ix0, iy0, ix1, iy1 = x0 + half_wall, y0 + half_wall, x1 - half_wall, y1 - half_wall
    if piece.placement in ("centre", "hanging"):
        if ix1 - ix0 < piece.w + 1.0 or iy1 - iy0 < piece.d + 1.0:
            return None
        k = int(rng.integers(2))
        w, d = (piece.w, piece.d) if k == 0 else (piece.d, piece.w)
        x = (ix0 + ix1) / 2 + _u(rng, -0.35, 0.35) * max(ix1 - ix0 - w - 1.0, 0)
        y = (iy0 + iy1) / 2 + _u(rng, -0.35, 0.35) * max(iy1 - iy0 - d - 1.0, 0)
        return x, y, k, None
    side = int(rng.integers(4))
    k = side  # the piece's back (-y) turned towards that side
    w, d = (piece.w, piece.d) if k % 2 == 0 else (piece.d, piece.w)
    if ix1 - ix0 < w + 0.05 or iy1 - iy0 < d + 0.05:
        return None
    if piece.placement == "corner":
        x = ix0 + w / 2 + 0.03 if rng.random() < 0.5 else ix1 - w / 2 - 0.03
        y = iy0 + d / 2 + 0.03 if rng.random() < 0.5 else iy1 - d / 2 - 0.03
        return x, y, k, None
    along_x = side in (0, 2)
    if along_x:
        x = _u(rng, ix0 + w / 2, ix1 - w / 2)
        y = iy0 + d / 2 + 0.01 if side == 0 else iy1 - d / 2 - 0.01
        back = (x, y0 if side == 0 else y1)
    else:
        y = _u(rng, iy0 + d / 2, iy1 - d / 2)
        x = ix1 - w / 2 - 0.01 if side == 1 else ix0 + w / 2 + 0.01
        back = (x1 if side == 1 else x0, y)
    return x, y, k, back


def _rect_of(piece: Piece, x: float, y: float, k: int) -> tuple:
    w, d = (piece.w, piece.d) if k % 2 == 0 else (piece.d, piece.w)
    return (x - w / 2, y - d / 2, x + w / 2, y + d / 2)


def _rect_distance(rect: tuple, p) -> float:
    dx = max(rect[0] - p[0], 0.0, p[0] - rect[2])
    dy = max(rect[1] - p[1], 0.0, p[1] - rect[3])
    return math.hypot(dx, dy)


def _overlaps(a: tuple, b: tuple, gap: float = 0.05) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _room_pieces(room: Room, plan: FloorPlan, with_ceiling: bool, rng: np.random.Generator) -> list[Piece]:
    names = list(ROOM_PIECES.get(room.kind, ROOM_PIECES["room"]))
    if room.kind in ("hall", "office", "ward", "corridor"):
        names = names * max(1, int(room.area // 30))
    out = []
    for n in names:
        if n == "hanging_lamp":
            if with_ceiling:
                out.append(hanging_lamp(rng, plan.ceiling_height))
        else:
            out.append(PIECES[n](rng))
    return out


def _cut_off_cells(free: np.ndarray, seeds: list) -> tuple[bool, int]:
    """(all seeds in one component, free cells outside that component)."""
    labels, _ = ndimage.label(free)
    ids = {int(labels[s]) for s in seeds}
    if 0 in ids or len(ids) > 1:
        return False, int(free.sum())
    if not ids:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        ids = {int(np.argmax(sizes))} if len(sizes) > 1 else set()
    main = np.isin(labels, list(ids))
    return True, int((free & ~main).sum())


def furnish(plan: FloorPlan, walls: OrientedBoxes, with_ceiling: bool, rng: np.random.Generator) -> OrientedBoxes:
    """Furniture for every room of ``plan`` (``walls``: the plan's wall boxes, for the band raster)."""
    raster = BandRaster(plan.footprint)
    raster.blocked |= raster.marks(walls.array())
    half_wall = max(plan.interior_thickness, plan.exterior_thickness) / 2 + 0.02
    out = OrientedBoxes()
    for room in plan.rooms:
        x0, y0, x1, y1 = room.rect
        i0, j0 = raster.cell_of((x0 - 0.3, y0 - 0.3))
        i1, j1 = raster.cell_of((x1 + 0.3, y1 + 0.3))
        window = (slice(i0, i1 + 1), slice(j0, j1 + 1))
        seeds = [tuple(np.subtract(raster.cell_of(p), (i0, j0))) for p in room.door_points]
        inside_room = np.zeros(raster.shape, bool)
        inside_room[raster.cell_of((x0, y0))[0]:raster.cell_of((x1, y1))[0] + 1,
                    raster.cell_of((x0, y0))[1]:raster.cell_of((x1, y1))[1] + 1] = True
        ok, cut_off = _cut_off_cells(~raster.blocked[window] & inside_room[window] | _seed_mask(seeds, window), seeds)
        used_area, rects = 0.0, []
        for piece in _room_pieces(room, plan, with_ceiling, rng):
            for _ in range(TRIES):
                pose = _candidate(piece, room, half_wall, rng)
                if pose is None:
                    break
                x, y, k, back = pose
                rect = _rect_of(piece, x, y, k)
                corners = [(rect[0], rect[1]), (rect[2], rect[1]), (rect[2], rect[3]), (rect[0], rect[3])]
                if not inside_footprint(plan.footprint, corners, plan.exterior_thickness / 2 + 0.02).all():
                    continue
                if back is not None and not raster.blocked[raster.cell_of(back)]:
                    continue  # no wall behind it (an open-plan side)
                if any(_rect_distance(rect, p) < DOOR_CLEARANCE_M for p in room.door_points):
                    continue
                hanging = piece.placement == "hanging"
                if any(_overlaps(rect, r) and not (hanging and not tall) and not (h and piece.top <= 1.2)
                       for (r, tall, h) in rects):
                    continue
                area = 0.0 if hanging else (rect[2] - rect[0]) * (rect[3] - rect[1])
                if used_area + area > BUDGET * room.area:
                    continue
                boxes = _turn(piece.parts, k, x, y)
                marks = raster.marks(boxes.array())
                if marks.any():
                    free = ~(raster.blocked | marks)[window] & inside_room[window] | _seed_mask(seeds, window)
                    still, now_cut = _cut_off_cells(free, seeds)
                    if (ok and not still) or now_cut > cut_off + 30:
                        continue
                    raster.blocked |= marks
                    cut_off = now_cut
                rects.append((rect, piece.top > 1.2, hanging))
                used_area += area
                out.extend(boxes)
                break
    return out


def _seed_mask(seeds: list, window: tuple) -> np.ndarray:
    """The seed cells (openings lie on wall lines, outside the room rectangle) as a window-sized mask."""
    shape = (window[0].stop - window[0].start, window[1].stop - window[1].start)
    m = np.zeros(shape, bool)
    for s in seeds:
        if 0 <= s[0] < shape[0] and 0 <= s[1] < shape[1]:
            m[s] = True
    return m
