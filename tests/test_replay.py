"""A RecordEpisode recording replays through ManiSkill's own tool (``python -m gleam_ms.replay``), exactly.

The replay converts to ``obs_mode=depth``, counts the episode as replayed although it ends below the task's
success, leaves the recorded video alone, and its states and rewards equal the recorded ones.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys

import gymnasium as gym
import h5py
import numpy as np
import pytest
from mani_skill.utils.wrappers import RecordEpisode

import gleam_ms

pytestmark = pytest.mark.render


def _datasets(group, prefix=""):
    for key, value in group.items():
        if isinstance(value, h5py.Dataset):
            yield prefix + key, value[()]
        else:
            yield from _datasets(value, prefix + key + "/")


def test_recorded_episode_replays_with_maniskills_tool_into_depth(tmp_path):
    env = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room:train", camera_width=32, camera_height=32,
                   render_backend="cpu", max_episode_steps=2, render_mode="rgb_array")
    env = RecordEpisode(env, str(tmp_path / "rec"), save_trajectory=True, save_video=True, info_on_video=False,
                        record_reward=True, trajectory_name="episode")
    env.action_space.seed(1)
    env.reset(seed=5)
    for _ in range(2):
        env.step(env.action_space.sample())
    env.close()
    video = tmp_path / "rec" / "0.mp4"
    recorded_video = hashlib.sha256(video.read_bytes()).hexdigest()

    result = subprocess.run([sys.executable, "-m", "gleam_ms.replay", "--traj-path", "rec/episode.h5", "-o", "depth",
                             "--save-traj", "--save-video", "--record-rewards"], cwd=tmp_path, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "1/1=100.00% demos saved" in result.stdout + result.stderr
    assert hashlib.sha256(video.read_bytes()).hexdigest() == recorded_video, "the replay overwrote the recording"
    assert (tmp_path / "rec" / "replay" / "0.mp4").is_file()

    with h5py.File(tmp_path / "rec" / "episode.h5") as recorded, \
            h5py.File(tmp_path / "rec" / "replay" / "episode.depth.goal_se2.physx_cpu.h5") as replayed:
        original, again = recorded["traj_0"], replayed["traj_0"]
        assert again["obs/sensor_data/depth_cam_0/depth"].shape == (3, 32, 32, 1)
        assert np.array_equal(original["rewards"][()], again["rewards"][()])
        states = dict(_datasets(original["env_states"]))
        assert any(name.startswith("task/") for name in states)
        for name, value in _datasets(again["env_states"]):
            assert np.array_equal(states[name], value), f"env_states/{name} differs in the replay"
