"""ManiSkill's PPO baselines' environment stack, built from ManiSkill's public wrappers with ``obs_mode="state"``.

``examples/baselines/ppo/ppo_cpu.py`` of the ManiSkill repository makes each env as
``CPUGymWrapper(RecordEpisode(gym.make(env_id, reconfiguration_freq=1, obs_mode="state", control_mode=...,
render_mode="rgb_array", sim_backend="cpu")), ignore_terminations=..., record_metrics=True)`` inside a gymnasium
vector env, reads ``single_observation_space.shape`` for its MLP and clips Gaussian actions to the Box bounds;
``ppo.py`` wraps one batched env in ``ManiSkillVectorEnv``. Neither script is shipped or fetched: this test
builds the same stack (a synchronous vector env instead of forkserver processes, to stay cheap) and runs the
scripts' rollout logic for a few steps.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
from mani_skill.utils.wrappers.record import RecordEpisode
from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

import gleam_ms

pytestmark = pytest.mark.render

# What a user changes in the baseline: env_id, control_mode, and the task's scene (and camera) kwargs.
ENV_KWARGS = dict(obs_mode="state", control_mode="goal_se2", render_mode="rgb_array", sim_backend="cpu",
                  scenes="procthor-4-room:train", camera_width=32, camera_height=32, render_backend="cpu")


def _gaussian_mlp_actions(obs: np.ndarray, space: gym.spaces.Box, generator: torch.Generator) -> np.ndarray:
    """The baseline's acting step: a linear mean over the flat observation, Normal noise, clipped to the Box."""
    obs_t = torch.as_tensor(obs, dtype=torch.float32)
    weight = torch.randn(obs_t.shape[-1], space.shape[0], generator=generator) * 1e-3
    action = obs_t @ weight + 0.6 * torch.randn(obs_t.shape[0], space.shape[0], generator=generator)
    low, high = torch.as_tensor(space.low), torch.as_tensor(space.high)
    return torch.clamp(action, low, high).numpy()


def test_ppo_cpu_stack(tmp_path):
    def thunk():
        env = gym.make(gleam_ms.ENV_ID, reconfiguration_freq=1, max_episode_steps=3, **ENV_KWARGS)
        env = RecordEpisode(env, output_dir=str(tmp_path / "eval_videos"), save_trajectory=False, video_fps=30)
        return CPUGymWrapper(env, ignore_terminations=True, record_metrics=True)

    envs = gym.vector.SyncVectorEnv([thunk])
    assert isinstance(envs.single_action_space, gym.spaces.Box), "the baseline supports continuous actions only"
    assert len(envs.single_observation_space.shape) == 1  # its MLP reads np.prod(shape)
    obs, _ = envs.reset(seed=1)
    assert obs.dtype == np.float32 and envs.single_observation_space.contains(obs[0])
    generator = torch.Generator().manual_seed(0)
    episodes = []
    for _ in range(3):
        obs, reward, terminated, truncated, infos = envs.step(
            _gaussian_mlp_actions(obs, envs.single_action_space, generator))
        assert np.isfinite(reward).all() and envs.single_observation_space.contains(obs[0])
        if "final_info" in infos:  # gymnasium < 1.0 (the script's)
            episodes.append(infos["final_info"]["episode"])
        elif "episode" in infos and infos["_episode"].any():  # gymnasium >= 1.0 puts it in the step's info
            episodes.append(infos["episode"])
    assert episodes and {"return", "success_once", "episode_len"} <= set(episodes[0])
    envs.close()
    assert list((tmp_path / "eval_videos").glob("*.mp4"))


def test_ppo_gpu_script_stack_on_cpu():
    # "module:id" makes gymnasium import gleam_ms first: how an unmodified script (and its workers) finds the task
    env = gym.make(f"gleam_ms:{gleam_ms.ENV_ID}", num_envs=1, max_episode_steps=2, **ENV_KWARGS)
    envs = ManiSkillVectorEnv(env, 1, ignore_terminations=False, record_metrics=True)
    obs, _ = envs.reset(seed=1)
    assert obs.shape == (1,) + envs.single_observation_space.shape
    generator = torch.Generator().manual_seed(0)
    for _ in range(2):
        obs, reward, terminated, truncated, infos = envs.step(
            torch.as_tensor(_gaussian_mlp_actions(obs.numpy(), envs.single_action_space, generator)))
    assert bool(truncated.all()) and "final_info" in infos and "episode" in infos["final_info"]
    envs.close()
