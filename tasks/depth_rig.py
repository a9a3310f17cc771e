"""The four depth cameras of the rig: render them once per keyframe and read the rays the explorer fuses."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.structs.pose import Pose
from transforms3d.euler import euler2quat

from gleam_ms.core.config import ExploreConfig
from gleam_ms.tasks.batching import rig_pose_rows
from gleam_ms.tasks.crazyflie import build_crazyflie
from gleam_ms.tasks.depth_shader import depth_only_shader_config

__all__ = ["build_rig", "camera_configs", "capture_depth", "move_rig", "rays_of", "render_rays", "set_rig_pose"]


def build_rig(scene, height_m: float, drone_visual_scale: float):
    """The shape-less kinematic actor the cameras mount on, and the Crazyflie model (a visual only), at ``height_m``."""
    builder = scene.create_actor_builder()
    builder.initial_pose = sapien.Pose(p=[0, 0, height_m])
    rig = builder.build_kinematic(name="camera_rig")
    drone = build_crazyflie(scene, name="crazyflie", scale=drone_visual_scale, initial_z=height_m)
    return rig, drone


def set_rig_pose(env: BaseEnv, xy: torch.Tensor, yaw: torch.Tensor, env_idx=None) -> None:
    """Pose the rig and the drone model of envs ``env_idx`` (all when None) at ``xy`` / ``yaw``."""
    # ManiSkill writes pose rows to the reset envs in ascending order: rig_pose_rows sorts env_idx.
    p, q = rig_pose_rows(xy, yaw, env.cfg.flight_height_m, env_idx)
    pose = Pose.create_from_pq(p, q)
    env.rig.set_pose(pose)
    env.drone.set_pose(pose)


def move_rig(env: BaseEnv, xy: torch.Tensor, yaw: torch.Tensor) -> None:
    """Pose every env's rig and drone at ``xy`` (B, 2) / ``yaw`` (B,); on GPU, push the poses to PhysX's buffers
    now (the next render reads them)."""
    set_rig_pose(env, xy, yaw)
    if env.gpu_sim_enabled:
        env.scene.px.gpu_apply_rigid_dynamic_data()
        env.scene.px.gpu_fetch_rigid_dynamic_data()


def camera_configs(cfg: ExploreConfig, camera_names: tuple[str, ...], mount) -> list[CameraConfig]:
    """The four depth cameras at yaw 0/90/180/270 deg on ``mount``."""
    shader = depth_only_shader_config()  # the task reads depth only; same depth as the "minimal" pack
    return [CameraConfig(name, sapien.Pose(q=euler2quat(0, 0, i * math.pi / 2)), cfg.camera_width, cfg.camera_height,
                         fov=cfg.camera_vfov_rad, near=cfg.camera_near_m, far=cfg.camera_far_m, mount=mount,
                         shader_config=shader)
            for i, name in enumerate(camera_names)]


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
