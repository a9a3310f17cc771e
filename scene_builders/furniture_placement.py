"""Furniture placement: fits catalogue pieces into one room on a fine grid, keeping doors reachable.

Wall pieces go against the room's walls, "middle" pieces (tables) into the room with clearance. Door
approaches and open-plan edges stay clear, a footprint budget keeps most of the floor free, and a piece that
reaches the flight-height band is only accepted if every door of the room stays reachable at flight height.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from gleam_ms.scene_builders.floorplan import _DIRS
from gleam_ms.scene_builders.furniture_catalog import _ROOM_EXTRAS, _ROOM_FURNITURE, _make_piece
from gleam_ms.scene_builders.procedural_rng import _u

_RES = 0.05
"""Edge of a cell of the per-room placement grid, metres."""


def _furnish_room(r, grid, s, t, room_type, wall_edges, holes, open_edges, rng, cfg) -> list:
    """Place furniture in room ``r``; returns its world boxes (x0, x1, y0, y1, z0, z1)."""
    m = grid == r
    idx = np.argwhere(m)
    (ci0, cj0), (ci1, cj1) = idx.min(0), idx.max(0) + 1
    ox, oy = ci0 * s, cj0 * s
    nxf = int(np.ceil((ci1 - ci0) * s / _RES))
    nyf = int(np.ceil((cj1 - cj0) * s / _RES))
    xc = ox + (np.arange(nxf) + 0.5) * _RES
    yc = oy + (np.arange(nyf) + 0.5) * _RES
    gpad = np.pad(grid == r, 1, constant_values=False)  # coarse membership, padded: index -1 -> row 0

    def in_room(dx, dy):
        """(nxf, nyf): is (fine centre + (dx, dy)) inside room r (separable lookup)."""
        i = np.clip(np.floor((xc + dx) / s).astype(np.int64) + 1, 0, gpad.shape[0] - 1)
        j = np.clip(np.floor((yc + dy) / s).astype(np.int64) + 1, 0, gpad.shape[1] - 1)
        return gpad[i[:, None], j[None, :]]

    g_free = t / 2 + 0.005
    g = t / 2 + 0.06  # back of a wall piece: 0.06 m off the wall face, clear of the free-mask margin
    free = np.ones((nxf, nyf), bool)
    for dx in (-g_free, 0.0, g_free):
        for dy in (-g_free, 0.0, g_free):
            free &= in_room(dx, dy)
    room_free = free.copy()
    # what the ground truth will call navigable near walls: wall half thickness + drone radius + raster slack
    g_nav = t / 2 + 0.25
    nav_free = np.ones((nxf, nyf), bool)
    for dx in (-g_nav, 0.0, g_nav):
        for dy in (-g_nav, 0.0, g_nav):
            nav_free &= in_room(dx, dy)
    keep = np.zeros_like(free)  # door approaches and open-plan edges
    approach_cells = []

    def rect_slice(x0, x1, y0, y1):
        i0 = max(0, int(np.floor((x0 - ox) / _RES)))
        i1 = min(nxf, int(np.ceil((x1 - ox) / _RES)))
        j0 = max(0, int(np.floor((y0 - oy) / _RES)))
        j1 = min(nyf, int(np.ceil((y1 - oy) / _RES)))
        return slice(i0, max(i0, i1)), slice(j0, max(j0, j1))

    # room boundary edges: (axis, line, pos, inward normal)
    wall_sides = []
    for (i, j) in idx:
        for (dx, dy) in _DIRS:
            ni, nj = i + dx, j + dy
            outside = not (0 <= ni < grid.shape[0] and 0 <= nj < grid.shape[1]) or grid[ni, nj] != r
            if not outside:
                continue
            if dx:
                e = ("x", int(i + (dx > 0)), int(j))
            else:
                e = ("y", int(i), int(j + (dy > 0)))
            normal = (-dx, -dy)
            if e in open_edges:
                # keep a strip along open-plan edges clear
                if dx:
                    xl = e[1] * s
                    sl = rect_slice(xl - 0.6, xl + 0.6, j * s, (j + 1) * s)
                else:
                    yl = e[2] * s
                    sl = rect_slice(i * s, (i + 1) * s, yl - 0.6, yl + 0.6)
                keep[sl] = True
                approach_cells.append(sl)
                continue
            if e in holes:
                u0, u1, _h = holes[e]
                if dx:
                    xl = e[1] * s
                    sl = rect_slice(xl - 0.95, xl + 0.95, j * s + u0 - 0.15, j * s + u1 + 0.15)
                else:
                    yl = e[2] * s
                    sl = rect_slice(i * s + u0 - 0.15, i * s + u1 + 0.15, yl - 0.95, yl + 0.95)
                keep[sl] = True
                approach_cells.append(sl)
            wall_sides.append((e, normal))
    wall_sides.sort()
    placeable = free & ~keep
    furn = np.zeros_like(free)
    tall_block = np.zeros_like(free)
    area_budget = cfg.max_footprint_fraction * float(m.sum() * s * s)
    used = 0.0
    room_area = float(m.sum() * s * s)
    max_objects = int(np.clip(round(room_area / 3.0 * _u(rng, 0.8, 1.2)), 3, 14))
    out = []
    n_obj = 0
    plan = [(k, p, w) for (k, p, w) in _ROOM_FURNITURE[room_type]]
    extras = _ROOM_EXTRAS[room_type]
    plan += [(extras[int(rng.integers(len(extras)))], 1.0, "wall") for _ in range(max_objects)]
    for kind, prob, where in plan:
        if n_obj >= max_objects:
            break
        if rng.random() > prob:
            continue
        piece = _make_piece(kind, rng)
        if used + piece.w * piece.d > area_budget:
            continue
        for _try in range(24):
            if where == "wall":
                if not wall_sides:
                    break
                (ax, li, lj), (nxn, nyn) = wall_sides[int(rng.integers(len(wall_sides)))]
                if ax == "x":
                    line = li * s
                    a0, a1 = lj * s, (lj + 1) * s
                else:
                    line = lj * s
                    a0, a1 = li * s, (li + 1) * s
                mode = rng.random()
                if mode < 0.25:
                    ca = a0 + g + piece.w / 2
                elif mode < 0.5:
                    ca = a1 - g - piece.w / 2
                else:
                    ca = _u(rng, a0, a1)
                face = line + g * (nxn if ax == "x" else nyn)
                # local -> world: along axis tangent, depth along the inward normal
                if ax == "x":
                    P = np.array([face, ca])
                    nvec = np.array([nxn, 0.0])
                    tvec = np.array([0.0, 1.0])
                else:
                    P = np.array([ca, face])
                    nvec = np.array([0.0, nyn])
                    tvec = np.array([1.0, 0.0])
            else:
                if rng.random() < 0.5:
                    tvec, nvec = np.array([1.0, 0.0]), np.array([0.0, 1.0])
                else:
                    tvec, nvec = np.array([0.0, 1.0]), np.array([1.0, 0.0])
                P = np.array([_u(rng, ox, ox + nxf * _RES), _u(rng, oy, oy + nyf * _RES)]) - nvec * piece.d / 2
            wb = []
            for (x0, x1, y0, y1, z0, z1) in piece.parts:
                c0 = P + x0 * tvec + y0 * nvec
                c1 = P + x1 * tvec + y1 * nvec
                lo = np.minimum(c0, c1)
                hi = np.maximum(c0, c1)
                wb.append((lo[0], hi[0], lo[1], hi[1], z0, z1))
            fb = np.array(wb)
            fx0, fx1 = fb[:, 0].min(), fb[:, 1].max()
            fy0, fy1 = fb[:, 2].min(), fb[:, 3].max()
            clear = 0.5 if where == "middle" else 0.0
            sl = rect_slice(fx0 - clear, fx1 + clear, fy0 - clear, fy1 + clear)
            if sl[0].stop - sl[0].start <= 0 or sl[1].stop - sl[1].start <= 0:
                continue
            fs = rect_slice(fx0, fx1, fy0, fy1)
            if fx0 < ox or fy0 < oy or fx1 > ox + nxf * _RES or fy1 > oy + nyf * _RES:
                continue
            if not placeable[fs].all() or furn[sl].any():
                continue
            if where == "middle" and not room_free[sl].all():
                continue
            if piece.tall:
                tb = tall_block.copy()
                tb[rect_slice(fx0 - 0.25, fx1 + 0.25, fy0 - 0.25, fy1 + 0.25)] = True
                nav = nav_free & ~tb
                lab, _n = ndimage.label(nav)
                ids = set()
                ok = True
                for a_sl in approach_cells:
                    v = lab[a_sl][nav[a_sl]]
                    if v.size == 0:
                        ok = False
                        break
                    ids.update(np.unique(v).tolist())
                if not ok or len(ids) > 1:
                    continue
                if approach_cells and nav.sum() > 0:
                    main = lab == next(iter(ids))
                    if main.sum() < 0.93 * nav.sum():
                        continue
                tall_block = tb
            furn[rect_slice(fx0 - 0.05, fx1 + 0.05, fy0 - 0.05, fy1 + 0.05)] = True
            used += piece.w * piece.d
            out.extend(wb)
            n_obj += 1
            break
    return out
