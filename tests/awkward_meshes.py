"""Synthetic indoor meshes of the kinds users bring, none of them shaped like our procedural houses.

Every builder returns a ``trimesh.Trimesh`` (Z up, metres). Coordinates are deliberately off the 0.1 m cell
grid; walls are solid boxes (or a rotated box) merged into one triangle soup, as exports of CAD worlds are.
"""

from __future__ import annotations

import numpy as np
import trimesh


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    return mesh


def _rotated_wall(centre_xy, length, thickness, height, yaw) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(length, thickness, height))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(yaw, (0, 0, 1)))
    mesh.apply_translation((centre_xy[0], centre_xy[1], height / 2))
    return mesh


def _merge(parts) -> trimesh.Trimesh:
    return trimesh.util.concatenate(parts)


def _walls_with_gaps(x0, y0, x1, y1, thickness, height, gaps) -> list:
    """Four walls of a rectangle (outer faces on the rectangle), each split around ``gaps``:
    a list of (side, centre, width) with side in 'south' 'north' 'west' 'east'."""
    parts = []
    sides = {
        "south": ((x0, x1), lambda a, b: ((a, y0, 0), (b, y0 + thickness, height))),
        "north": ((x0, x1), lambda a, b: ((a, y1 - thickness, 0), (b, y1, height))),
        "west": ((y0, y1), lambda a, b: ((x0, a, 0), (x0 + thickness, b, height))),
        "east": ((y0, y1), lambda a, b: ((x1 - thickness, a, 0), (x1, b, height))),
    }
    for side, ((lo, hi), corners) in sides.items():
        cuts = sorted((c - w / 2, c + w / 2) for s, c, w in gaps if s == side)
        start = lo
        for a, b in cuts + [(hi, hi)]:
            if a - start > 1e-6:
                parts.append(_box(*corners(start, a)))
            start = b
    return parts


def furnished_house_overhanging_ceiling() -> trimesh.Trimesh:
    """A 9.3 x 6.7 m single-storey house: 0.33 m exterior walls off the grid, a ceiling slab and a floor that
    overhang the walls by 0.6 m, an interior wall with a door, one wall at 30 degrees, a shelf and a wardrobe at
    flight height, a table and a bed below it."""
    x0, y0, x1, y1, h = -4.637, -3.313, 4.663, 3.387, 2.62
    parts = _walls_with_gaps(x0, y0, x1, y1, 0.33, h, gaps=[])
    parts += [_box((x0 - 0.6, y0 - 0.6, -0.08), (x1 + 0.6, y1 + 0.6, 0.0)),        # floor slab, overhanging
              _box((x0 - 0.6, y0 - 0.6, h), (x1 + 0.6, y1 + 0.6, h + 0.15))]      # ceiling slab, overhanging
    parts += [_box((0.217, y0 + 0.3, 0), (0.337, -0.513, h)),                       # interior wall, door above y=-0.5
              _box((0.217, 0.437, 0), (0.337, y1 - 0.3, h))]
    parts.append(_rotated_wall((2.6, 1.5), 2.2, 0.12, h, np.radians(30)))          # angled partition
    parts += [_box((x0 + 0.33, 1.05, 0), (x0 + 0.77, 2.43, 1.93)),                  # shelf against the west wall
              _box((3.41, y0 + 0.33, 0), (4.33, y0 + 0.95, 2.1)),                   # wardrobe in a corner
              _box((-2.3, -1.2, 0.72), (-1.1, -0.4, 0.77)),                         # table top below the band
              _box((-2.25, -1.15, 0), (-2.2, -1.1, 0.72)),                          # one of its legs
              _box((1.0, 1.2, 0), (3.0, 2.8, 0.55))]                                # bed
    return _merge(parts)


