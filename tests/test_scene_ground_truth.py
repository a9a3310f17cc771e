"""Ground truth on a hand-made box room (exact answers) and on the same room as a mesh."""

from __future__ import annotations

import numpy as np
import torch
import pytest

from gleam_ms.core.scene import SceneGeometry
from gleam_ms.scene_builders.export import geometry_to_trimesh
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, compute_ground_truth, compute_maps_2d


def _box(x0, x1, y0, y1, z0, z1):
    return [(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2]


def room_geometry(offset: float = 0.0) -> SceneGeometry:
    """A 4 m x 3 m room (inner faces at x = +-2, y = +-1.5), walls 0.1 m thick, 2.6 m high, a pillar
    (0.4 m square at x in [0, 0.4], y in [0, 0.4]) and a low table (0.75 m)."""
    b, k = [], []
    t, H = 0.1, 2.6
    b += [_box(-2 - t, 2 + t, -1.5 - t, 1.5 + t, -0.05, 0.0)]; k += ["floor"]
    b += [_box(-2 - t, 2 + t, -1.5 - t, 1.5 + t, H, H + 0.05)]; k += ["ceiling"]
    b += [_box(-2 - t, -2, -1.5 - t, 1.5 + t, 0, H), _box(2, 2 + t, -1.5 - t, 1.5 + t, 0, H),
          _box(-2, 2, -1.5 - t, -1.5, 0, H), _box(-2, 2, 1.5, 1.5 + t, 0, H)]; k += ["wall"] * 4
    b += [_box(0.0, 0.4, 0.0, 0.4, 0, H)]; k += ["furniture"]
    b += [_box(-1.5, -0.7, -1.0, -0.5, 0, 0.75)]; k += ["furniture"]
    boxes = np.array(b, np.float32)
    boxes[:, :2] += offset
    lo, hi = boxes[:, :3] - boxes[:, 3:], boxes[:, :3] + boxes[:, 3:]
    return SceneGeometry(name="test-room", boxes=boxes, box_kinds=k, bounds=np.stack([lo.min(0), hi.max(0)]),
                         metadata={"footprint_rects": [[-2.0 + offset, -1.5 + offset, 2.0 + offset, 1.5 + offset]]})


CFG = GroundTruthConfig(num_surface_points=20_000, voxel_size_m=None, voxel_resolution=64)


def test_box_maps_exact():
    g = room_geometry()
    gt = compute_ground_truth(g, CFG)
    c = gt.cell_size_m
    assert gt.shape == gt.navigable.shape == gt.layout.shape
    # grid covers the bounds with a margin
    assert np.all(gt.origin_xy <= g.bounds[0, :2] - c + 1e-6)
    top = gt.origin_xy + np.array(gt.shape) * c
    assert np.all(top >= g.bounds[1, :2] + c - 1e-6)
    occ = gt.occupancy
    # pillar: exactly the 4 x 4 cells of [0, 0.4]^2
    i0, j0 = gt.world_to_cell(np.array([0.05, 0.05]))
    assert occ[i0 : i0 + 4, j0 : j0 + 4].all()
    assert not occ[i0 - 1, j0 + 1] and not occ[i0 + 4, j0 + 1] and not occ[i0 + 1, j0 - 1]
    # the low table is not an obstacle at flight height, and its cells stay navigable
    ti, tj = gt.world_to_cell(np.array([-1.1, -0.75]))
    assert not occ[ti, tj] and gt.navigable[ti, tj]
    # navigable: inside, free, farther than the drone radius from band geometry
    assert not (gt.navigable & occ).any()
    assert not gt.navigable[i0 - 1, j0 + 1]  # centre 0.05 m from the pillar
    assert gt.navigable[i0 - 2, j0 + 1]  # centre 0.15 m from the pillar
    centres = gt.cell_centre(np.argwhere(gt.navigable))
    assert np.all(np.abs(centres[:, 0]) <= 2 - 0.1 + 1e-6) and np.all(np.abs(centres[:, 1]) <= 1.5 - 0.1 + 1e-6)
    # interior area: (4 - 0.2) x (3 - 0.2) minus the padded pillar, in 0.1 m cells
    assert abs(gt.navigable.sum() * c * c - (3.8 * 2.8 - 0.36 - 4 * 0.4 * 0.1 - np.pi * 0.01)) < 0.3
    # layout: obstacle cells that touch free inside space: pillar ring (12 cells) + inner wall faces
    assert gt.layout[i0 : i0 + 4, j0 : j0 + 4].sum() == 12
    assert not gt.layout[i0 + 1, j0 + 1]
    assert (gt.layout <= occ).all()
    # reference layout: hollow outline of all occupancy (includes outer wall faces)
    assert (gt.layout_reference <= occ).all() and gt.layout_reference.sum() > gt.layout.sum()
    # start area: eroded by the start margin, inside the navigable space
    assert gt.start_area.any() and (gt.start_area <= gt.navigable).all()
    sc = gt.cell_centre(np.argwhere(gt.start_area))
    assert np.all(np.abs(sc[:, 0]) <= 2 - 0.1 - 0.3 + 1e-6)
    # margins: first/last rows and columns are never navigable
    assert not gt.navigable[[0, -1]].any() and not gt.navigable[:, [0, -1]].any()


def test_surface_points_and_voxels():
    g = room_geometry()
    gt = compute_ground_truth(g, CFG)
    P = gt.surface_points
    assert P.shape == (CFG.num_surface_points, 3) and P.dtype == np.float32
    # all points inside the building footprint (outer wall faces dropped) and on visible surfaces
    assert np.all(np.abs(P[:, 0]) <= 2.0 + 1e-5) and np.all(np.abs(P[:, 1]) <= 1.5 + 1e-5)
    assert np.all(P[:, 2] >= -1e-5) and np.all(P[:, 2] <= 2.6 + 1e-5)
    pil = (P[:, 0] > 0.01) & (P[:, 0] < 0.39) & (P[:, 1] > 0.01) & (P[:, 1] < 0.39)
    assert not pil.any()  # nothing inside the pillar (its top is under the ceiling, its bottom on the floor)
    assert 0.1 < (np.abs(P[:, 2]) < 1e-5).mean() < 0.25  # the floor (~17 % of the visible area) is included
    no_floor = compute_ground_truth(g, GroundTruthConfig(num_surface_points=5000, voxel_size_m=None, voxel_resolution=32,
                                                         surface_include_floor=False))
    assert not (np.abs(no_floor.surface_points[:, 2]) < 1e-5).any() or \
        (np.abs(no_floor.surface_points[:, 2]) < 1e-5).mean() < 0.02  # only the table/pillar feet remain hidden
    V = gt.surface_voxels
    assert V.dtype == np.int32 and V.shape[1] == 3 and len(V) > 0
    assert np.all(V >= 0) and np.all(V < np.array(gt.voxel_shape))
    assert gt.voxel_shape == (64, 64, 64)
    assert np.allclose(gt.voxel_origin + np.array(gt.voxel_shape) * gt.voxel_size_m, g.bounds[1], atol=1e-4)
    # every voxel of a surface point is a surface voxel or an interior one that was removed; the points' voxels
    # are (nearly) all in the set
    idx = np.clip(np.floor((P - gt.voxel_origin) / gt.voxel_size_m).astype(int), 0, 63)
    key = lambda a: a[:, 0] * 64 * 64 + a[:, 1] * 64 + a[:, 2]  # noqa: E731
    assert np.isin(key(idx), key(V)).mean() > 0.98
    # interior voxels removed: no voxel whose 6 neighbours are all in the set
    s = set(key(V).tolist())
    full = [v for v in V if all(key(np.array([v + d]))[0] in s for d in np.vstack([np.eye(3, dtype=int), -np.eye(3, dtype=int)]))]
    assert not full
    # fixed voxel size
    g2 = compute_ground_truth(g, GroundTruthConfig(num_surface_points=1000, voxel_size_m=0.2))
    assert np.allclose(g2.voxel_size_m, 0.2) and np.all(np.array(g2.voxel_shape) * 0.2 >= g.bounds[1] - g.bounds[0] - 1e-6)


def test_deterministic():
    g = room_geometry()
    a, b = compute_ground_truth(g, CFG), compute_ground_truth(g, CFG)
    assert np.array_equal(a.surface_points, b.surface_points) and np.array_equal(a.surface_voxels, b.surface_voxels)


def test_mesh_scene_matches_boxes(tmp_path):
    pytest.importorskip("trimesh")
    g = room_geometry(offset=0.033)  # off the cell grid: faces exactly on cell edges are ambiguous for meshes
    mesh = geometry_to_trimesh(g, include_ceiling=True, colour=False)
    p = tmp_path / "room.ply"
    mesh.export(str(p))
    gm = SceneGeometry(name="test-room-mesh", mesh_path=str(p), bounds=g.bounds)
    box = compute_maps_2d(g, CFG)
    msh = compute_maps_2d(gm, CFG)
    assert np.array_equal(box["origin_xy"], msh["origin_xy"])

    def iou(a, b):
        return (a & b).sum() / max(1, (a | b).sum())

    assert iou(box["occupancy"], msh["occupancy"]) > 0.9
    assert iou(box["navigable"], msh["navigable"]) > 0.9
    assert iou(box["inside"], msh["inside"]) > 0.9
    # the pillar is filled solid even though the mesh only has its faces
    i0, j0 = np.floor((np.array([0.2, 0.2]) - msh["origin_xy"]) / 0.1).astype(int)
    assert msh["occupancy"][i0, j0]
    gtm = compute_ground_truth(gm, GroundTruthConfig(num_surface_points=5000, voxel_size_m=None, voxel_resolution=32))
    assert len(gtm.surface_points) == 5000 and len(gtm.surface_voxels) > 0


def test_heterogeneous_batch_pads_collision_not_free():
    """A smaller scene in a batch with a larger one: the padding is collision, never free space."""
    from gleam_ms.scene_builders.procedural import generate_apartment
    from gleam_ms.scene_builders.scene_tensors import stack_ground_truth

    small, large = generate_apartment("4-room", 3), generate_apartment("12-room", 3)
    gts = [compute_ground_truth(g, GroundTruthConfig(num_surface_points=1000, voxel_size_m=None, voxel_resolution=16))
           for g in (small, large)]
    assert gts[0].shape[0] < gts[1].shape[0] or gts[0].shape[1] < gts[1].shape[1]
    batch = stack_ground_truth(gts, coverage_protocol="layout", drone_radius_m=0.1, device="cpu",
                               geometries=[small, large])
    h, w = gts[0].shape
    pad = torch.ones(batch.shape, dtype=torch.bool)
    pad[:h, :w] = False
    assert batch.collision[0][pad].all() and not batch.layout[0][pad].any()
