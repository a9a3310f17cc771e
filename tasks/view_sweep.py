"""Privileged view sweeps: which 3D target voxels the rig *would* see from given poses, without moving the episode.

The privileged oracle explorer (:mod:`gleam_ms.policies.oracle`) scores candidate goals by the observable surface
they would add. It asks the task to render the four depth cameras at a pose and voxelise the points exactly as the
keyframe's 3D coverage does (:meth:`gleam_ms.ops.metrics.SurfaceCoverage3D.target_voxels_hit`), so a candidate's
gain is what stepping there adds. The maps, the episode buffers and the cached keyframe images are left as they
were, and the rig goes back to the agent's pose: a sweep between two steps changes nothing a policy or the next
step sees.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from gleam_ms.ops.depth import depth_to_points

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

__all__ = ["target_voxels_seen_from"]


def target_voxels_seen_from(task: "GleamExploreEnv", xy: torch.Tensor, yaw: torch.Tensor) -> list[torch.Tensor]:
    """Per env, the sorted flat indices of the 3D target voxels (into the env's block of the task's voxel grid)
    that the true depth images at world pose ``xy`` (B, 2) / ``yaw`` (B,) hit.

    ``task`` is a reset GleamExploreEnv. The scored grid is used (under the "observation" noise model, the true
    sensor's), with the keyframe's pixel stride and far plane.
    """
    cfg = task.cfg
    xy = torch.as_tensor(xy, dtype=torch.float32, device=task.device).reshape(task.num_envs, 2)
    yaw = torch.as_tensor(yaw, dtype=torch.float32, device=task.device).reshape(task.num_envs)
    saved_images, saved_rays = task._depth_cache, task.explorer.keyframe_rays
    try:
        task._move_rig(xy, yaw)
        depth_m, intrinsic, cam2world = task._render_rays()
        points, valid = depth_to_points(depth_m, intrinsic, cam2world, far_m=cfg.camera_far_m,
                                        stride=cfg.coverage_3d_pixel_stride)
        return task.surface_coverage.target_voxels_hit(points, valid)
    finally:
        task._depth_cache, task.explorer.keyframe_rays = saved_images, saved_rays
        task._move_rig()  # back at the agent's pose

