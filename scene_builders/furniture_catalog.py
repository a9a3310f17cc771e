"""Furniture catalogue: each piece kind as boxes in a local frame, and what each room type gets.

Local frame: x along the wall in [-w/2, w/2], y away from the wall in [0, d], z up; parts are
(x0, x1, y0, y1, z0, z1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gleam_ms.scene_builders.procedural_rng import _u


@dataclass
class _Piece:
    name: str
    w: float
    d: float
    parts: list
    tall: bool  # reaches the flight-height band


def _table_parts(w, d, h, leg=0.05, top=0.04):
    parts = [(-w / 2, w / 2, 0, d, h - top, h)]
    for sx in (-1, 1):
        for sy in (0, 1):
            x = sx * (w / 2 - leg)
            y = leg if sy == 0 else d - leg
            parts.append((x - leg / 2, x + leg / 2, y - leg / 2, y + leg / 2, 0.0, h - top))
    return parts


def _chair_parts(s=0.45, seat=0.46, back=0.9):
    return [(-s / 2, s / 2, 0.0, s, 0.0, seat), (-s / 2, s / 2, 0.0, 0.06, seat, back)]


def _box_piece(kind: str, rng: np.random.Generator, width: tuple[float, float], depth: tuple[float, float],
               height: tuple[float, float], tall: bool) -> _Piece:
    """A piece that is one box, its width, depth and height drawn uniformly in that order."""
    w, d, h = _u(rng, *width), _u(rng, *depth), _u(rng, *height)
    return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], tall)


def _make_piece(kind: str, rng: np.random.Generator) -> _Piece:
    if kind == "bed":
        w = _u(rng, 1.4, 1.8) if rng.random() < 0.7 else _u(rng, 0.9, 1.1)
        d = _u(rng, 1.95, 2.1)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0.08, d, 0.0, _u(rng, 0.45, 0.6)),
                                   (-w / 2, w / 2, 0.0, 0.08, 0.0, _u(rng, 0.9, 1.2))], False)
    if kind == "wardrobe":
        return _box_piece(kind, rng, (1.0, 2.0), (0.55, 0.62), (1.9, 2.2), True)
    if kind == "nightstand":
        return _box_piece(kind, rng, (0.4, 0.55), (0.35, 0.45), (0.45, 0.6), False)
    if kind == "dresser":
        return _box_piece(kind, rng, (0.8, 1.4), (0.4, 0.5), (0.75, 1.0), False)
    if kind == "desk":
        w, d, h = _u(rng, 1.0, 1.4), _u(rng, 0.55, 0.7), _u(rng, 0.72, 0.76)
        parts = _table_parts(w, d, h)
        parts += [(-0.225, 0.225, d - 0.1, d + 0.35, 0.0, 0.46), (-0.225, 0.225, d + 0.29, d + 0.35, 0.46, 0.9)]
        return _Piece(kind, w, d + 0.35, parts, False)
    if kind == "bookshelf":
        w, d, h = _u(rng, 0.8, 1.2), _u(rng, 0.3, 0.4), _u(rng, 1.75, 2.1)
        if rng.random() < 0.5:
            return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)], True)
        b = 0.03
        parts = [(-w / 2, w / 2, 0, b, 0, h), (-w / 2, -w / 2 + b, 0, d, 0, h), (w / 2 - b, w / 2, 0, d, 0, h)]
        n_shelves = int(rng.integers(3, 5))
        for k in range(n_shelves + 1):
            z = k * (h - b) / n_shelves
            parts.append((-w / 2 + b, w / 2 - b, b, d, z, z + b))
        return _Piece(kind, w, d, parts, True)
    if kind == "armchair":
        s = _u(rng, 0.75, 0.9)
        return _Piece(kind, s, s, [(-s / 2, s / 2, 0.15, s, 0, 0.45), (-s / 2, s / 2, 0, 0.15, 0, _u(rng, 0.8, 1.0)),
                                   (-s / 2, -s / 2 + 0.12, 0.15, s, 0.45, 0.62), (s / 2 - 0.12, s / 2, 0.15, s, 0.45, 0.62)], False)
    if kind == "sofa":
        w, d = _u(rng, 1.7, 2.4), _u(rng, 0.85, 0.95)
        a = 0.18
        return _Piece(kind, w, d, [(-w / 2 + a, w / 2 - a, 0.2, d, 0, 0.45), (-w / 2, w / 2, 0, 0.2, 0, _u(rng, 0.8, 0.95)),
                                   (-w / 2, -w / 2 + a, 0.2, d, 0, 0.62), (w / 2 - a, w / 2, 0.2, d, 0, 0.62)], False)
    if kind == "tv_stand":
        w, d, h = _u(rng, 1.2, 1.8), _u(rng, 0.4, 0.5), _u(rng, 0.45, 0.55)
        tw = min(w - 0.1, _u(rng, 1.0, 1.4))
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h), (-tw / 2, tw / 2, 0.12, 0.2, h, h + _u(rng, 0.6, 0.8))], False)
    if kind == "floor_lamp":
        return _Piece(kind, 0.4, 0.4, [(-0.15, 0.15, 0.05, 0.35, 0, 0.03), (-0.015, 0.015, 0.185, 0.215, 0.03, 1.45),
                                       (-0.2, 0.2, 0.0, 0.4, 1.45, _u(rng, 1.65, 1.8))], True)
    if kind == "plant":
        h = _u(rng, 1.0, 1.8)
        return _Piece(kind, 0.5, 0.5, [(-0.18, 0.18, 0.07, 0.43, 0, 0.4), (-0.25, 0.25, 0.0, 0.5, 0.4, h)], h > 1.35)
    if kind == "counter":
        w, d = _u(rng, 1.8, 3.0), 0.62
        parts = [(-w / 2, w / 2, 0, d, 0, 0.9)]
        tall = False
        if rng.random() < 0.7:
            parts.append((-w / 2, w / 2, 0, 0.35, _u(rng, 1.4, 1.5), _u(rng, 2.0, 2.2)))
            tall = True
        return _Piece(kind, w, d, parts, tall)
    if kind == "fridge":
        return _box_piece(kind, rng, (0.65, 0.9), (0.65, 0.75), (1.7, 1.95), True)
    if kind == "pantry":
        return _box_piece(kind, rng, (0.5, 0.8), (0.55, 0.62), (2.0, 2.2), True)
    if kind == "toilet":
        return _Piece(kind, 0.42, 0.7, [(-0.2, 0.2, 0.0, 0.2, 0.0, 0.8), (-0.19, 0.19, 0.2, 0.7, 0.0, 0.42)], False)
    if kind == "vanity":
        w = _u(rng, 0.6, 1.2)
        parts = [(-w / 2, w / 2, 0, 0.5, 0, 0.85)]
        if rng.random() < 0.8:
            mw = min(w, _u(rng, 0.5, 0.9))
            parts.append((-mw / 2, mw / 2, 0, 0.03, 1.1, _u(rng, 1.7, 1.9)))
        return _Piece(kind, w, 0.5, parts, len(parts) > 1)
    if kind == "bathtub":
        w, d = _u(rng, 1.5, 1.7), _u(rng, 0.7, 0.8)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, 0.55)], False)
    if kind == "shower":
        s = _u(rng, 0.8, 1.0)
        return _Piece(kind, s, s, [(-s / 2, s / 2, 0, s, 0, 2.0)], True)
    if kind == "cabinet":
        return _box_piece(kind, rng, (0.4, 0.6), (0.3, 0.4), (1.6, 1.9), True)
    if kind == "side_table":
        w, d, h = _u(rng, 0.4, 0.6), _u(rng, 0.4, 0.6), _u(rng, 0.45, 0.75)
        return _Piece(kind, w, d, _table_parts(w, d, h, leg=0.04, top=0.03), False)
    if kind == "stool":
        s = _u(rng, 0.35, 0.42)
        return _Piece(kind, s, s, [(-s / 2, s / 2, 0, s, 0, _u(rng, 0.6, 0.75))], False)
    if kind == "coffee_table":
        w, d, h = _u(rng, 0.9, 1.2), _u(rng, 0.5, 0.7), _u(rng, 0.4, 0.48)
        return _Piece(kind, w, d, [(-w / 2, w / 2, 0, d, 0, h)] if rng.random() < 0.5 else _table_parts(w, d, h), False)
    if kind == "dining_set":
        w, d = _u(rng, 1.2, 1.8), _u(rng, 0.8, 0.95)
        cs = 0.45
        parts = [(x0, x1, y0 + cs + 0.05, y1 + cs + 0.05, z0, z1) for (x0, x1, y0, y1, z0, z1) in _table_parts(w, d, 0.75)]
        n_side = 2 if w > 1.4 else 1
        xs = [(-w / 4), (w / 4)] if n_side == 2 else [0.0]
        total = d + 2 * cs + 0.1
        for x in xs:
            # chairs on both long sides, backs outward
            for (x0, x1, y0, y1, z0, z1) in _chair_parts(cs):
                parts.append((x + x0, x + x1, y0, y1, z0, z1))
                parts.append((x + x0, x + x1, total - y1, total - y0, z0, z1))
        return _Piece(kind, w, total, parts, False)
    raise ValueError(kind)


# (kind, probability, placement) per room type, in placement order
_ROOM_FURNITURE = {
    "Bedroom": [("bed", 1.0, "wall"), ("wardrobe", 0.8, "wall"), ("nightstand", 0.7, "wall"), ("desk", 0.5, "wall"),
                ("dresser", 0.4, "wall"), ("bookshelf", 0.4, "wall"), ("plant", 0.3, "wall"), ("armchair", 0.2, "wall")],
    "LivingRoom": [("sofa", 1.0, "wall"), ("tv_stand", 0.9, "wall"), ("coffee_table", 0.7, "middle"),
                   ("bookshelf", 0.6, "wall"), ("armchair", 0.6, "wall"), ("floor_lamp", 0.5, "wall"),
                   ("dining_set", 0.3, "middle"), ("plant", 0.5, "wall"), ("cabinet", 0.3, "wall")],
    "Kitchen": [("counter", 1.0, "wall"), ("fridge", 0.9, "wall"), ("dining_set", 0.6, "middle"),
                ("counter", 0.5, "wall"), ("pantry", 0.4, "wall"), ("plant", 0.2, "wall")],
    "Bathroom": [("toilet", 1.0, "wall"), ("vanity", 0.9, "wall"), ("bathtub", 0.5, "wall"), ("shower", 0.4, "wall"),
                 ("cabinet", 0.3, "wall")],
}
# extra clutter drawn (with repeats) until the room's object target is met
_ROOM_EXTRAS = {
    "Bedroom": ["plant", "bookshelf", "armchair", "dresser", "cabinet", "floor_lamp", "side_table"],
    "LivingRoom": ["armchair", "plant", "bookshelf", "side_table", "floor_lamp", "cabinet", "sofa", "tv_stand"],
    "Kitchen": ["counter", "side_table", "plant", "pantry", "cabinet", "stool"],
    "Bathroom": ["cabinet", "plant", "side_table"],
}
