"""The four depth cameras of the rig: render them once per keyframe and read the rays the explorer fuses."""

from __future__ import annotations

import torch
from mani_skill.envs.sapien_env import BaseEnv

__all__ = ["capture_depth", "rays_of", "render_rays"]


def capture_depth(env: BaseEnv, camera_names: tuple[str, ...]) -> dict[str, dict[str, torch.Tensor]]:
    """Render ``camera_names`` once with the env's hidden objects (the drone model) hidden; their depth images."""
    for obj in env._hidden_objects:
        obj.hide_visual()
    env.scene.update_render(update_sensors=True, update_human_render_cameras=False)
    for name in camera_names:
        env._sensors[name].capture()
    return {name: env._sensors[name].get_obs(rgb=False, depth=True, position=False, segmentation=False)
            for name in camera_names}


def rays_of(env: BaseEnv, images: dict[str, dict[str, torch.Tensor]], camera_names: tuple[str, ...]
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The true depth_m (B, 4, H, W) metres, intrinsic and cam2world (B, 4, ...) of captured ``images``."""
    # int16 millimetres divided straight to float32 metres (the same floats as .float() / 1000, one plane less).
    depth_m = torch.div(torch.stack([images[n]["depth"][..., 0] for n in camera_names], 1), 1000.0)
    # The camera's own getters, not get_params(), which also builds the unused extrinsic matrix.
    cameras = [env._sensors[n].camera for n in camera_names]
    intrinsic = torch.stack([c.get_intrinsic_matrix() for c in cameras], 1).to(env.device)
    cam2world = torch.stack([c.get_model_matrix() for c in cameras], 1).to(env.device)
    # On GPU ManiSkill already expresses mounted-camera poses in each sub-scene's own frame.
    return depth_m, intrinsic, cam2world


def render_rays(env: BaseEnv, camera_names: tuple[str, ...]):
    """Render at the rig's poses: (images, (depth_m, intrinsic, cam2world)), no noise."""
    images = capture_depth(env, camera_names)
    return images, rays_of(env, images, camera_names)
