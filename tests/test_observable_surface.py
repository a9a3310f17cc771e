"""The observable 3D target against a scalar line-of-sight loop, on a room small enough to check every segment.

The room (2.03 x 1.67 m, 2.3 m high, off the 0.1 m grid) holds a table whose 10 cm top is two voxel layers thick
(its lower layer faces only the floor, and the floor under it is hidden from 1.5 m) and a 2 m cabinet whose top
no camera at 1.5 m can see. The oracle walks every (viewpoint, surface voxel) pair in Python and samples the
segment densely: a different method from the batched exact traversal it checks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gleam_ms.core.scene import SceneGeometry
from gleam_ms.scene_builders.ground_truth import (GroundTruthConfig, compute_ground_truth, compute_maps_2d,
                                                  occupied_voxels, surface_voxels_of_grid, sweep_viewpoints)
from gleam_ms.scene_builders.observable_surface import RigVisibility, observable_voxels
from gleam_ms.scene_builders.surfaces import SceneSurfaces

X0, X1, Y0, Y1, HEIGHT = -1.013, 1.017, -0.827, 0.843, 2.3
TABLE = (-0.75, 0.05, -0.65, -0.15, 0.70, 0.80)  # x0 x1 y0 y1 z0 z1 of the top slab
CABINET = (0.45, 0.85, 0.30, 0.65, 0.0, 2.0)


def _box(x0, x1, y0, y1, z0, z1):
    return [(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2]


def room() -> SceneGeometry:
    t = 0.1
    boxes = [_box(X0 - t, X1 + t, Y0 - t, Y1 + t, -0.05, 0.0), _box(X0 - t, X1 + t, Y0 - t, Y1 + t, HEIGHT, HEIGHT + 0.05),
             _box(X0 - t, X0, Y0 - t, Y1 + t, 0, HEIGHT), _box(X1, X1 + t, Y0 - t, Y1 + t, 0, HEIGHT),
             _box(X0, X1, Y0 - t, Y0, 0, HEIGHT), _box(X0, X1, Y1, Y1 + t, 0, HEIGHT),
             _box(*TABLE), _box(TABLE[0], TABLE[0] + 0.05, TABLE[2], TABLE[2] + 0.05, 0.0, TABLE[4]),
             _box(*CABINET)]
    kinds = ["floor", "ceiling"] + ["wall"] * 4 + ["furniture"] * 3
    arr = np.array(boxes, np.float32)
    lo, hi = arr[:, :3] - arr[:, 3:], arr[:, :3] + arr[:, 3:]
    return SceneGeometry(name="test-observable-room-v1", boxes=arr, box_kinds=kinds,
                         bounds=np.stack([lo.min(0), hi.max(0)]), metadata={"footprint_rects": [[X0, Y0, X1, Y1]]})


CFG = GroundTruthConfig(num_surface_points=5_000)
RIG = RigVisibility(CFG.flight_height_m, CFG.camera_near_m, CFG.camera_far_m, CFG.camera_vfov_rad / 2,
                    nearest_viewpoints=10 ** 6, segments_per_voxel=10 ** 6)  # every viewpoint, no cap


@pytest.fixture(scope="module")
def scene():
    geometry = room()
    from gleam_ms.scene_builders.ground_truth import _voxel_frame

    origin, size, shape = _voxel_frame(geometry.bounds, CFG)
    surfaces = SceneSurfaces(geometry, CFG)
    dense = surfaces.dense_points(size / 2.0, np.random.default_rng(1), voxel_frame=(origin, size))
    grid = occupied_voxels(dense, origin, size, shape)
    maps = compute_maps_2d(geometry, CFG)
    views = sweep_viewpoints(maps["navigable"], CFG.cell_size_m, CFG.viewpoint_spacing_m)
    eyes_xy = maps["origin_xy"].astype(np.float64) + (views + 0.5) * CFG.cell_size_m
    return dict(geometry=geometry, grid=grid, surface=surface_voxels_of_grid(grid), origin=origin, size=size,
                eyes_xy=eyes_xy)


def _scalar_visible(scene) -> np.ndarray:
    """The definition, one pair at a time: in range, within the elevation limit, and the segment to the voxel's
    (inset) nearest point meets no other occupied voxel, as a closed box (touching an edge or corner counts)."""
    grid, origin, size = scene["grid"], scene["origin"], scene["size"]
    inset = 0.1
    tan_limit = math.tan(RIG.max_elevation_rad)
    near = np.array(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij")).reshape(3, -1).T
    out = np.zeros(len(scene["surface"]), bool)
    for n, ijk in enumerate(scene["surface"]):
        lo = origin + (ijk + inset) * size
        hi = origin + (ijk + 1 - inset) * size
        for x, y in scene["eyes_xy"]:
            eye = np.array([x, y, RIG.flight_height_m])
            end = np.minimum(np.maximum(eye, lo), hi)
            delta = end - eye
            length = float(np.linalg.norm(delta))
            if not (RIG.near_m <= length <= RIG.far_m) or abs(delta[2]) > tan_limit * np.hypot(*delta[:2]) + 1e-6:
                continue
            # Candidates: every voxel next to one holding a point of the segment sampled at a fifth of a voxel.
            points = eye + np.linspace(0.0, 1.0, max(2, int(5 * length / size[0])))[:, None] * delta
            cells = (np.floor((points - origin) / size).astype(int)[:, None] + near).reshape(-1, 3)
            inside = ((cells >= 0) & (cells < grid.shape)).all(1)
            cells = cells[inside]
            cells = cells[grid[cells[:, 0], cells[:, 1], cells[:, 2]]]
            eye_cell = np.floor((eye - origin) / size).astype(int)
            cells = cells[~(cells == ijk).all(1) & ~(cells == eye_cell).all(1)]
            if not _segment_meets_boxes(eye, delta, origin + cells * size, origin + (cells + 1) * size).any():
                out[n] = True
                break
    return out


def _segment_meets_boxes(start, delta, lo, hi) -> np.ndarray:
    """(K,) bool: the segment start + t * delta, t in [0, 1], meets the closed boxes [lo, hi] (K, 3) (slab test)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - start) / delta, (hi - start) / delta
    flat = delta == 0
    t_low = np.where(flat, -np.inf, np.minimum(t0, t1))
    t_high = np.where(flat, np.inf, np.maximum(t0, t1))
    within = np.where(flat, (lo <= start) & (start <= hi), True).all(1)
    enter, leave = t_low.max(1), t_high.min(1)
    return within & (enter <= leave) & (leave >= 0) & (enter <= 1)


