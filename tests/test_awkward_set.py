"""The awkward-layout test set: diverse test houses plus the project's awkward meshes (round hall, courtyard ring,
L-shaped loft), written once into the scene cache, deterministic, loadable through the mesh path, with one
navigable component and the coverage target reachable by the renderer; and the curriculum over the diverse mix."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from gleam_ms.scene_builders import awkward_meshes
from gleam_ms.scene_builders.awkward_meshes import AWKWARD_SHAPES, awkward_mesh_file, build_awkward_mesh
from gleam_ms.scene_builders.catalog import MESH_EXTENSIONS, TEST_SEED_OFFSET, resolve_scenes
from gleam_ms.tools.scene_check import check_scene
from gleam_ms.scene_builders.diverse import FAMILIES

REPO = Path(__file__).resolve().parents[1]
SWEEP_CAMERA = dict(camera_width=64, camera_height=64)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A fresh scene cache for the module (the meshes are written into it on first use)."""
    folder = tmp_path_factory.mktemp("awkward-cache")
    patch = pytest.MonkeyPatch()
    patch.setenv("GLEAM_MS_CACHE", str(folder))
    yield folder
    patch.undo()


@pytest.fixture(scope="module")
def checks(cache):
    """One scene check (maps + oracle sweep) per awkward mesh of ``awkward:test``."""
    meshes = [s for s in resolve_scenes("awkward:test") if s.kind == "awkward_mesh"]
    return {s.program: check_scene(s, SWEEP_CAMERA, oracle_keyframes=0) for s in meshes}


def test_awkward_test_holds_diverse_test_houses_then_the_meshes():
    sources = resolve_scenes("awkward:test")
    diverse, meshes = sources[:12], sources[12:]
    assert [s.program for s in meshes] == list(AWKWARD_SHAPES) and len(meshes) >= 3
    assert all(s.kind == "awkward_mesh" and s.group == "awkward-mesh" for s in meshes)
    assert all(s.kind == "diverse" and s.seed >= TEST_SEED_OFFSET for s in diverse)
    assert sorted({s.program for s in diverse}) == sorted(FAMILIES)
    # N counts the diverse houses per family; the meshes are always there.
    assert len(resolve_scenes("awkward:test:1")) == len(FAMILIES) + len(AWKWARD_SHAPES)
    assert [s.name for s in resolve_scenes("awkward:test:0")] == [s.name for s in meshes]
    assert resolve_scenes("awkward-l-loft") == [meshes[list(AWKWARD_SHAPES).index("l-loft")]]
    with pytest.raises(ValueError, match="awkward-<shape>"):
        resolve_scenes("awkward-dome")
    formats = [fmt for _, fmt, _ in AWKWARD_SHAPES.values()]
    assert len(set(formats)) == len(formats) and set(formats) <= set(MESH_EXTENSIONS)


def test_mesh_files_are_deterministic_written_once_and_versioned(tmp_path, monkeypatch):
    first = {s: awkward_mesh_file(s, tmp_path / "a") for s in AWKWARD_SHAPES}
    second = {s: awkward_mesh_file(s, tmp_path / "b") for s in AWKWARD_SHAPES}
    for shape in AWKWARD_SHAPES:
        assert first[shape].read_bytes() == second[shape].read_bytes(), shape
        assert first[shape].parent == tmp_path / "a" / "awkward"
    path = first["l-loft"]
    stamp = path.stat().st_mtime_ns
    assert awkward_mesh_file("l-loft", tmp_path / "a") == path and path.stat().st_mtime_ns == stamp
    path.unlink()
    assert awkward_mesh_file("l-loft", tmp_path / "a").read_bytes() == second["l-loft"].read_bytes()
    monkeypatch.setattr(awkward_meshes, "AWKWARD_MESH_VERSION", awkward_meshes.AWKWARD_MESH_VERSION + 1)
    assert awkward_mesh_file("l-loft", tmp_path / "a") != path
    assert not list((tmp_path / "a" / "awkward").glob(".*"))  # no temporary files left behind


def test_files_use_their_formats_conventions(tmp_path):
    """Hall in centimetres, loft Y up (glTF), ring with inconsistent winding; the loader undoes the first two."""
    geometries = {s: src.geometry(tmp_path) for s in AWKWARD_SHAPES
                  for src in resolve_scenes(f"awkward-{s}")}
    assert geometries["round-hall"].metadata["units"] == "cm"
    assert geometries["l-loft"].metadata["up_axis"] == "y"
    for geometry in geometries.values():
        lo, hi = np.asarray(geometry.bounds)
        area = float(np.prod(hi[:2] - lo[:2]))
        assert 80 <= area <= 500 and 2.4 <= hi[2] <= 5.0, (geometry.name, lo, hi)
    ring = trimesh.load(awkward_mesh_file("courtyard-ring", tmp_path), force="mesh", process=False)
    assert not ring.is_winding_consistent
    assert math.isnan(geometries["round-hall"].metadata["ceiling_z"])  # no ceiling


