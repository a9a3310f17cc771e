"""The per-column reduction of the map update's hits against its per-pixel oracle (``integrate_depth(per_pixel=True)``).

Level cameras put every pixel of an image column on one azimuth, and ManiSkill's depth is a z-depth, so a wall's
pixels in one column share one depth value: ``integrate_depth`` back-projects only the first in-band pixel of each
run of equal depth down a level camera's column. The maps must be those of back-projecting every in-band pixel.
"""

from __future__ import annotations

import math

import pytest
import torch
from conftest import devices

from gleam_ms.ops.mapping import OccupancyGrid
from gleam_ms.ops.mapping_depth import in_band_run_starts, level_cameras


def rig_poses(eyes: torch.Tensor, yaws: torch.Tensor, pitch: float = 0.0) -> torch.Tensor:
    """(B, 4, 4, 4) OpenGL cam2world of four cameras per env at ``eyes`` (B, 3), yaw + k 90 deg, tilted by ``pitch``."""
    B = eyes.shape[0]
    poses = torch.zeros(B, 4, 4, 4, dtype=torch.float64)
    for b in range(B):
        for c in range(4):
            yaw = float(yaws[b]) + c * math.pi / 2
            forward = torch.tensor([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), math.sin(pitch)],
                                   dtype=torch.float64)
            right = torch.linalg.cross(forward, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
            right = right / right.norm()
            up = torch.linalg.cross(right, forward)
            if pitch == 0.0:
                up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)  # exactly level, as the task's mounts
            poses[b, c] = torch.eye(4, dtype=torch.float64)
            poses[b, c, :3, 0], poses[b, c, :3, 1], poses[b, c, :3, 2], poses[b, c, :3, 3] = right, up, -forward, eyes[b]
    return poses.float()


def wall_like_depth(B: int, size: int, generator: torch.Generator) -> torch.Tensor:
    """(B, 4, size, size) metres in whole millimetres: per column a few runs of one depth (walls, furniture fronts)
    over random returns, with missing returns (0) and far ones."""
    depth = torch.rand(B, 4, size, size, generator=generator) * 9.0
    for _ in range(3):
        top = torch.randint(0, size, (B, 4, 1, size), generator=generator)
        length = torch.randint(1, size, (B, 4, 1, size), generator=generator)
        value = torch.rand(B, 4, 1, size, generator=generator) * 7.0 + 0.2
        rows = torch.arange(size)[None, None, :, None]
        depth = torch.where((rows >= top) & (rows < top + length), value, depth)
    depth[torch.rand(depth.shape, generator=generator) < 0.05] = 0.0
    return torch.round(depth * 1000.0) / 1000.0


def both(depth, K, poses, sensor, device="cpu", **kwargs
         ) -> tuple[OccupancyGrid, OccupancyGrid, torch.Tensor, torch.Tensor]:
    B = depth.shape[0]
    oracle, columns = OccupancyGrid(B, (60, 70), device=device), OccupancyGrid(B, (60, 70), device=device)
    for grid in (oracle, columns):
        grid.origin_xy[:] = torch.tensor([-0.3, 0.2])
    hits = oracle.integrate_depth(depth, K, poses, sensor, 1.5, per_pixel=True, **kwargs)
    column_hits = columns.integrate_depth(depth, K, poses, sensor, 1.5, **kwargs)
    return oracle, columns, hits, column_hits


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("pitch", [0.0, 0.02])
def test_run_starts_give_the_per_pixel_maps_on_random_depth(seed, pitch, device):
    g = torch.Generator().manual_seed(seed)
    B, size = 2, 48
    eyes = torch.stack([torch.rand(B, generator=g) * 5 + 0.2, torch.rand(B, generator=g) * 6 + 0.4,
                        1.3 + 0.4 * torch.rand(B, generator=g)], 1)
    poses = rig_poses(eyes.double(), torch.rand(B, generator=g) * 2 * math.pi, pitch)
    K = torch.tensor([[size / 2, 0, size / 2], [0, size / 2, size / 2], [0, 0, 1.0]]).expand(4, 3, 3)
    depth = wall_like_depth(B, size, g)
    kwargs = [{}, {"far_m": 5.0}, {"env_mask": torch.tensor([True, False])}, {"carve_free_from_out_of_band": False},
              {"band_m": 0.6}, {"carve_band_m": 0.3}][seed]
    depth, K, poses, eyes = depth.to(device), K.to(device), poses.to(device), eyes.to(device)
    kwargs = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in kwargs.items()}
    oracle, columns, hits, column_hits = both(depth, K, poses, eyes[:, :2], device, **kwargs)
    assert torch.equal(hits, column_hits) and int(hits.sum()) > 20
    assert torch.equal(oracle.log_odds, columns.log_odds)
    # A second keyframe on top: the clamping and the hard evidence of hits accumulate the same way.
    depth2 = wall_like_depth(B, size, g).to(device)
    oracle.integrate_depth(depth2, K, poses, eyes[:, :2], 1.5, per_pixel=True, **kwargs)
    columns.integrate_depth(depth2, K, poses, eyes[:, :2], 1.5, **kwargs)
    assert torch.equal(oracle.log_odds, columns.log_odds)


