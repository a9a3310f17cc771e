"""Mesh scenes: round trips through file formats with unit and axis conversion, GLEAM-Bench folders, bad inputs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from gleam_ms.scene_builders.catalog import resolve_scenes  # noqa: E402
from gleam_ms.scene_builders.export import export_glb, geometry_to_trimesh  # noqa: E402
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, compute_maps_2d  # noqa: E402
from gleam_ms.scene_builders.mesh_dataset import (  # noqa: E402
    UNIT_SCALES, MeshSceneError, load_mesh_folder, load_mesh_geometry, up_rotation)
from gleam_ms.scene_builders.procedural import generate_apartment  # noqa: E402

SMALL = GroundTruthConfig(num_surface_points=2000, voxel_size_m=None, voxel_resolution=32)


@pytest.fixture(scope="module")
def house():
    return generate_apartment("4-room", 1)


def _write(mesh_m: "trimesh.Trimesh", path, units="m", up="z"):
    """Write a metre, Z-up mesh as a file in other units / another up axis."""
    R = up_rotation(up)
    V = (np.asarray(mesh_m.vertices) / UNIT_SCALES[units]) @ R  # ours = R @ file * scale
    trimesh.Trimesh(V, mesh_m.faces, process=False).export(str(path))
    return path


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


FORMATS = [("obj", "cm", "y"), ("ply", "mm", "z"), ("glb", "m", "y"), ("stl", "inch", "z"), ("off", "m", "x")]
try:
    import collada  # noqa: F401

    FORMATS.append(("dae", "cm", "z"))
except ImportError:
    FORMATS.append(pytest.param("dae", "cm", "z", marks=pytest.mark.skip(reason="COLLADA needs pycollada")))


@pytest.mark.parametrize("ext, units, up", FORMATS)
def test_round_trip(tmp_path, house, ext, units, up):
    src = _write(geometry_to_trimesh(house, include_ceiling=True, colour=False), tmp_path / f"house.{ext}", units, up)
    g = load_mesh_geometry(src, cache_dir=tmp_path / "cache")  # auto axis and units
    assert g.metadata["up_axis"] == up and g.metadata["units"] == units
    ext_ref = house.bounds[1] - house.bounds[0]
    assert np.allclose(g.bounds[1] - g.bounds[0], ext_ref, atol=2e-3)
    assert abs(g.bounds[0, 2]) < 1e-6 and np.allclose(g.bounds[0, :2], -g.bounds[1, :2], atol=1e-4)
    assert g.mesh_path.endswith(".ply") and g.ceiling_mesh_path is not None
    ceil = trimesh.load(g.ceiling_mesh_path, force="mesh")
    main = trimesh.load(g.mesh_path, force="mesh")
    H = house.metadata["ceiling_height_m"] + 0.05  # the floor slab's underside moved to z = 0
    assert ceil.vertices[:, 2].min() >= H - 0.03 and main.vertices[:, 2].max() <= H + 1e-3
    # the mesh scene's maps match the box scene's
    a, b = compute_maps_2d(house, SMALL), compute_maps_2d(g, SMALL)
    assert a["occupancy"].shape == b["occupancy"].shape
    assert _iou(a["navigable"], b["navigable"]) > 0.85 and _iou(a["inside"], b["inside"]) > 0.9
    # explicit arguments give the same result; cached: same file name, no rework
    g2 = load_mesh_geometry(src, cache_dir=tmp_path / "cache")
    assert g2.mesh_path == g.mesh_path and g2.name == g.name
    g3 = load_mesh_geometry(src, cache_dir=tmp_path / "cache", up_axis=up, units=units)
    assert np.allclose(g3.bounds, g.bounds, atol=1e-5) and g3.mesh_path != g.mesh_path


def test_changed_content_changes_name(tmp_path, house):
    m = geometry_to_trimesh(house, colour=False)
    p = _write(m, tmp_path / "a.ply")
    g1 = load_mesh_geometry(p, cache_dir=tmp_path)
    m.vertices[:, 0] *= 1.01
    _write(m, p)
    g2 = load_mesh_geometry(p, cache_dir=tmp_path)
    assert g1.name != g2.name and g1.mesh_path != g2.mesh_path


def test_export_glb_loads_back(tmp_path, house):
    p = export_glb(house, tmp_path / "h.glb", include_ceiling=True)
    g = load_mesh_geometry(p, cache_dir=tmp_path)
    assert np.allclose(g.bounds[1] - g.bounds[0], house.bounds[1] - house.bounds[0], atol=2e-3)


def test_gleam_bench_folder(tmp_path, house):
    root = tmp_path / "eval_128"
    for sub in ("obj", "gt", "urdf"):
        (root / sub).mkdir(parents=True)
    m = geometry_to_trimesh(house, colour=False)
    for i in (0, 1):
        _write(m, root / "obj" / f"scene_{i}.obj")
        (root / "urdf" / f"scene_{i}.urdf").write_text(
            f'<robot name="s"><link name="l"><visual><geometry><mesh filename="../obj/scene_{i}.obj"/></geometry>'
            f'</visual></link></robot>')
    (root / "obj" / "scene_10.obj").write_text("")  # broken scene
    srcs = resolve_scenes(str(root))
    assert [s.name for s in srcs] == ["eval_128-scene_0", "eval_128-scene_1", "eval_128-scene_10"]
    assert {s.group for s in srcs} == {"eval_128"}
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        scenes = load_mesh_folder(root, gt_config=SMALL, cache_dir=tmp_path / "c")
    assert len(scenes) == 2 and any("scene_10" in str(x.message) and "empty" in str(x.message) for x in w)
    assert scenes[0].ground_truth.navigable.any()
    # the parent of several splits, and the urdf-only layout
    assert len(resolve_scenes(str(tmp_path))) == 3
    import shutil

    shutil.rmtree(root / "obj")
    (tmp_path / "obj").mkdir()
    _write(m, tmp_path / "obj" / "scene_0.obj")
    _write(m, tmp_path / "obj" / "scene_1.obj")
    srcs = resolve_scenes(str(root))
    assert [s.path.split("/")[-1] for s in srcs] == ["scene_0.obj", "scene_1.obj"]


def test_bad_inputs(tmp_path):
    with pytest.raises(MeshSceneError, match="not found"):
        load_mesh_geometry(tmp_path / "missing.obj", cache_dir=tmp_path)
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(MeshSceneError, match="empty.obj.*empty"):
        load_mesh_geometry(tmp_path / "empty.obj", cache_dir=tmp_path)
    (tmp_path / "garbage.obj").write_text("this is not a mesh\n")
    with pytest.raises(MeshSceneError, match="garbage.obj"):
        load_mesh_geometry(tmp_path / "garbage.obj", cache_dir=tmp_path)
    trimesh.PointCloud(np.random.default_rng(0).random((50, 3))).export(str(tmp_path / "cloud.ply"))
    with pytest.raises(MeshSceneError, match="cloud.ply.*(no triangle|triangles)"):
        load_mesh_geometry(tmp_path / "cloud.ply", cache_dir=tmp_path)
    big = trimesh.creation.box(extents=(1e7, 1e7, 3e6))
    big.export(str(tmp_path / "huge.stl"))
    with pytest.raises(MeshSceneError, match="huge.stl.*absurd scale.*units="):
        load_mesh_geometry(tmp_path / "huge.stl", cache_dir=tmp_path)
    flat = trimesh.Trimesh([[0, 0, 0], [5, 0, 0], [5, 5, 0], [0, 5, 0]], [[0, 1, 2], [0, 2, 3]])
    flat.export(str(tmp_path / "flat.ply"))
    with pytest.raises(MeshSceneError, match="flat.ply"):
        load_mesh_geometry(tmp_path / "flat.ply", cache_dir=tmp_path, units="m")
    trimesh.creation.box(extents=(0.5, 0.5, 3.0)).export(str(tmp_path / "pillar.obj"))  # nowhere to fly
    (src,) = resolve_scenes(str(tmp_path / "pillar.obj"), up_axis="z")
    with pytest.raises(ValueError, match="pillar.obj.*no navigable area"):
        src.load(gt_config=SMALL, cache_dir=tmp_path)
    (tmp_path / "x.xyz").write_text("1 2 3")
    with pytest.raises(ValueError, match="unsupported file type"):
        resolve_scenes(str(tmp_path / "x.xyz"))
    with pytest.raises(ValueError, match="up_axis"):
        load_mesh_geometry(tmp_path / "pillar.obj", cache_dir=tmp_path, up_axis="w")
