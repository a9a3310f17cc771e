"""The flat observation SB3 models read, from the task's nested one: one conversion for training and evaluation.

The task's ``state_dict`` observation is nested (``{"agent": {"pose_history"}, "extra": {"ego_map"}}``); SB3
models see ``{"ego_map", "pose_history"}``. :class:`gleam_ms.rl.wrappers.FlattenGleamObservation` applies
:func:`flatten_observation` in training and :class:`gleam_ms.policies.sb3_policy.SB3Policy` in evaluation, so the
two cannot drift apart.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.core.constants import NUM_MAP_STATES
from gleam_ms.explorer.coarse_map import coarse_map_shape

__all__ = ["COARSE_KEY", "MASK_KEY", "OBS_KEYS", "OPTIONAL_KEYS", "flat_observation_space", "flatten_observation"]

OBS_KEYS = ("ego_map", "pose_history")
"""Keys of the flat observation, in this order."""
MASK_KEY = "goal_mask"
"""The optional key of the goals a ``goal_cell`` head may choose (the task's ``observe_goal_mask``)."""
COARSE_KEY = "coarse_map"
"""The optional key of the whole map at a coarse scale (the task's ``observe_coarse_map``)."""
OPTIONAL_KEYS = (MASK_KEY, COARSE_KEY)
"""Keys the task observes only when asked, kept under ``extra/`` in its nested observation."""


def flat_observation_space(map_size: int = 128, history_length: int = 30, goal_mask: bool = False,
                           coarse_map: bool = False) -> gym.spaces.Dict:
    """The single-env flat observation space the GLEAM encoders expect (with ``goal_mask``, the mask as well; with
    ``coarse_map``, the coarse whole map)."""
    spaces = {
        "ego_map": gym.spaces.Box(0, NUM_MAP_STATES - 1, (map_size, map_size), np.uint8),
        "pose_history": gym.spaces.Box(-np.inf, np.inf, (history_length, 3), np.float32),
    }
    if goal_mask:
        spaces[MASK_KEY] = gym.spaces.Box(0, 1, (map_size, map_size), np.uint8)
    if coarse_map:
        spaces[COARSE_KEY] = gym.spaces.Box(0, 1, coarse_map_shape(), np.float32)
    return gym.spaces.Dict(spaces)


def flatten_observation(obs: Mapping[str, Any]) -> dict[str, Any]:
    """Nested env observation -> ``{"ego_map": ..., "pose_history": ...}``.

    Accepts the env's ``state_dict`` observation (``obs["extra"]["ego_map"]``,
    ``obs["agent"]["pose_history"]``), batched or not, as torch tensors or numpy arrays (values are passed
    through, not copied or converted; ``ego_map`` is cast to uint8 if needed; ``extra/goal_mask`` and
    ``extra/coarse_map`` are kept when the task observes them). An already flat observation is returned as is (a
    shallow copy), so calling this twice is harmless.
    """
    if "ego_map" in obs and "pose_history" in obs:
        flat = {"ego_map": obs["ego_map"], "pose_history": obs["pose_history"]}
        flat.update({key: obs[key] for key in OPTIONAL_KEYS if key in obs})
    else:
        try:
            flat = {"ego_map": obs["extra"]["ego_map"], "pose_history": obs["agent"]["pose_history"]}
            flat.update({key: obs["extra"][key] for key in OPTIONAL_KEYS if key in obs["extra"]})
        except (KeyError, TypeError) as err:
            keys = list(obs.keys()) if isinstance(obs, Mapping) else type(obs).__name__
            raise KeyError("expected a GLEAM-Explore-v0 observation with extra/ego_map and agent/pose_history "
                           f"(obs_mode='state_dict' or 'depth'), got keys {keys}") from err
    ego = flat["ego_map"]
    if isinstance(ego, torch.Tensor) and ego.dtype != torch.uint8:
        flat["ego_map"] = ego.to(torch.uint8)
    elif isinstance(ego, np.ndarray) and ego.dtype != np.uint8:
        flat["ego_map"] = ego.astype(np.uint8)
    return flat