def test_only_level_cameras_are_reduced_and_runs_are_few():
    g = torch.Generator().manual_seed(7)
    eyes = torch.tensor([[2.0, 3.0, 1.5], [3.0, 2.0, 1.5]])
    level = rig_poses(eyes.double(), torch.tensor([0.3, 1.1]))
    tilted = rig_poses(eyes.double(), torch.tensor([0.3, 1.1]), pitch=0.02)
    mixed = torch.cat([level[:1], tilted[1:]])
    assert level_cameras(level[..., :3, :3]).all() and not level_cameras(tilted[..., :3, :3]).any()
    assert level_cameras(mixed[..., :3, :3]).tolist() == [[True] * 4, [False] * 4]
    depth = wall_like_depth(2, 32, g)
    in_band = (torch.rand(depth.shape, generator=g) < 0.95) & (depth > 0)
    starts = in_band_run_starts(in_band.float(), depth, level_cameras(mixed[..., :3, :3]), torch.empty(depth.shape))
    assert set(starts.unique().tolist()) <= {0.0, 1.0}
    starts = starts.bool()
    assert torch.equal(starts[1], in_band[1]), "a tilted camera keeps every in-band pixel"
    assert bool((starts[0] <= in_band[0]).all()) and int(starts[0].sum()) < 0.5 * int(in_band[0].sum())
    # Scalar oracle of the runs: the first in-band pixel, or one whose depth differs from an in-band pixel above.
    for c in range(4):
        for u in range(32):
            for v in range(32):
                first = bool(in_band[0, c, v, u]) and not (
                    v > 0 and bool(in_band[0, c, v - 1, u]) and float(depth[0, c, v - 1, u]) == float(depth[0, c, v, u]))
                assert bool(starts[0, c, v, u]) == first


def test_traces_of_one_column_are_not_prefixes_of_each_other():
    """Why the rays stay one per hit cell: the Bresenham trace to a nearer cell of a column's ray is, most of the
    time, not a prefix of the trace to a farther cell of the same ray (both end on cells rounded from continuous
    points), so one ray per column would change the map. A trace rule with that property would make this fail."""
    from gleam_ms.ops.mapping import bresenham_cells

    g = torch.Generator().manual_seed(0)
    n = 2000
    sensor = torch.rand(n, 2, generator=g) + 50.0
    azimuth = torch.rand(n, generator=g) * 2 * math.pi
    near = torch.rand(n, generator=g) * 60 + 1
    far = near + torch.rand(n, generator=g) * 30 + 0.5
    direction = torch.stack([azimuth.cos(), azimuth.sin()], 1)
    start = torch.floor(sensor).long()
    near_ray, near_cells = bresenham_cells(start, torch.floor(sensor + near[:, None] * direction).long())
    far_ray, far_cells = bresenham_cells(start, torch.floor(sensor + far[:, None] * direction).long())
    not_prefix = 0
    for r in range(n):
        passed = near_cells[near_ray == r][:-1]  # the cells the nearer ray passes (its end is the hit)
        longer = far_cells[far_ray == r]
        not_prefix += not torch.equal(longer[: passed.shape[0]], passed)
    assert 0.5 < not_prefix / n < 0.95


def test_column_max_matches_torch_max():
    """The clearing endpoints' per-column maximum picks torch.max's value and row (the first of tied rows)."""
    from gleam_ms.ops.mapping_depth import _column_max

    g = torch.Generator().manual_seed(3)
    plane = torch.randint(0, 4, (2, 3, 17, 9), generator=g).float() / 2  # few values: many ties down a column
    plane[0, 1, 5, 2] = float("nan")
    best, row = _column_max(plane, torch.empty_like(plane))
    expected_best, expected_row = plane.max(dim=2)
    finite = ~expected_best.isnan()
    assert torch.equal(best.isnan(), ~finite) and int((~finite).sum()) == 1
    assert torch.equal(best[finite], expected_best[finite]) and torch.equal(row[finite], expected_row[finite])
    assert int((row[finite] > 0).sum()) > 10  # not all first rows
