"""The building shell as boxes: walls on the room boundaries (split around door holes) and the floor/ceiling slabs.

Boxes are world extents (x0, x1, y0, y1, z0, z1, kind) in the uncentred grid frame (cell (i, j) spans
[i, i+1) * s by [j, j+1) * s).
"""

from __future__ import annotations

import numpy as np

from gleam_ms.scene_builders.floorplan import _rects_of_mask


def _wall_edges(edges: dict, open_edges: set) -> set:
    """Unit edges between different rooms (or the outside) that get a wall: all but the open-plan ones."""
    wall_edges = set()
    for (a, b), lst in edges.items():
        for e in lst:
            if e not in open_edges:
                wall_edges.add(e)
    return wall_edges


def _wall_boxes(wall_edges: set, holes: dict, s: float, t: float, H: float) -> list:
    """Walls of thickness ``t`` centred on the edges: unit edges merged per line into runs, split at door holes
    with a lintel above each."""
    out = []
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
                        out.append((L - t / 2, L + t / 2, q0, q1, z0, z1, "wall"))
                    else:
                        out.append((q0, q1, L - t / 2, L + t / 2, z0, z1, "wall"))
    return out


def _slab_boxes(grid: np.ndarray, s: float, t: float, H: float, slab_thickness: float) -> list:
    """Floor (top at z = 0) and ceiling (bottom at ``H``) per footprint rectangle, so cut corners stay outside.
    Half a wall thickness wider than the footprint, so exterior walls sit on them."""
    out = []
    for (i0, i1, j0, j1) in _rects_of_mask(grid >= 0):
        x0, x1, y0, y1 = i0 * s, i1 * s, j0 * s, j1 * s
        out.append((x0 - t / 2, x1 + t / 2, y0 - t / 2, y1 + t / 2, -slab_thickness, 0.0, "floor"))
        out.append((x0 - t / 2, x1 + t / 2, y0 - t / 2, y1 + t / 2, H, H + slab_thickness, "ceiling"))
    return out
