"""Room programs: the ProcTHOR-10K room specs as trees of meta rooms and leaf rooms with area ratios.

Facts from ProcTHOR-10K's specs: room types, ratios, nesting, private (en-suite) bathrooms.
"""

from __future__ import annotations

from dataclasses import dataclass

PUBLIC_TYPES = ("Kitchen", "LivingRoom")
"""Room types that connect to their public neighbours; bedrooms and bathrooms get their doors from them."""


@dataclass(frozen=True)
class _Leaf:
    ratio: float
    room_type: str
    private: bool = False  # bathroom that prefers a door from its own meta room only


@dataclass(frozen=True)
class _Meta:
    ratio: float
    children: tuple


def _L(ratio, room_type, private=False):
    return _Leaf(float(ratio), room_type, private)


def _M(ratio, *children):
    return _Meta(float(ratio), tuple(children))


def _bed_bath(r_bed=2, r_bath=1, ratio=1):
    return _M(ratio, _L(r_bed, "Bedroom"), _L(r_bath, "Bathroom", True))


PROGRAMS: dict[str, tuple] = {
    "4-room": (
        _bed_bath(2, 1, ratio=2),
        _M(2, _L(3, "Kitchen"), _L(2, "LivingRoom")),
    ),
    "5-room": (
        _bed_bath(2, 1, ratio=2),
        _L(2, "Bedroom"),
        _M(2, _L(3, "Kitchen"), _L(2, "LivingRoom")),
    ),
    "2-bed-2-bath": (
        _bed_bath(2, 1, ratio=2),
        _bed_bath(2, 1, ratio=2),
        _M(2, _L(3, "Kitchen"), _L(2, "LivingRoom")),
    ),
    "7-room-3-bed": (
        _M(3, _M(2, _L(3, "Kitchen"), _L(3, "LivingRoom")), _M(1, _L(2, "LivingRoom"), _L(1, "Bathroom", True))),
        _M(2, _L(2, "Bedroom"), _L(2, "Bedroom"), _L(2, "Bedroom")),
    ),
    "8-room-3-bed": (
        _M(4, _M(2, _L(3, "Kitchen"), _L(3, "LivingRoom")), _M(1, _L(2, "LivingRoom"), _L(1, "Bathroom", True))),
        _M(1, _L(1, "Bedroom")),
        _M(1, _L(1, "Bedroom")),
        _M(2, _L(1, "Bedroom"), _L(1, "Bathroom", True)),
    ),
    "12-room": (
        _M(2, _M(1, _L(3, "Kitchen"), _L(3, "LivingRoom")), _bed_bath()),
        _M(3, _bed_bath(), _bed_bath(), _bed_bath()),
    ),
    "12-room-3-bed": (
        _M(1, _M(1, _L(3, "Kitchen"), _L(3, "LivingRoom")), _M(1, _L(1, "LivingRoom"), _L(1, "LivingRoom"))),
        _M(1, _bed_bath(), _bed_bath(), _bed_bath()),
    ),
}
"""Program name -> top-level children (meta rooms / leaf rooms)."""


def _leaves(children) -> list[_Leaf]:
    out = []
    for c in children:
        out.extend([c] if isinstance(c, _Leaf) else _leaves(c.children))
    return out


PROGRAM_NUM_ROOMS: dict[str, int] = {p: len(_leaves(t)) for p, t in PROGRAMS.items()}
"""Leaf rooms per program: 4, 5, 6, 7, 8, 10, 10."""


def _parent_ids(children, parent=-1, counter=None) -> list[int]:
    """For every leaf in tree order, an id of its parent meta room (-1 = top level)."""
    if counter is None:
        counter = [0]
    out = []
    for c in children:
        if isinstance(c, _Leaf):
            out.append(parent)
        else:
            counter[0] += 1
            out.extend(_parent_ids(c.children, counter[0], counter))
    return out