def _off_grid_share(values: np.ndarray) -> float:
    return float(np.mean(np.abs(values * 10 - np.round(values * 10)) > 1e-3))


@pytest.mark.parametrize("shape", list(AWKWARD_SHAPES))
def test_walls_are_off_the_grid(shape):
    builder, _, _ = AWKWARD_SHAPES[shape]
    xy = np.asarray(builder().vertices)[:, :2]
    assert _off_grid_share(xy.ravel()) > 0.5


def _ceiling_covers(mesh: trimesh.Trimesh, xy: np.ndarray) -> bool:
    """Whether some triangle of ``mesh`` lies over the point ``xy`` (barycentric test in the xy plane)."""
    tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces)][:, :, :2]
    v0, v1, v2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], xy - tri[:, 0]
    den = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    ok = np.abs(den) > 1e-12
    a = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / np.where(ok, den, 1)
    b = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / np.where(ok, den, 1)
    return bool(np.any(ok & (a >= 0) & (b >= 0) & (a + b <= 1)))


def _ring_point(local_xy, centre_shift: np.ndarray) -> np.ndarray:
    """A point of the ring's plan in the loaded scene's frame (turned, shifted, then centred by the loader)."""
    c, s = math.cos(math.radians(23.7)), math.sin(math.radians(23.7))
    x, y = local_xy
    return np.array([c * x - s * y + 3.217, s * x + c * y - 1.093]) + centre_shift


def test_courtyard_is_open_to_the_sky_and_the_entrance_to_the_outside(checks, cache):
    source = resolve_scenes("awkward-courtyard-ring")[0]
    geometry = source.geometry(cache)
    lo, hi = build_awkward_mesh("courtyard-ring").bounds
    shift = -(lo[:2] + hi[:2]) / 2
    ceiling = trimesh.load(geometry.ceiling_mesh_path, force="mesh", process=False)
    assert not _ceiling_covers(ceiling, _ring_point((0.28, 0.24), shift))   # courtyard centre
    assert _ceiling_covers(ceiling, _ring_point((-6.3, 3.5), shift))       # a room of the ring
    maps = checks["courtyard-ring"]["maps"]
    origin = maps["origin_xy"]

    def cell(local_xy):
        return tuple(np.floor((_ring_point(local_xy, shift) - origin) / 0.1).astype(int))

    gate_in, gate_out = cell((0.27, -6.91 + 0.6)), cell((0.27, -6.91 - 0.3))
    assert maps["occupancy"][cell((-3.5, -6.91 + 0.15))]  # the outer wall beside the entrance: the frame is right
    assert maps["navigable"][gate_in] and maps["navigable"][cell((0.28, 0.24))]
    assert not maps["occupancy"][gate_out] and not maps["floor"][gate_out]  # the opening leads outside
    assert not maps["navigable"][gate_out]


@pytest.mark.parametrize("shape", list(AWKWARD_SHAPES))
def test_mesh_loads_with_one_navigable_component_and_oracle_reaches_the_layout(checks, shape):
    result = checks[shape]
    report, maps = result["report"], result["maps"]
    assert report["layout_cells"] > 300 and report["navigable_m2"] > 80, report
    # One component of free floor at flight height (no sealed pockets), and it holds the start area.
    labels, count = ndimage.label(maps["floor"] & ~maps["occupancy"])
    sizes = np.bincount(labels.ravel())[1:]
    assert sizes.max() >= 0.995 * sizes.sum(), sorted(sizes)[-3:]
    assert ndimage.label(maps["navigable"])[1] == 1
    main = labels == 1 + int(np.argmax(sizes))
    assert maps["start_area"].any() and (maps["start_area"] <= (maps["navigable"] & main)).all()
    assert report["oracle_coverage"] >= 0.97, report
    # The observable 3D target is what the rig sees: even 64 px cameras from 1 m apart render nearly all of it.
    assert report["oracle_coverage_3d"] >= 0.95 and report["observable_share_3d"] < 1.0, report


def _train_script():
    spec = importlib.util.spec_from_file_location("train_ppo_for_tests", REPO / "examples" / "train_ppo.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the file runs
    spec.loader.exec_module(module)
    return module


def test_curriculum_stages_resolve_over_the_mix_with_train_splits_only():
    script = _train_script()
    stages = {st: resolve_scenes(script.scene_specs(script.parse_args(["--curriculum", st])))
              for st in ("stage1", "stage2")}
    held_out = {s.name for s in resolve_scenes(["awkward:test", "procthor:test"])}
    for stage, sources in stages.items():
        assert all(s.kind in ("procedural", "diverse") and s.seed < TEST_SEED_OFFSET for s in sources), stage
        assert not held_out & {s.name for s in sources}
        assert {s.kind for s in sources} == {"procedural", "diverse"}, stage
    families = {s.program for st in stages.values() for s in st if s.kind == "diverse"}
    assert families == set(FAMILIES)
    names = [s.name for st in stages.values() for s in st]
    assert len(names) == len(set(names)) == len(resolve_scenes("gleambench-like:train"))
