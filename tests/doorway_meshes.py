"""Synthetic homes of the kind that broke FBE on real meshes: tight doorways, door frames, open doors, no ceiling,
window openings and an open side to a yard.

Every builder returns a ``trimesh.Trimesh`` (Z up, metres), walls as solid boxes merged into one triangle soup,
coordinates off the 0.1 m grid. A doorway of width ``w`` is the *clear* width between its jambs.
"""

from __future__ import annotations

import numpy as np
import trimesh

WALL_HEIGHT = 2.0
WALL_THICKNESS = 0.12


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    return mesh


def _wall_with_doors(y: float, x0: float, x1: float, doors, jamb: float = 0.07, leaf: bool = True) -> list:
    """A wall along x at ``y`` with doorways ``doors`` = [(centre_x, clear_width)]: jambs that stand 3 cm proud
    of the wall faces on both sides of each opening, and an open door leaf swung into the +y side."""
    t, h = WALL_THICKNESS, WALL_HEIGHT
    parts, start = [], x0
    for centre, width in sorted(doors):
        a, b = centre - width / 2 - jamb, centre + width / 2 + jamb
        parts.append(_box((start, y - t / 2, 0), (a, y + t / 2, h)))
        parts.append(_box((a, y - t / 2 - 0.03, 0), (a + jamb, y + t / 2 + 0.03, h)))
        parts.append(_box((b - jamb, y - t / 2 - 0.03, 0), (b, y + t / 2 + 0.03, h)))
        if leaf:  # 4 cm leaf, hinged at the far jamb, open at 90 degrees
            parts.append(_box((b - jamb - 0.04, y + t / 2 + 0.03, 0), (b - jamb, y + t / 2 + 0.03 + width, h)))
        start = b
    parts.append(_box((start, y - t / 2, 0), (x1, y + t / 2, h)))
    return parts


def _outer_walls(x0, y0, x1, y1) -> list:
    t, h = WALL_THICKNESS, WALL_HEIGHT
    return [_box((x0, y0, 0), (x1, y0 + t, h)), _box((x0, y1 - t, 0), (x1, y1, h)),
            _box((x0, y0, 0), (x0 + t, y1, h)), _box((x1 - t, y0, 0), (x1, y1, h))]


ROOM_DEPTH = 2.187
"""How far the room centres returned by :func:`doorway_row` lie behind the door wall."""
DOOR_WIDTHS = (0.5, 0.6, 0.7, 0.9)
"""Clear widths of the doorways in :func:`doorway_row`, one room each."""


def doorway_row(angle_deg: float = 0.0) -> tuple[trimesh.Trimesh, list]:
    """A corridor (y < 0) and four rooms behind it (y > 0), one per doorway width of :data:`DOOR_WIDTHS`, each with
    a screen behind its door, no ceiling. With ``angle_deg`` the whole house is turned about z, so that the doorways cross the map grid at an
    angle. Returns the mesh and, per room, its centre (x, y) in the mesh's frame."""
    x0, x1, y0, y1 = -6.013, 6.087, -1.537, 3.263
    room_width = (x1 - x0) / len(DOOR_WIDTHS)
    parts = [_box((x0, y0, -0.05), (x1, y1, 0.0))] + _outer_walls(x0, y0, x1, y1)
    centres = [x0 + room_width * (k + 0.5) for k in range(len(DOOR_WIDTHS))]
    parts += _wall_with_doors(0.013, x0, x1, list(zip(centres, DOOR_WIDTHS)))
    for k in range(1, len(DOOR_WIDTHS)):  # walls between the rooms
        x = x0 + room_width * k
        parts.append(_box((x - WALL_THICKNESS / 2, 0.0, 0), (x + WALL_THICKNESS / 2, y1, WALL_HEIGHT)))
    for c in centres:  # a screen behind each door: the room can be mapped only from inside it
        parts.append(_box((c - 0.85, 0.75, 0), (c + 0.85, 0.85, WALL_HEIGHT)))
    parts.append(_box((centres[1] - 0.4, 2.2, 0), (centres[1] + 0.5, 3.1, 0.8)))  # a table below the band
    mesh = trimesh.util.concatenate(parts)
    rooms = [(c, 0.013 + ROOM_DEPTH) for c in centres]  # behind the screens
    if angle_deg:
        turn = trimesh.transformations.rotation_matrix(np.radians(angle_deg), (0, 0, 1))
        mesh.apply_transform(turn)
        rooms = [tuple((turn[:2, :2] @ np.asarray(r)).tolist()) for r in rooms]
    return mesh, rooms


