"""Meshes we did not generate: they load, the drone starts in the main space, and the coverage target is reachable.

The meshes (``tests/awkward_meshes.py``) are built here with trimesh, off the 0.1 m grid: a furnished house whose
ceiling and floor overhang thick exterior walls, a walls-only house without a ceiling and with door gaps to the
outside, a large office floor with sealed rooms and open entrances, and a box room whose normals face out.
The oracle sweep renders depth with the task itself at viewpoints over the navigable area and fuses it into the
task's map: it must reach >= 0.97 of the layout, i.e. the ground truth asks only for what the cameras can see.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage

from awkward_meshes import ALL, write_mesh
from gleam_ms.scene_builders.catalog import resolve_scenes
from gleam_ms.tools.scene_check import check_scene, sweep_viewpoints
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, compute_maps_2d
from gleam_ms.scene_builders.room_programs import PROGRAMS

pytestmark = pytest.mark.render
SWEEP_CAMERA = dict(camera_width=64, camera_height=64)


@pytest.fixture(scope="module")
def mesh_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("awkward")
    return {name: write_mesh(name, folder) for name in ALL}


@pytest.fixture(scope="module")
def checks(mesh_dir):
    """One scene check (maps + oracle sweep) per awkward mesh, computed once for the module."""
    return {name: check_scene(resolve_scenes(path)[0], SWEEP_CAMERA, oracle_keyframes=0) for name, path in mesh_dir.items()}


@pytest.mark.parametrize("name", sorted(ALL))
def test_awkward_mesh_loads_and_oracle_reaches_the_layout(checks, name):
    result = checks[name]
    report, maps = result["report"], result["maps"]
    assert report["layout_cells"] > 100 and report["navigable_m2"] > 10
    # One navigable component; every start cell lies in it, deep enough from obstacles.
    assert ndimage.label(maps["navigable"])[1] == 1
    assert maps["start_area"].any() and (maps["start_area"] <= maps["navigable"]).all()
    # Every layout cell borders free space the drone can reach.
    reach = maps["reachable_free"]
    grown = ndimage.binary_dilation(reach, structure=ndimage.generate_binary_structure(2, 1))
    assert (maps["layout"] <= grown).all()
    assert report["oracle_coverage"] >= 0.97, report


def test_overhanging_ceiling_does_not_make_outer_faces_targets(checks):
    maps = checks["furnished_house"]["maps"]
    # The floor slab overhangs the walls by 0.6 m: there is floor outside, but it is not reachable.
    outside = maps["floor"] & ~maps["occupancy"] & ~ndimage.binary_fill_holes(maps["navigable"] | maps["occupancy"])
    assert outside.sum() * 0.01 > 10
    assert not (maps["navigable"] & outside).any()
    # The naive outline (occupied next to any free floor cell) includes the outer faces; the layout does not.
    assert checks["furnished_house"]["report"]["observable_share"] < 0.8


def test_sealed_pockets_never_hold_starts(checks):
    maps = checks["office_pockets"]["maps"]
    drone_free = maps["floor"] & ~maps["occupancy"]
    labels, count = ndimage.label(drone_free)
    assert count >= 3  # the main floor plus sealed rooms (and the inside of hollow columns)
    main_label = np.bincount(labels[maps["navigable"]]).argmax()
    pockets = (labels > 0) & (labels != main_label)
    assert pockets.sum() * 0.01 > 5  # the two sealed rooms are 2.3 x 1.8 m each inside
    assert not (pockets & maps["start_area"]).any() and not (pockets & maps["layout"]).any()
    # Their walls' inner faces are not targets either: nothing the drone can reach borders them.
    inner_faces = maps["occupancy"] & ndimage.binary_dilation(pockets) & ~ndimage.binary_dilation(maps["reachable_free"])
    assert inner_faces.any() and not (inner_faces & maps["layout"]).any()


def test_walls_only_house_without_ceiling_loads(checks):
    maps = checks["walls_only_open"]["maps"]
    # Door gaps to the outside: the outside has no floor, so it is neither inside nor navigable.
    assert maps["navigable"].sum() * 0.01 > 35
    assert not maps["navigable"][maps["occupancy"]].any()


def test_outward_normal_room_renders_from_inside(mesh_dir):
    """SAPIEN culls back faces: without double-sided rendering the cameras see nothing in this room."""
    import gymnasium as gym

    import gleam_ms  # noqa: F401

    env = gym.make("GLEAM-Explore-v0", scenes=[resolve_scenes(mesh_dir["outward_box_room"])[0]], num_envs=1,
                   obs_mode="depth", render_backend="cpu", **SWEEP_CAMERA)
    try:
        obs, _ = env.reset(seed=0)
        depth = torch.stack([obs["sensor_data"][f"depth_cam_{i}"]["depth"] for i in range(4)]).float()
        hit = (depth > 0) & (depth < 6000)  # millimetres; the room is at most 6.4 m across diagonally
        assert hit.float().mean() > 0.99
    finally:
        env.close()


@pytest.mark.parametrize("program", sorted(PROGRAMS))
def test_every_procedural_program_oracle_sweep(program):
    report = check_scene(resolve_scenes(f"procthor-{program}:test:1")[0], SWEEP_CAMERA, oracle_keyframes=0)["report"]
    assert report["oracle_coverage"] >= 0.97, report
    # The observable 3D target is what the rig sees: even 64 px cameras from 1 m apart render nearly all of it.
    assert report["oracle_coverage_3d"] >= 0.95 and report["observable_share_3d"] < 1.0, report


def test_sweep_viewpoints_one_per_block():
    nav = np.zeros((40, 30), bool)
    nav[3:37, 4:26] = True
    nav[10:12, 4:26] = False
    views = sweep_viewpoints(nav, 0.1, 1.0)
    assert nav[views[:, 0], views[:, 1]].all()
    blocks = {tuple(v) for v in views // 10}
    assert len(blocks) == len(views)
    held = {tuple(c) for c in np.argwhere(nav) // 10}
    assert blocks == held


def test_user_interior_point_picks_the_component(mesh_dir):
    geometry = resolve_scenes(mesh_dir["office_pockets"])[0].geometry()
    default = compute_maps_2d(geometry, GroundTruthConfig())
    drone_free = default["floor"] & ~default["occupancy"]
    labels, _ = ndimage.label(drone_free)
    main_label = np.bincount(labels[default["navigable"]]).argmax()
    sizes = np.bincount(labels.ravel())
    sizes[[0, main_label]] = 0
    depth = ndimage.distance_transform_edt(labels == sizes.argmax())
    centre = np.unravel_index(depth.argmax(), depth.shape)  # the middle of the largest sealed room
    xy = tuple(default["origin_xy"] + (np.asarray(centre) + 0.5) * 0.1)
    picked = compute_maps_2d(geometry, GroundTruthConfig(interior_point_xy=xy))
    assert picked["navigable"].any() and not (picked["navigable"] & default["navigable"]).any()
    with pytest.raises(ValueError, match="interior_point_xy"):
        compute_maps_2d(geometry, GroundTruthConfig(interior_point_xy=(1e3, 1e3)))


def test_env_interior_point_and_check_cli(mesh_dir, tmp_path):
    """``gym.make(..., interior_point_xy=...)`` starts the drone in that component; the check CLI writes JSON/PNG."""
    import json

    import gymnasium as gym

    import gleam_ms  # noqa: F401
    from gleam_ms.tools.scene_check import main

    source = resolve_scenes(mesh_dir["office_pockets"])[0]
    default = compute_maps_2d(source.geometry(), GroundTruthConfig())
    labels, _ = ndimage.label(default["floor"] & ~default["occupancy"])
    main_label = np.bincount(labels[default["navigable"]]).argmax()
    sizes = np.bincount(labels.ravel())
    sizes[[0, main_label]] = 0
    depth = ndimage.distance_transform_edt(labels == sizes.argmax())
    centre = np.asarray(np.unravel_index(depth.argmax(), depth.shape))
    xy = default["origin_xy"] + (centre + 0.5) * 0.1
    env = gym.make("GLEAM-Explore-v0", scenes=[source], num_envs=1, obs_mode="none", render_backend="cpu",
                   interior_point_xy=tuple(float(v) for v in xy), **SWEEP_CAMERA)
    try:
        env.reset(seed=0)
        cell = np.floor((env.unwrapped.agent_xy[0].numpy() - default["origin_xy"]) / 0.1).astype(int)
        assert labels[cell[0], cell[1]] == sizes.argmax()  # inside the sealed room, not on the main floor
    finally:
        env.close()

    out_json, out_png = tmp_path / "check.json", tmp_path / "check.png"
    assert main([mesh_dir["outward_box_room"], "--json", str(out_json), "--png", str(out_png),
                 "--camera-size", "64"]) == 0
    report = json.loads(out_json.read_text())[0]
    assert 0.97 <= report["oracle_coverage"] <= 1.0 and out_png.stat().st_size > 1000
    # In one room the privileged oracle's 50-keyframe episode sees as much as the unlimited 1 m sweep (both at the
    # check's 64^2 cameras, whose sparse far pixels miss voxels either way).
    assert report["oracle_50_coverage_3d"] >= report["oracle_coverage_3d"] - 0.02


def test_check_cli_and_config_reject_bad_input():
    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.tools.scene_check import main

    with pytest.raises(ValueError, match="--spacing"):
        main(["procthor-4-room:test:1", "--spacing", "0"])
    with pytest.raises(ValueError, match="scene spec|valid scene specs"):
        main(["procthor-nonsense:test"])
    with pytest.raises(ValueError, match="coverage_tolerance_m"):
        ExploreConfig(coverage_tolerance_m=-0.1)
