"""Diverse procedural families: reachable, closed (or open exactly at the listed gaps), spread, deterministic,
mixable with other scenes in one spec, and their coverage target reachable by the renderer (oracle sweep)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from matplotlib.path import Path as PolygonPath
from scipy import ndimage

from gleam_ms.scene_builders.catalog import SceneSource, geometry_hash, resolve_scenes
from gleam_ms.scene_builders.diverse import FAMILIES, generate_diverse
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, compute_maps_2d
from gleam_ms.scene_builders.surfaces import load_mesh_arrays

SEEDS = {"open-plan": range(8), "offices": range(5), "institutional": range(2), "open-air": range(8)}
CFG = GroundTruthConfig()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("GLEAM_MS_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def _cell_centres(maps) -> np.ndarray:
    h, w = maps["occupancy"].shape
    o = maps["origin_xy"].astype(np.float64)
    cx, cy = o[0] + (np.arange(h) + 0.5) * 0.1, o[1] + (np.arange(w) + 0.5) * 0.1
    return np.stack(np.meshgrid(cx, cy, indexing="ij"), -1).reshape(-1, 2)


def _border_labels(free: np.ndarray):
    labels, _ = ndimage.label(free)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    return labels, set(border[border > 0].tolist())


def _close_gaps(maps, gaps) -> np.ndarray:
    """Occupancy with every listed gap filled (a rectangle 0.5 m deep across the wall, 0.3 m wider)."""
    occ = maps["occupancy"].copy()
    xy = _cell_centres(maps)
    for g in gaps:
        n = np.asarray(g["normal"])
        t = np.array([-n[1], n[0]])
        rel = xy - np.asarray(g["centre"])
        inside = (np.abs(rel @ n) <= 0.5) & (np.abs(rel @ t) <= g["width"] / 2 + 0.3)
        occ |= inside.reshape(occ.shape)
    return occ


@pytest.mark.parametrize("family", FAMILIES)
def test_houses_reachable_and_open_only_at_their_gaps(family):
    for seed in SEEDS[family]:
        g = generate_diverse(family, seed)
        maps = compute_maps_2d(g, CFG)
        nav = maps["navigable"]
        xy = _cell_centres(maps)
        # every room (or corridor) holds navigable space: the whole house is one reachable component
        for room in g.metadata["rooms"]:
            inside = PolygonPath(room["corners"]).contains_points(xy).reshape(nav.shape)
            assert (nav & inside).sum() * 0.01 >= min(1.0, 0.3 * room["area_m2"]), (g.name, room)
        # leaks: the navigable space meets the outside exactly where the gaps are listed
        gaps = g.metadata["exterior_gaps"]
        labels, border = _border_labels(~maps["occupancy"])
        held = set(np.unique(labels[nav]).tolist())
        assert bool(held & border) == bool(gaps), (g.name, gaps)
        if gaps:
            labels, border = _border_labels(~_close_gaps(maps, gaps))
            assert not set(np.unique(labels[nav]).tolist()) & border, f"{g.name}: a leak besides the gaps"
            lab, _ = ndimage.label(~maps["occupancy"])
            inner = set(np.unique(lab[nav]).tolist())
            half_wall = g.metadata["wall_thickness_m"]["exterior"] / 2
            for gap in gaps:  # and each listed gap is open: its centre and the cell just outside it are free
                for offset in (0.0, half_wall + 0.05):
                    p = np.asarray(gap["centre"]) + offset * np.asarray(gap["normal"])
                    i, j = np.clip(np.floor((p - maps["origin_xy"]) / 0.1).astype(int), 0,
                                   np.array(nav.shape) - 1)
                    assert lab[i, j] in inner, (g.name, gap, offset)
        # a sensible share of the floor is navigable
        share = nav.sum() * 0.01 / g.metadata["floor_area_m2"]
        assert 0.45 <= share <= 0.95, (g.name, share)


def test_spread_of_the_families():
    metas = [generate_diverse(f, s).metadata for f in FAMILIES for s in SEEDS[f]]
    thick = [m["wall_thickness_m"][k] for m in metas for k in ("exterior", "interior")]
    assert 0.08 <= min(thick) < 0.15 and 0.33 < max(thick) <= 0.4
    heights = [m["ceiling_height_m"] for m in metas]
    assert 2.2 <= min(heights) < 2.6 and 3.5 < max(heights) <= 4.0
    yaws = [m["yaw_deg"] % 90 for m in metas]
    assert any(1 < y < 89 for y in yaws) and any(y < 1e-6 for y in yaws)
    assert any(not m["ceiling"] for m in metas) and any(m["ceiling"] for m in metas)
    areas = {f: [m["floor_area_m2"] for m in metas if m["family"] == f] for f in FAMILIES}
    assert all(500 <= a <= 2000 for a in areas["institutional"])
    assert all(a < 500 for f in ("open-plan", "offices", "open-air") for a in areas[f])
    assert any(d["kind"] == "wide" for m in metas for d in m["doors"])
    assert any(d["kind"] == "open" for m in metas for d in m["doors"])
    assert {r["kind"] for m in metas for r in m["rooms"]} >= {"corridor", "office", "living", "hall"}


def test_angles_clutter_and_multi_primitive_furniture():
    # a house turned off the axes is a mesh whose walls are not axis-aligned
    g = next(g for g in (generate_diverse("offices", s) for s in range(10)) if g.metadata["yaw_deg"] % 90 > 5)
    V, F = load_mesh_arrays(g)
    mesh = trimesh.Trimesh(V, F, process=False)
    normals = mesh.face_normals[np.abs(mesh.face_normals[:, 2]) < 0.1]
    angles = np.degrees(np.arctan2(normals[:, 1], normals[:, 0])) % 90
    assert np.mean((angles > 2) & (angles < 88)) > 0.8
    # an axis-aligned house: furniture made of many boxes, some of it in the flight band
    g = next(g for g in (generate_diverse("open-plan", s) for s in range(20)) if g.metadata["yaw_deg"] % 90 < 1e-6)
    kinds = np.asarray(g.box_kinds)
    furn = g.boxes[kinds == "furniture"]
    lo, hi = furn[:, 2] - furn[:, 5], furn[:, 2] + furn[:, 5]
    in_band = (lo < 1.6) & (hi > 1.4)
    assert in_band.sum() >= 5 and (hi < 1.0).sum() >= 20  # clutter at flight height; legs, seats, table tops
    hanging = in_band & (lo > 1.0)  # lamp shades and wall units that do not stand on the floor
    assert hanging.any()


@pytest.mark.parametrize("family", FAMILIES)
def test_deterministic_per_seed(family, tmp_path):
    a = generate_diverse(family, 3, cache_dir=tmp_path / "a")
    b = generate_diverse(family, 3, cache_dir=tmp_path / "b")
    assert a.name == b.name and a.metadata == b.metadata and a.box_kinds == b.box_kinds
    assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.bounds, b.bounds)
    assert geometry_hash(a) == geometry_hash(b)
    c = generate_diverse(family, 4, cache_dir=tmp_path / "a")
    assert geometry_hash(c) != geometry_hash(a)


def test_spec_strings():
    assert len(resolve_scenes("diverse:train")) == 128 and len(resolve_scenes("diverse:test")) == 52
    assert len(resolve_scenes("gleambench-like:train")) == 1024 and len(resolve_scenes("gleambench-like:test")) == 128
    awkward = [s for s in resolve_scenes("awkward:test") if s.kind == "diverse"]  # then the awkward meshes
    assert len(awkward) == 12 and {s.group for s in awkward} == {f"diverse-{f}" for f in FAMILIES}
    assert all(s.seed >= 1_000_000 for s in awkward)
    train = {s.name for s in resolve_scenes("diverse:train")}
    assert not train & {s.name for s in resolve_scenes("diverse:test")}
    assert [s.name for s in resolve_scenes("diverse-offices:test:2")] == ["diverse-offices-1000000",
                                                                          "diverse-offices-1000001"]
    assert resolve_scenes("diverse-open-air-7")[0] == SceneSource("diverse-open-air-7", "diverse-open-air", "diverse",
                                                                  program="open-air", seed=7)
    for bad, words in [("awkward:train", "test set"), ("diverse-foo:train", "unknown diverse family"),
                       ("diverse-foo-3", "unknown diverse family"), ("gleambench-like-offices:test", "no family"),
                       ("diverse:val", "unknown split")]:
        with pytest.raises(ValueError, match=words):
            resolve_scenes(bad)


def _folder_with_a_room(tmp_path):
    """A mesh folder holding one closed 5 x 4 m room (a scan-like source beside the generated scenes)."""
    folder = tmp_path / "scans"
    folder.mkdir()
    room = trimesh.creation.box(extents=(5.0, 4.0, 2.6))
    room.apply_translation((0, 0, 1.3))
    room.export(folder / "room.ply")
    return folder


def test_mixed_spec_with_a_mesh_folder(tmp_path):
    folder = _folder_with_a_room(tmp_path)
    spec = f"procthor-4-room:train:2,diverse-offices:train:1,{folder},awkward:test:1"
    sources = resolve_scenes(spec)
    assert [s.kind for s in sources] == (["procedural"] * 2 + ["diverse", "mesh"] + ["diverse"] * 4
                                         + ["awkward_mesh"] * 3)
    assert sources[3].group == "scans"
    # the curriculum and train_ppo take lists of specs: the same mix resolves as a list
    assert resolve_scenes(spec.split(",")) == sources
    scene = sources[2].load(cache_dir=tmp_path / "cache")
    assert scene.ground_truth.start_area.any()


SWEEP_CAMERA = dict(camera_width=64, camera_height=64)
SWEEP_SCENES = {"open-plan": "diverse-open-plan-1000000", "offices": "diverse-offices-1000003",
                "institutional": "diverse-institutional-1", "open-air": "diverse-open-air-1000000"}
"""One scene per family: turned by an odd yaw (open-plan, offices, open-air), with gaps to the outside (open-plan,
open-air), without a ceiling (open-air), 566 m^2 (institutional, the smallest of its first seeds)."""


@pytest.mark.render
@pytest.mark.parametrize("family", FAMILIES)
def test_oracle_sweep_reaches_the_layout(family):
    from gleam_ms.tools.scene_check import check_scene

    report = check_scene(resolve_scenes(SWEEP_SCENES[family])[0], SWEEP_CAMERA, oracle_keyframes=0)["report"]
    assert report["oracle_coverage"] >= 0.97, report


@pytest.mark.render
def test_scene_updates_over_a_mixed_pool(tmp_path):
    """scene_update_prob = 1 over procedural, diverse (mesh) and mesh-folder scenes: resets visit every kind."""
    import gymnasium as gym

    import gleam_ms  # noqa: F401
    from gleam_ms.registration import ENV_ID

    folder = _folder_with_a_room(tmp_path)
    env = gym.make(ENV_ID, scenes=f"procthor-4-room:train:1,diverse-open-air-1000000,{folder}", num_envs=1,
                   obs_mode="none", render_backend="cpu", camera_width=32, camera_height=32, scene_update_prob=1.0)
    try:
        seen = set()
        for seed in range(12):
            env.reset(seed=seed)
            task = env.unwrapped
            seen.add(task.scene_sources[int(task.scene_idxs[0])].kind)
        assert seen == {"procedural", "diverse", "mesh"}
    finally:
        env.close()
