"""GLEAM-Explore-v0 on physx_cuda with several envs (runs only where CUDA exists)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import gleam_ms

pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA: physx_cuda cannot run on this machine"),
]


@pytest.fixture(scope="module")
def env():
    env = gym.make(gleam_ms.ENV_ID, num_envs=4, sim_backend="physx_cuda", scenes="procthor:test:2",
                   camera_width=128, camera_height=128, max_episode_steps=1000)
    yield env
    env.close()


def test_batched_obs_and_heterogeneous_scenes(env):
    obs, info = env.reset(seed=0, options=dict(reconfigure=True, build_config_idxs=[0, 1, 2, 3]))
    base = env.unwrapped
    assert obs["extra"]["ego_map"].shape == (4, 128, 128) and obs["extra"]["ego_map"].is_cuda
    assert len(set(base.scene_idxs)) == 4
    assert torch.all(info["coverage"] > 0)
    # Different scenes give different first observations.
    assert not torch.equal(obs["extra"]["ego_map"][0], obs["extra"]["ego_map"][1])


def test_steps_and_partial_reset(env):
    env.reset(seed=1)
    base = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(3):
        action = torch.as_tensor(rng.uniform(-0.3, 0.3, (4, 3)), dtype=torch.float32, device=base.device)
        env.step(action)
    kept = base.explorer.mapper.grid.log_odds[2:].clone()
    env.reset(options=dict(env_idx=torch.tensor([0, 1], device=base.device)))
    assert torch.equal(kept, base.explorer.mapper.grid.log_odds[2:])
    assert torch.all(base.keyframes[:2] == 0) and torch.all(base.keyframes[2:] == 3)


def test_depth_points_in_sub_scene_frame(env):
    """Mounted-camera poses on GPU are in each sub-scene's frame, like the maps."""
    env.reset(seed=2)
    base = env.unwrapped
    cam = base._sensors[base.CAMERA_NAMES[0]].get_params()["cam2world_gl"]
    np.testing.assert_allclose(cam[:, :2, 3].cpu().numpy(), base.agent_xy.cpu().numpy(), atol=1e-4)


def test_unsorted_partial_reset_puts_each_rig_at_its_own_start(env):
    env.reset(seed=3)
    base = env.unwrapped
    env.step(torch.zeros(3, device=base.device))  # one unbatched action for all four envs
    env.reset(options=dict(env_idx=torch.tensor([3, 0], device=base.device)))
    np.testing.assert_allclose(base.rig.pose.p[:, :2].cpu().numpy(), base.agent_xy.cpu().numpy(), atol=1e-4)
    yaw = 2 * torch.atan2(base.rig.pose.q[:, 3], base.rig.pose.q[:, 0])
    np.testing.assert_allclose(torch.remainder(yaw - base.agent_yaw + np.pi, 2 * np.pi).cpu().numpy() - np.pi, 0,
                               atol=1e-4)
