"""SurfaceCoverage3D.update, which skips voxels already seen, against the plain mark-every-point update it replaced."""

from __future__ import annotations

import pytest
import torch
from conftest import devices

from gleam_ms.ops.depth import depth_to_points
from gleam_ms.ops.metrics import SurfaceCoverage3D


def reference_update(hit: torch.Tensor, surface: torch.Tensor, origin: torch.Tensor, size: torch.Tensor,
                     points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Marks every valid in-grid point's voxel in ``hit`` (B, X, Y, Z); returns the new surface voxels per env (B,)."""
    B, X, Y, Z = hit.shape
    ijk = torch.floor((points - origin[:, None]) / size[:, None])
    keep = valid & ((ijk >= 0) & (ijk < torch.tensor([X, Y, Z], dtype=ijk.dtype))).all(-1)
    env = torch.nonzero(keep)[:, 0]
    ijk = ijk[keep].long()
    before = int((hit & surface).sum())
    counts = (hit & surface).flatten(1).sum(1)
    hit[env, ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    assert int((hit & surface).sum()) >= before
    return (hit & surface).flatten(1).sum(1) - counts


# The second grid has more than 2^24 voxels in all, and its points land near the far end of the first axis, so its
# keys pass 2^24: float32 keys would round them (the update switches to float64 keys there).
@pytest.mark.parametrize("shape, shift_cells", [((20, 17, 9), 0), ((260, 260, 100), 240)])
@pytest.mark.parametrize("device", devices())
def test_update_equals_marking_every_point(device, shape, shift_cells):
    g = torch.Generator().manual_seed(0)
    B = 3
    coverage = SurfaceCoverage3D(B, shape, device=device)
    surface = [torch.nonzero(torch.rand(shape, generator=g) < 0.3) for _ in range(B)]
    origin = torch.rand(B, 3, generator=g) - 0.5
    size = 0.1 + 0.05 * torch.rand(B, 3, generator=g)
    origin[:, 0] -= shift_cells * size[:, 0]
    coverage.reset(torch.arange(B), surface, origin, size)
    hit = torch.zeros(B, *shape, dtype=torch.bool)
    seen = torch.zeros(B)
    for keyframe in range(5):
        depth = torch.rand(B, 4, 12, 12, generator=g) * 3.0
        depth[torch.rand(depth.shape, generator=g) < 0.1] = 0.0
        K = torch.tensor([[6.0, 0, 6], [0, 6.0, 6], [0, 0, 1]]).expand(4, 3, 3)
        poses = torch.eye(4).repeat(B, 4, 1, 1)
        poses[..., :3, :3] = torch.linalg.qr(torch.randn(B, 4, 3, 3, generator=g)).Q
        poses[..., :3, 3] = torch.rand(B, 4, 3, generator=g) * 1.5
        points, valid = depth_to_points(depth, K, poses, far_m=2.5, stride=1 + keyframe % 2)
        if keyframe == 3:
            points = points.clone()
            points[0, :5] = float("nan")  # non-finite points: never inside
        mask = torch.tensor([True, keyframe != 2, True])
        coverage.update(points.to(device), valid.to(device), env_mask=mask.to(device))
        seen += reference_update(hit, coverage.surface.cpu(), origin, size, points, valid & mask[:, None])
        assert torch.equal(coverage.hit.cpu(), hit), keyframe
        assert torch.equal(coverage._seen_surface.cpu(), seen), keyframe
        expected = seen / coverage.surface.cpu().flatten(1).sum(1)
        assert torch.equal(coverage.coverage().cpu(), expected.float())
    assert 0 < float(coverage.coverage().min()) and int(hit.sum()) > 100
    coverage.reset(torch.tensor([1]))
    assert not coverage.hit[1].any() and coverage.hit[0].any() and float(coverage.coverage()[1]) == 0.0
