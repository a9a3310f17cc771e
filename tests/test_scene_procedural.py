"""Procedural apartments: connectivity, closure, sizes, determinism (2D maps only, to stay fast)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy import ndimage

from gleam_ms.scene_builders.ground_truth import (GroundTruthConfig, MapFrame, compute_maps_2d, drone_centre_space,
                                                  obstacle_proximity)
from gleam_ms.scene_builders.procedural import PROGRAM_NUM_ROOMS, PROGRAMS, generate_apartment

N_HOUSES = 50
CFG = GroundTruthConfig()


def _room_mask(rects, origin, shape, c):
    cx = origin[0] + (np.arange(shape[0]) + 0.5) * c
    cy = origin[1] + (np.arange(shape[1]) + 0.5) * c
    m = np.zeros(shape, bool)
    for (x0, y0, x1, y1) in rects:
        m |= ((cx >= x0) & (cx < x1))[:, None] & ((cy >= y0) & (cy < y1))[None, :]
    return m


def test_program_room_counts():
    assert PROGRAM_NUM_ROOMS == {"4-room": 4, "5-room": 5, "2-bed-2-bath": 6, "7-room-3-bed": 7,
                                 "8-room-3-bed": 8, "12-room": 10, "12-room-3-bed": 10}


@pytest.mark.parametrize("program", list(PROGRAMS))
def test_houses_connected_closed_and_sized(program):
    nav_fracs = []
    for seed in range(N_HOUSES):
        g = generate_apartment(program, seed)
        meta = g.metadata
        assert meta["num_rooms"] == PROGRAM_NUM_ROOMS[program] == len(meta["rooms"])
        types = meta["room_types"]
        assert types.count("Kitchen") == 1 and "LivingRoom" in types
        if program != "4-room":
            assert types.count("Bedroom") >= 2 or program == "5-room"
        assert g.boxes.dtype == np.float32 and g.boxes.shape[1] == 6 and len(g.box_kinds) == len(g.boxes)
        assert set(g.box_kinds) <= {"floor", "ceiling", "wall", "furniture"}
        assert len(g.boxes) < 600
        assert np.all(g.boxes[:, 3:] > 0)
        lo, hi = g.boxes[:, :3] - g.boxes[:, 3:], g.boxes[:, :3] + g.boxes[:, 3:]
        assert np.allclose(g.bounds[0], lo.min(0)) and np.allclose(g.bounds[1], hi.max(0))
        assert abs(g.bounds[0, 0] + g.bounds[1, 0]) < 1e-3 and abs(g.bounds[0, 1] + g.bounds[1, 1]) < 1e-3
        # floor top at z = 0, ceiling 2.5-3 m
        fl = np.array(g.box_kinds) == "floor"
        assert np.allclose(hi[fl, 2], 0.0)
        assert 2.5 <= meta["ceiling_height_m"] <= 3.0
        for d in meta["doors"]:
            if d["kind"] != "open":
                assert d["width"] >= 0.8 and d["height"] >= 1.5 + CFG.height_band_m + 0.2
        kinds = np.array(g.box_kinds)
        furn_top = hi[kinds == "furniture", 2]
        assert (furn_top > 1.6).any() and (furn_top < 1.4).any()  # some reach flight height, some stay below

        m = compute_maps_2d(g, CFG)
        nav = m["navigable"]  # the main component of the drone's space
        assert not nav[0].any() and not nav[-1].any() and not nav[:, 0].any() and not nav[:, -1].any()
        frame = MapFrame.around(g.bounds, CFG.cell_size_m)
        near = obstacle_proximity(g, frame, CFG, np.zeros(frame.shape, bool))
        drone_space = drone_centre_space(m["floor"], m["occupancy"], near)
        assert (nav <= drone_space).all()
        # every room is reachable from every other at flight height: each room's drone space lies in the
        # single main component (a few pockets behind tall furniture are allowed)
        for room in meta["rooms"]:
            rm = _room_mask(room["rects"], m["origin_xy"], nav.shape, CFG.cell_size_m)
            a, b = int((drone_space & rm).sum()), int((nav & rm).sum())
            assert b > 0 and b >= 0.85 * a, (program, seed, room["id"], room["type"], a, b)
        # closed exterior: free space connected to the grid border never reaches navigable space
        free = ~m["occupancy"]
        lab, _ = ndimage.label(free)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        outside = np.isin(lab, border[border > 0])
        assert not (outside & nav).any(), (program, seed)
        assert m["start_area"].any()
        nav_fracs.append(nav.sum() / m["floor"].sum())
    nav_fracs = np.array(nav_fracs)
    assert 0.6 < nav_fracs.min() and nav_fracs.max() < 0.92, nav_fracs


@pytest.mark.parametrize("program", ["4-room", "12-room"])
def test_deterministic_and_distinct(program):
    a, b = generate_apartment(program, 7), generate_apartment(program, 7)
    assert a.name == b.name == f"procthor-{program}-7"
    assert np.array_equal(a.boxes, b.boxes) and a.box_kinds == b.box_kinds and a.metadata == b.metadata
    c = generate_apartment(program, 8)
    assert c.name != a.name and (c.boxes.shape != a.boxes.shape or not np.array_equal(c.boxes, a.boxes))


def test_generation_fast():
    t = time.perf_counter()
    for seed in range(3):
        generate_apartment("12-room", 100 + seed)
    assert (time.perf_counter() - t) / 3 < 1.0


def test_unknown_program():
    with pytest.raises(ValueError, match="valid"):
        generate_apartment("3-room", 0)