def walls_only_open_house() -> trimesh.Trimesh:
    """Five rooms of 2 m walls, no ceiling, three 0.8 m door gaps to the outside; the floor is the footprint."""
    x0, y0, x1, y1, h = -5.03, -4.07, 5.03, 4.07, 2.0
    parts = _walls_with_gaps(x0, y0, x1, y1, 0.15, h,
                             gaps=[("south", -2.5, 0.8), ("east", 1.5, 0.8), ("north", 3.2, 0.8)])
    parts.append(_box((x0, y0, -0.05), (x1, y1, 0.0)))
    # interior walls: a corridor along x, three rooms south of it, two north, doors 0.9 m
    parts += [_box((x0, -0.67, 0), (-3.2, -0.55, h)), _box((-2.3, -0.67, 0), (0.4, -0.55, h)),
              _box((1.3, -0.67, 0), (x1, -0.55, h)),
              _box((x0, 0.83, 0), (-0.9, 0.95, h)), _box((0.0, 0.83, 0), (x1, 0.95, h)),
              _box((-1.73, y0, 0), (-1.61, -0.67, h)), _box((1.91, y0, 0), (2.03, -0.67, h)),
              _box((0.47, 0.95, 0), (0.59, y1, h))]
    parts.append(_box((-4.2, 2.1, 0), (-3.3, 3.0, 1.8)))                             # a cabinet at flight height
    return _merge(parts)


def office_floor_with_pockets() -> trimesh.Trimesh:
    """A 24.4 x 18.2 m office floor, no ceiling, three open entrances, offices off a corridor, two sealed
    rooms without doors, hollow columns and a closed service shaft."""
    x0, y0, x1, y1, h = -12.21, -9.13, 12.19, 9.07, 3.0
    parts = _walls_with_gaps(x0, y0, x1, y1, 0.25, h,
                             gaps=[("west", 0.0, 1.6), ("east", -4.0, 1.4), ("south", 6.0, 2.0)])
    parts.append(_box((x0, y0, -0.1), (x1, y1, 0.0)))
    # offices along the north wall, doors of 1 m onto the corridor at y = 3.93
    for k, xa in enumerate(np.arange(x0 + 0.25, x1 - 4.0, 4.07)):
        parts.append(_box((xa + 3.95, 3.93, 0), (xa + 4.07, y1, h)))                 # partition between offices
        parts += [_box((xa, 3.81, 0), (xa + 1.4, 3.93, h)), _box((xa + 2.4, 3.81, 0), (xa + 4.07, 3.93, h))]
    # two sealed rooms (no door at all) in the open-plan south half
    for cx, cy in ((-6.0, -5.0), (3.0, -6.0)):
        parts += _walls_with_gaps(cx - 1.27, cy - 1.03, cx + 1.27, cy + 1.03, 0.12, h, gaps=[])
    # hollow columns (thin shells): their insides are sealed pockets
    for cx in (-9.0, -3.0, 7.5):
        parts += _walls_with_gaps(cx - 0.31, -0.61, cx + 0.31, 0.01, 0.05, h, gaps=[])
    # desks below the band, a tall storage unit at flight height
    parts += [_box((-10.5, -7.0, 0.7), (-9.0, -6.2, 0.75)), _box((8.0, -8.5, 0), (10.0, -8.0, 2.0))]
    return _merge(parts)


def outward_normal_box_room() -> trimesh.Trimesh:
    """One 5.1 x 3.9 x 2.7 m room that is just a closed box: every normal faces out of the room."""
    return _box((-2.53, -1.97, 0.0), (2.57, 1.93, 2.7))


ALL = {
    "furnished_house": furnished_house_overhanging_ceiling,
    "walls_only_open": walls_only_open_house,
    "office_pockets": office_floor_with_pockets,
    "outward_box_room": outward_normal_box_room,
}


def write_mesh(name: str, folder) -> str:
    """Export the mesh ``name`` of :data:`ALL` as PLY into ``folder``; returns the path."""
    path = f"{folder}/{name}.ply"
    ALL[name]().export(path)
    return path