def _voxels_of(scene, x0, x1, y0, y1, z0, z1) -> np.ndarray:
    """(M,) bool: surface voxels whose centres lie in the box."""
    centre = scene["origin"] + (scene["surface"] + 0.5) * scene["size"]
    return ((centre[:, 0] > x0) & (centre[:, 0] < x1) & (centre[:, 1] > y0) & (centre[:, 1] < y1)
            & (centre[:, 2] > z0) & (centre[:, 2] < z1))


def test_observable_voxels_match_a_scalar_line_of_sight_loop(scene):
    traced = observable_voxels(scene["grid"], scene["surface"], scene["origin"], scene["size"], scene["eyes_xy"], RIG)
    oracle = _scalar_visible(scene)
    assert 0.5 < oracle.mean() < 0.95  # the room hides a real share of its surface
    assert np.array_equal(traced, oracle), (traced != oracle).sum()


def test_hidden_surfaces_of_the_table_and_cabinet_are_not_targets(scene):
    traced = observable_voxels(scene["grid"], scene["surface"], scene["origin"], scene["size"], scene["eyes_xy"], RIG)
    x0, x1, y0, y1, z0, z1 = TABLE
    top = _voxels_of(scene, x0 + 0.1, x1 - 0.1, y0 + 0.1, y1 - 0.1, z1 - 0.1, z1 + 0.05)
    underside = _voxels_of(scene, x0 + 0.1, x1 - 0.1, y0 + 0.1, y1 - 0.1, z0 - 0.05, z0 + 0.05)
    floor_under = _voxels_of(scene, x0 + 0.2, x1 - 0.2, y0 + 0.15, y1 - 0.15, -0.1, 0.05)
    cabinet_top = _voxels_of(scene, CABINET[0] + 0.1, CABINET[1] - 0.1, CABINET[2] + 0.1, CABINET[3] - 0.1,
                             CABINET[5] - 0.1, CABINET[5] + 0.05)
    walls_at_eye_height = _voxels_of(scene, X0 - 0.1, X0 + 0.05, Y0 + 0.2, Y1 - 0.2, 1.2, 1.8)
    for name, mask in dict(underside=underside, floor_under=floor_under, cabinet_top=cabinet_top).items():
        assert mask.sum() >= 4, name
        assert not traced[mask].any(), name
    # Most of the top faces some camera (from 0.7 m away at least: the 45 degree limit); so do the walls.
    assert traced[top].mean() > 0.5 and traced[walls_at_eye_height].all(), (traced[top].mean(),)


def test_the_ground_truth_target_is_the_observable_part_of_the_surface(scene):
    gt = compute_ground_truth(scene["geometry"], CFG)
    surface = {tuple(v) for v in gt.surface_voxels.tolist()}
    observable = {tuple(v) for v in gt.observable_voxels.tolist()}
    assert observable < surface
    assert np.allclose(gt.voxel_size_m, 0.1)  # cubic voxels, as documented
    traced = observable_voxels(scene["grid"], scene["surface"], scene["origin"], scene["size"], scene["eyes_xy"], RIG)
    full = {tuple(v) for v in scene["surface"][traced].tolist()}
    # The task's target tries each voxel's nearest views only: a subset of the uncapped answer, and nearly all of it.
    assert observable <= full and len(observable) >= 0.98 * len(full)
