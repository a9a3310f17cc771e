"""ProcTHOR house JSON import (a tiny house written here)."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from gleam_ms.scene_builders.catalog import resolve_scenes
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, compute_maps_2d, largest_component
from gleam_ms.scene_builders.procthor_json import ProcthorAssetsUnavailable, house_to_geometry, load_procthor_json

HAS_PROCTHOR = importlib.util.find_spec("procthor") is not None
H = 2.6


def _walls(room_id, poly):
    out = []
    for k in range(len(poly)):
        (x0, z0), (x1, z1) = poly[k], poly[(k + 1) % len(poly)]
        out.append({"id": f"wall|{room_id}|{x0:.2f}|{z0:.2f}|{x1:.2f}|{z1:.2f}", "roomId": f"room|{room_id}",
                    "polygon": [{"x": x0, "y": 0, "z": z0}, {"x": x1, "y": 0, "z": z1},
                                {"x": x1, "y": H, "z": z1}, {"x": x0, "y": H, "z": z0}]})
    return out


def tiny_house(door=True, objects=True):
    a = [(0, 0), (0, 4), (4, 4), (4, 0)]
    b = [(4, 0), (4, 4), (6, 4), (6, 6), (8, 6), (8, 0)]  # L-shaped
    house = {
        "rooms": [{"id": "room|1", "roomType": "Bedroom", "floorPolygon": [{"x": x, "y": 0, "z": z} for x, z in a]},
                  {"id": "room|2", "roomType": "LivingRoom", "floorPolygon": [{"x": x, "y": 0, "z": z} for x, z in b]}],
        "walls": _walls(1, a) + _walls(2, b),
        "doors": [], "windows": [], "objects": [],
    }
    if door:
        # wall0 is room 1's wall from (4, 4) to (4, 0): 1.5-2.5 m along it is z in [1.5, 2.5]
        house["doors"].append({"id": "door|1|2", "wall0": "wall|1|4.00|4.00|4.00|0.00",
                               "wall1": "wall|2|4.00|0.00|4.00|4.00", "assetId": "Doorway_1",
                               "holePolygon": [{"x": 1.5, "y": 0, "z": 0}, {"x": 2.5, "y": 2.1, "z": 0}]})
    if objects:
        house["objects"] = [
            {"id": "Bed|1|0", "assetId": "Bed_7", "position": {"x": 1.2, "y": 0.3, "z": 2.0},
             "rotation": {"x": 0, "y": 90, "z": 0},
             "children": [{"id": "Pillow|1", "assetId": "Pillow_1", "position": {"x": 1.2, "y": 0.65, "z": 1.2},
                           "rotation": {"x": 0, "y": 0, "z": 0}}]},
            {"id": "Shelf|2|0", "assetId": "Shelf_3", "position": {"x": 7.6, "y": 0.9, "z": 3.0},
             "rotation": {"x": 0, "y": 0, "z": 0}},
        ]
    return house


SIZES = {"Bed_7": (1.6, 0.6, 2.0), "Pillow_1": (0.5, 0.1, 0.3), "Shelf_3": (0.4, 1.8, 1.0)}
CFG = GroundTruthConfig(num_surface_points=2000, voxel_size_m=None, voxel_resolution=32)


def test_import_geometry_and_maps(tmp_path):
    g = house_to_geometry(tiny_house(), name="tiny", asset_sizes=SIZES)
    kinds = np.array(g.box_kinds)
    assert (kinds == "wall").sum() >= 9 and (kinds == "furniture").sum() == 3
    assert g.metadata["num_rooms"] == 2 and g.metadata["ceiling_height_m"] == pytest.approx(H)
    fp = np.array(g.metadata["footprint_rects"])
    assert np.isclose(((fp[:, 2] - fp[:, 0]) * (fp[:, 3] - fp[:, 1])).sum(), 16 + 20)
    assert np.allclose(g.bounds[0, :2], -g.bounds[1, :2], atol=1e-5)  # xy centred
    lo = g.boxes[:, :3] - g.boxes[:, 3:]
    hi = g.boxes[:, :3] + g.boxes[:, 3:]
    bed = np.flatnonzero(kinds == "furniture")[0]
    ext = hi[bed] - lo[bed]
    assert np.allclose(ext, [2.0, 1.6, 0.6], atol=1e-5)  # rotated 90 degrees: x/z swapped; Unity y -> our z
    m = compute_maps_2d(g, CFG)
    nav = m["navigable"]
    assert largest_component(nav).sum() == nav.sum()  # the door joins the two rooms
    closed = compute_maps_2d(house_to_geometry(tiny_house(door=False), name="t2", asset_sizes=SIZES), CFG)
    from scipy import ndimage

    # without the door the rooms are two components; only the larger one is navigable
    assert ndimage.label(closed["floor"] & ~closed["occupancy"])[1] == 2
    assert ndimage.label(closed["navigable"])[1] == 1 and closed["navigable"].sum() < 0.8 * nav.sum()
    # the tall shelf is an obstacle at flight height, the bed is not
    shelf_xy = np.array([7.6, 3.0]) - np.array([4.0, 3.0])  # centring offset of the footprint [0, 8] x [0, 6]
    i, j = np.floor((shelf_xy - m["origin_xy"]) / 0.1).astype(int)
    assert m["occupancy"][i, j]
    bi, bj = np.floor((np.array([1.2, 2.0]) - np.array([4.0, 3.0]) - m["origin_xy"]) / 0.1).astype(int)
    assert not m["occupancy"][bi, bj]


def test_json_file_through_the_catalog(tmp_path):
    p = tmp_path / "house_0.json"
    p.write_text(json.dumps(tiny_house(objects=False)))
    (src,) = resolve_scenes(str(p))
    assert src.kind == "procthor_json"
    scene = src.load(gt_config=CFG, cache_dir=tmp_path)
    assert scene.ground_truth.navigable.any() and scene.name.startswith(src.name)
    g = load_procthor_json(p, objects="skip")
    assert "furniture" not in g.box_kinds
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        load_procthor_json(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(ValueError, match="not a ProcTHOR house"):
        load_procthor_json(tmp_path / "other.json")


@pytest.mark.skipif(HAS_PROCTHOR, reason="procthor is installed: the missing-extra error cannot be shown")
def test_missing_procthor_extra_is_a_clear_error():
    with pytest.raises(ProcthorAssetsUnavailable, match=r"gleam-ms\[procthor\]"):
        house_to_geometry(tiny_house(), name="tiny")


@pytest.mark.skipif(not HAS_PROCTHOR, reason="the procthor extra is not installed (pip install 'gleam-ms[procthor]')")
def test_asset_database_sizes():
    from gleam_ms.scene_builders.procthor_json import procthor_asset_sizes

    sizes = procthor_asset_sizes()
    assert len(sizes) > 1000
    aid = next(iter(sizes))
    house = tiny_house(objects=False)
    house["objects"] = [{"id": "x", "assetId": aid, "position": {"x": 2, "y": 0.5, "z": 2}, "rotation": {"y": 0}}]
    g = house_to_geometry(house, name="tiny-db")
    assert g.box_kinds.count("furniture") == 1
