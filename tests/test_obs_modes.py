"""ManiSkill's observation modes: every mode makes, steps, and returns values inside its declared space."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from mani_skill.utils import common

import gleam_ms

pytestmark = pytest.mark.render

SMALL = dict(scenes="procthor-4-room:train", camera_width=32, camera_height=32, render_backend="cpu")


def _first_env(tree):
    return {k: _first_env(v) for k, v in tree.items()} if isinstance(tree, dict) else tree[0]


def _two_steps(obs_mode: str) -> tuple[gym.Env, list]:
    env = gym.make(gleam_ms.ENV_ID, obs_mode=obs_mode, **SMALL)
    obs = [env.reset(seed=0)[0]]
    obs.append(env.step(np.array([0.3, 0.1, 0.2], np.float32))[0])
    return env, [common.to_numpy(o) for o in obs]


@pytest.mark.parametrize("obs_mode", ["state", "state_dict", "depth", "sensor_data", "pointcloud", "none"])
def test_each_mode_stays_inside_its_declared_space(obs_mode):
    env, observations = _two_steps(obs_mode)
    space = env.unwrapped.single_observation_space
    for obs in observations:
        if obs_mode == "none":
            assert obs == {} or len(obs) == 0
        else:
            assert space.contains(_first_env(obs)), f"{obs_mode} observation outside {space}"
    if obs_mode == "state_dict":
        assert space["extra"]["ego_map"] == gym.spaces.Box(0, 3, (128, 128), np.uint8)  # not ManiSkill's 0..255
    if obs_mode == "pointcloud":
        xyzw = observations[-1]["pointcloud"]["xyzw"]
        assert xyzw.shape == (1, 4 * 32 * 32, 4) and 0 < xyzw[..., 3].mean() <= 1
    env.close()


def test_state_is_the_flattened_state_dict():
    env, flat = _two_steps("state")
    env_dict, nested = _two_steps("state_dict")
    for vector, tree in zip(flat, nested):
        expected = np.concatenate([tree["agent"]["pose_history"].reshape(1, -1),
                                   tree["extra"]["ego_map"].reshape(1, -1).astype(np.float32)], axis=1)
        assert vector.dtype == np.float32 and np.array_equal(vector, expected)
    env.close()
    env_dict.close()
