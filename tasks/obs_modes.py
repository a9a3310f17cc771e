"""ManiSkill's observation modes for ``GLEAM-Explore-v0`` and the true bounds of their spaces.

- ``state_dict`` (the default): ``agent/pose_history`` (K, 3) float32, ``extra/ego_map`` (S, S) uint8.
- ``state``: the same as one flat float32 vector, ManiSkill's order (``agent`` then ``extra``, keys in order,
  each leaf flattened row-major): K * 3 + S * S values.
- ``depth``: the state dict plus ``sensor_param`` and ``sensor_data/<camera>/depth`` (H, W, 1) int16 mm.
- ``sensor_data``: the state dict plus the cameras' raw textures, ``sensor_data/<camera>/PositionSegmentation``
  (H, W, 4) int16: view-space x, y, z in mm and a segmentation channel, 0 (the depth-only shader renders no
  actor ids).
- ``pointcloud``: ManiSkill's conversion of the position texture: ``pointcloud/xyzw`` (4 * H * W, 4) float32 world
  points, w = 1 where the pixel hit the scene and 0 where it saw nothing, and ``pointcloud/segmentation``
  (the same 0/1, as there are no actor ids). No colour: the cameras render depth only.
- ``none``: an empty dict.

ManiSkill infers a space's bounds from the dtype (uint8: 0..255, floats: unbounded);
:func:`declare_bounds` replaces them with what the task can return.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.core.constants import NUM_MAP_STATES

__all__ = ["OBS_MODES", "declare_bounds", "flatten_state", "sensor_data", "sensor_textures"]

OBS_MODES = ("state_dict", "state", "depth", "sensor_data", "pointcloud", "none")
"""The supported modes; the first is the default."""


def sensor_textures(obs_mode: str) -> dict[str, bool]:
    """``Camera.get_obs`` flags for a visual mode's sensor data (``depth`` is the task's cached keyframe)."""
    if obs_mode == "sensor_data":
        return dict(rgb=False, depth=True, position=True, segmentation=False, apply_texture_transforms=False)
    if obs_mode == "pointcloud":
        return dict(rgb=False, depth=True, position=True, segmentation=False)
    return dict(rgb=False, depth=True, position=False, segmentation=False)


def pointcloud_images(images: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``position`` (B, H, W, 3) mm and a ``segmentation`` (B, H, W, 1) int16 that is 1 where the pixel hit the
    scene (depth > 0): what ManiSkill's point-cloud conversion reads."""
    return dict(position=images["position"], segmentation=(images["depth"] > 0).to(torch.int16))


def sensor_data(obs_mode: str, sensors: dict, camera_names: tuple[str, ...],
                depth_images: dict[str, dict[str, torch.Tensor]]) -> dict:
    """The observation's ``sensor_data``: the keyframe's depth images, or under ``sensor_data`` / ``pointcloud``
    more of the textures the cameras captured."""
    if obs_mode in ("sensor_data", "pointcloud"):
        flags = sensor_textures(obs_mode)
        images = {name: sensors[name].get_obs(**flags) for name in camera_names}
        if obs_mode == "pointcloud":
            images = {name: pointcloud_images(data) for name, data in images.items()}
        return images
    return {name: dict(depth=d["depth"]) for name, d in depth_images.items()}


def flatten_state(obs: dict[str, Any], num_envs: int) -> torch.Tensor:
    """(B, D) float32: every leaf of a state dict, flattened per env, in the dict's order."""
    leaves: list[torch.Tensor] = []

    def walk(tree: Any) -> None:
        if isinstance(tree, dict):
            for value in tree.values():
                walk(value)
        else:
            leaves.append(torch.as_tensor(tree).reshape(num_envs, -1).to(torch.float32))

    walk(obs)
    return torch.cat(leaves, dim=1)


def _pose_history_bounds(shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Forward and left offsets are unbounded (the scene's size); the yaw offset is wrapped to [-pi, pi]."""
    low = np.full(shape, -np.inf, np.float32)
    high = np.full(shape, np.inf, np.float32)
    low[..., 2], high[..., 2] = -math.pi, math.pi
    return low, high


def _leaf_bounds(path: str, space: gym.spaces.Box, far_mm: int) -> gym.spaces.Box:
    if path == "extra/ego_map":
        return gym.spaces.Box(0, NUM_MAP_STATES - 1, space.shape, np.uint8)
    if path == "extra/goal_mask":
        return gym.spaces.Box(0, 1, space.shape, np.uint8)
    if path == "extra/coarse_map":
        return gym.spaces.Box(0, 1, space.shape, np.float32)
    if path == "agent/pose_history":
        low, high = _pose_history_bounds(space.shape)
        return gym.spaces.Box(low, high, space.shape, np.float32)
    if path.startswith("sensor_data/") and path.endswith("/depth"):
        return gym.spaces.Box(0, far_mm, space.shape, space.dtype)
    if path.startswith("sensor_data/") and path.endswith("/PositionSegmentation"):
        return gym.spaces.Box(-far_mm, far_mm, space.shape, space.dtype)
    if path == "pointcloud/segmentation":
        return gym.spaces.Box(0, 1, space.shape, space.dtype)
    return space


def _walk(space: gym.Space, prefix: str, far_mm: int) -> gym.Space:
    if isinstance(space, gym.spaces.Dict):
        return gym.spaces.Dict({k: _walk(v, f"{prefix}{k}", far_mm) if not isinstance(v, gym.spaces.Dict)
                                else _walk(v, f"{prefix}{k}/", far_mm) for k, v in space.spaces.items()})
    return _leaf_bounds(prefix, space, far_mm) if isinstance(space, gym.spaces.Box) else space


def declare_bounds(space: gym.Space, obs_mode: str, far_m: float, pose_history_length: int,
                   ego_map_size: int) -> gym.Space:
    """The single-env ``space`` ManiSkill inferred for ``obs_mode``, with the task's true bounds."""
    far_mm = min(int(math.ceil(far_m * 1000)), np.iinfo(np.int16).max)
    if obs_mode != "state":
        return _walk(space, "", far_mm)
    history_low, history_high = _pose_history_bounds((pose_history_length, 3))
    map_cells = ego_map_size * ego_map_size
    low = np.concatenate([history_low.ravel(), np.zeros(map_cells, np.float32)])
    high = np.concatenate([history_high.ravel(), np.full(map_cells, NUM_MAP_STATES - 1, np.float32)])
    if space.shape != low.shape:  # a wrapper's own observation (update_obs_space): not the task's to bound
        return space
    return gym.spaces.Box(low, high, low.shape, np.float32)