def open_house() -> trimesh.Trimesh:
    """A ceiling-less 7-room house (15 x 11 m): glassless windows (sill 0.9 m, head 2.1 m) in three exterior walls,
    a 4.5 m open side, 0.9 m interior doors, and a yard with a shed, posts and a garden wall inside the mesh's
    bounds but without a floor."""
    h, t = 2.4, 0.2
    x0, y0, x1, y1 = -7.46, -5.53, 7.54, 5.47
    parts = [_box((x0, y0, -0.05), (x1, y1, 0.0))]

    def wall(lo, hi, windows=(), axis=0):
        lo, hi, start = list(lo), list(hi), lo[axis]
        for centre, width in sorted(windows):
            a, b = centre - width / 2, centre + width / 2
            for z0, z1, s, e in ((lo[2], hi[2], start, a), (lo[2], 0.9, a, b), (2.1, hi[2], a, b)):
                low, high = lo.copy(), hi.copy()
                low[axis], high[axis], low[2], high[2] = s, e, z0, z1
                parts.append(_box(low, high))
            start = b
        low = lo.copy()
        low[axis] = start
        parts.append(_box(low, hi))

    wall((x0, y0, 0), (x1, y0 + t, h), [(-4.0, 1.2), (0.5, 1.5), (5.0, 1.2)], axis=0)
    wall((x0, y1 - t, 0), (x1, y1, h), [(-5.0, 1.4), (2.0, 1.4)], axis=0)
    wall((x0, y0, 0), (x0 + t, y1, h), [(0.0, 1.2)], axis=1)
    parts += [_box((x1 - t, y0, 0), (x1, -2.0, h)), _box((x1 - t, 2.5, 0), (x1, y1, h))]  # the open side
    for x, doors in ((-3.0, (-3.0, 3.0)), (2.0, (-1.0, 3.5))):
        start = y0
        for c in doors + (None,):
            end = y1 if c is None else c - 0.45
            parts.append(_box((x - 0.06, start, 0), (x + 0.06, end, h)))
            start = end if c is None else c + 0.45
    for y, xa, xb, door in ((0.2, x0, -3.0, -5.0), (-1.5, -3.0, 2.0, -0.5), (1.8, -3.0, 2.0, 0.5), (-2.5, 2.0, x1, 4.5)):
        parts += [_box((xa, y - 0.06, 0), (door - 0.45, y + 0.06, h)), _box((door + 0.45, y - 0.06, 0), (xb, y + 0.06, h))]
    parts += [_box((-7.0, -5.0, 0), (-6.0, -4.0, 0.75)), _box((-1.0, 3.5, 0), (0.5, 5.0, 1.9)),
              _box((3.0, 3.0, 0), (4.5, 4.0, 0.8))]
    parts += [_box((11.0, -4.0, 0), (14.0, -1.0, 2.5)), _box((10.0, 4.0, 0), (10.3, 4.3, 2.0)),
              _box((13.0, 5.5, 0), (13.3, 5.8, 2.0)), _box((15.5, -8.0, 0), (15.8, 8.0, 1.8)),
              _box((x0, -8.0, 0), (15.8, -7.7, 1.8)), _box((x0, 7.7, 0), (15.8, 8.0, 1.8))]
    return trimesh.util.concatenate(parts)


def write(mesh: trimesh.Trimesh, folder, name: str) -> str:
    """Write ``mesh`` as ``folder/name.ply`` and return the path."""
    path = f"{folder}/{name}.ply"
    mesh.export(path)
    return path
