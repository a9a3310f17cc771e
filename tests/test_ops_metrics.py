"""gleam_ms.ops.metrics on hand-computed cases."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import devices

from gleam_ms.ops.metrics import (
    SurfaceCoverage3D,
    auc,
    chamfer_distance,
    chamfer_distance_batched,
    layout_coverage,
    layout_chamfer_distance,
    near_cells,
    trajectory_length,
)


@pytest.mark.parametrize("device", devices())
def test_layout_coverage(device):
    layout = torch.zeros(2, 4, 4, dtype=torch.bool, device=device)
    layout[0, 0, :] = True  # 4 cells
    observed = torch.zeros_like(layout)
    observed[0, 0, 1:3] = True
    observed[0, 3, 3] = True  # not layout: does not count
    observed[1, 2, 2] = True  # env 1 has no layout: 0 by definition
    assert layout_coverage(observed, layout).tolist() == [0.5, 0.0]
    with pytest.raises(ValueError):
        layout_coverage(observed[0], layout[0])


def _tolerant_coverage_oracle(observed: np.ndarray, layout: np.ndarray, k: int) -> float:
    """Scalar loops: a layout cell is covered when an observed cell lies within Chebyshev distance k."""
    h, w = layout.shape
    covered = total = 0
    for i in range(h):
        for j in range(w):
            if not layout[i, j]:
                continue
            total += 1
            covered += any(observed[a, b] for a in range(max(0, i - k), min(h, i + k + 1))
                           for b in range(max(0, j - k), min(w, j + k + 1)))
    return covered / total if total else 0.0


@pytest.mark.parametrize("device", devices())
def test_layout_coverage_tolerance(device):
    # A wall face mapped one cell off: exact matching misses it, one cell of tolerance covers it.
    layout = torch.zeros(1, 6, 8, dtype=torch.bool, device=device)
    layout[0, 2, 1:7] = True
    observed = torch.zeros_like(layout)
    observed[0, 3, 1:7] = True  # the neighbouring row
    observed[0, 0, 0] = True  # two cells from the layout: never within one cell
    assert layout_coverage(observed, layout, tolerance_cells=0).item() == 0.0
    assert layout_coverage(observed, layout, tolerance_cells=1).item() == 1.0
    observed[0, 3, 4:7] = False
    observed[0, 3, 3] = False
    # cells (2, 1..3) have an observed cell within one cell (row 3, columns 1..2); (2, 4..6) do not
    assert layout_coverage(observed, layout, tolerance_cells=1).item() == pytest.approx(3 / 6)
    # diagonal neighbours count (8-neighbourhood): (2, 3) has (3, 2)
    rng = np.random.default_rng(0)
    for k in (0, 1, 2):
        lay = rng.random((3, 17, 23)) < 0.3
        obs = rng.random((3, 17, 23)) < 0.1
        got = layout_coverage(torch.as_tensor(obs, device=device), torch.as_tensor(lay, device=device), tolerance_cells=k)
        want = [_tolerant_coverage_oracle(obs[e], lay[e], k) for e in range(3)]
        assert np.allclose(got.cpu().numpy(), want, atol=1e-6)
    assert torch.equal(near_cells(observed, 0), observed)
    with pytest.raises(ValueError, match="radius_cells"):
        near_cells(observed, -1)


@pytest.mark.parametrize("device", devices())
def test_surface_coverage_3d(device):
    coverage = SurfaceCoverage3D(2, (4, 4, 4), device=device)
    surface = [np.array([[0, 0, 0], [1, 0, 0], [3, 3, 3], [2, 2, 2]]), np.zeros((0, 3), int)]
    coverage.reset(torch.tensor([0, 1]), surface, [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], [[0.5, 0.5, 0.5], [1.0, 1.0, 1.0]])
    points = torch.tensor([[[0.1, 0.2, 0.3], [0.6, 0.1, 0.1], [1.2, 0.1, 0.1], [9.0, 9.0, 9.0]],
                           [[10.5, 0.5, 0.5]] * 4], device=device)
    valid = torch.tensor([[True, True, True, True], [True] * 4], device=device)
    coverage.update(points, valid)
    # Env 0: voxels (0,0,0) and (1,0,0) of 4 surface voxels; (2,0,0) is not surface; (9,9,9) is outside.
    assert coverage.coverage().tolist() == [0.5, 0.0]
    coverage.update(torch.tensor([[[1.7, 1.7, 1.7]], [[0.0, 0.0, 0.0]]], device=device),
                    torch.ones(2, 1, dtype=torch.bool, device=device), env_mask=torch.tensor([False, True], device=device))
    assert coverage.coverage().tolist() == [0.5, 0.0]
    coverage.update(torch.tensor([[[1.7, 1.7, 1.7], [1.2, 1.2, 1.2]], [[0.0, 0.0, 0.0]] * 2], device=device),
                    torch.ones(2, 2, dtype=torch.bool, device=device))
    assert coverage.coverage().tolist() == [1.0, 0.0]
    centres = coverage.observed_voxel_centres(0).cpu()
    assert centres.shape == (5, 3) and [0.25, 0.25, 0.25] in centres.tolist()
    coverage.reset(torch.tensor([0]))  # same scene again: targets kept, hits cleared
    assert coverage.coverage().tolist() == [0.0, 0.0] and int(coverage.surface[0].sum()) == 4
    with pytest.raises(ValueError):
        coverage.reset(torch.tensor([1]), [np.array([[4, 0, 0]])], [[0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0]])


def test_surface_coverage_from_ground_truth():
    scenes = [SimpleNamespace(voxel_shape=(2, 3, 4), surface_voxels=np.array([[1, 2, 3], [0, 0, 0]]),
                              observable_voxels=np.array([[1, 2, 3]]), voxel_origin=np.zeros(3),
                              voxel_size_m=np.ones(3), surface_points=np.array([[1.5, 2.5, 3.5], [0.5, 0.5, 0.5]])),
              SimpleNamespace(voxel_shape=(5, 1, 1), surface_voxels=np.array([[4, 0, 0]]),
                              observable_voxels=np.array([[4, 0, 0]]), voxel_origin=np.ones(3),
                              voxel_size_m=np.ones(3), surface_points=np.zeros((0, 3)))]
    coverage = SurfaceCoverage3D.from_ground_truth(scenes)
    assert coverage.grid_shape == (5, 3, 4)
    coverage.update(torch.tensor([[[1.5, 2.5, 3.5]], [[0.0, 0.0, 0.0]]]), torch.ones(2, 1, dtype=torch.bool))
    assert coverage.coverage().tolist() == [1.0, 0.0]  # the observable voxel; (0, 0, 0) is not a target
    assert coverage.surface_points(0).tolist() == [[1.5, 2.5, 3.5]]  # the points of the target's voxels
    every = SurfaceCoverage3D.from_ground_truth(scenes)
    every.reset_from_ground_truth(torch.arange(2), scenes, target="all")
    every.update(torch.tensor([[[1.5, 2.5, 3.5]], [[0.0, 0.0, 0.0]]]), torch.ones(2, 1, dtype=torch.bool))
    assert every.coverage().tolist() == [0.5, 0.0] and len(every.surface_points(0)) == 2


def test_auc():
    curve = torch.tensor([[0.2, 0.4, 0.6], [0.1, 0.1, 0.1]])
    # Held at the last value up to the budget: (0.2 + 0.4 + 0.6 * 3) / 5.
    assert auc(curve, budget=5).tolist() == pytest.approx([0.48, 0.1])
    assert auc(torch.zeros(2, 0), budget=5).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError):
        auc(curve, budget=2)


@pytest.mark.parametrize("device", devices())
def test_chamfer_distance(device):
    gt = torch.tensor([[0.0, 0.0], [3.0, 4.0]], device=device)
    observed = torch.tensor([[0.0, 1.0], [3.0, 4.0], [10.0, 10.0]], device=device)
    assert chamfer_distance(gt, observed) == pytest.approx(0.5)  # (1 + 0) / 2
    assert chamfer_distance(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 2.0, 2.0]])) == pytest.approx(3.0)
    assert math.isinf(chamfer_distance(gt, torch.zeros(0, 2, device=device)))
    assert math.isnan(chamfer_distance(torch.zeros(0, 2), observed.cpu()))
    with pytest.raises(ValueError):
        chamfer_distance(gt, torch.zeros(3, 3, device=device))
    # Batched with padding: env 1 sees only its padded-out point.
    batched = chamfer_distance_batched(gt.expand(2, 2, 2), torch.tensor([[True, True], [True, False]], device=device),
                                       observed.expand(2, 3, 2),
                                       torch.tensor([[True, True, True], [False, False, True]], device=device),
                                       max_pairs=2)
    assert batched.tolist() == pytest.approx([0.5, math.hypot(10, 10)])


def test_layout_chamfer_distance_and_trajectory_length():
    layout = torch.zeros(2, 5, 5, dtype=torch.bool)
    layout[0, 0, 0] = layout[0, 4, 0] = True
    observed = torch.zeros_like(layout)
    observed[0, 0, 0] = observed[0, 1, 0] = True
    layout[1, 2, 2] = True  # env 1 observed nothing
    distance = layout_chamfer_distance(layout, observed, torch.tensor([[5.0, 5.0], [0.0, 0.0]]), 0.5)
    assert distance[0].item() == pytest.approx((0 + 3 * 0.5) / 2) and math.isinf(distance[1].item())
    lengths = torch.tensor([[1.0, 2.0, 3.0], [0.5, 0.5, 9.0]])
    assert trajectory_length(lengths).tolist() == [6.0, 10.0]
    valid = torch.tensor([[True, True, True], [True, True, False]])
    assert trajectory_length(lengths, valid).tolist() == [6.0, 1.0]


def test_surface_coverage_running_count_matches_full_recount():
    """The incremental count must equal a full recount after repeated, overlapping updates and resets."""
    torch.manual_seed(0)
    cov = SurfaceCoverage3D(2, (6, 5, 4))
    rng = np.random.default_rng(0)
    voxels = [np.argwhere(rng.random((6, 5, 4)) < 0.4), np.argwhere(rng.random((6, 5, 4)) < 0.2)]
    cov.reset(torch.arange(2), voxels, np.zeros((2, 3)), np.full((2, 3), 0.5))
    for step in range(6):
        points = torch.rand(2, 50, 3) * torch.tensor([3.4, 2.9, 2.4]) - 0.2  # some outside the grid
        valid = torch.rand(2, 50) < 0.8
        cov.update(points, valid, env_mask=torch.tensor([True, step % 2 == 0]))
        if step == 3:
            cov.reset(torch.tensor([1]))
        recount = (cov.hit & cov.surface).flatten(1).sum(1).float() / cov.surface.flatten(1).sum(1).float()
        torch.testing.assert_close(cov.coverage(), recount)
