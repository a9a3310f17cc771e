"""Learning from the oracle: the teacher labels goal_cell states with goals the student could choose, DAgger's
mixture flies the student, demonstrations round-trip a file, and behaviour cloning fits the labels (real scene)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import gleam_ms  # noqa: F401 - registers the task
from gleam_ms.policies import RandomPolicy
from gleam_ms.policies.flat_observation import flat_observation_space
from gleam_ms.policies.oracle import OraclePolicy
from gleam_ms.rl.imitation import Demonstrations, behaviour_clone, collect_demonstrations, nearest_allowed_cell
from gleam_ms.rl.spatial_policy import SpatialGoalPolicy, spatial_policy_kwargs

SCENE = "procthor-4-room:test:1"


@pytest.fixture(scope="module")
def env():
    env = gym.make("GLEAM-Explore-v0", scenes=SCENE, render_backend="cpu", camera_width=32, camera_height=32,
                   control_mode="goal_cell", observe_goal_mask=True, max_episode_steps=4)
    yield env
    env.close()


def test_nearest_allowed_cell_keeps_an_allowed_one_and_moves_the_others():
    mask = torch.zeros(2, 16, dtype=torch.bool)  # 4 x 4 ego maps
    mask[0, 5] = mask[1, 15] = True
    moved = nearest_allowed_cell(torch.tensor([5, 0]), mask, 4)
    assert moved.tolist() == [5, 15]


@pytest.fixture(scope="module")
def demonstrations(env):
    """One episode of the oracle's own flights, labelled by it."""
    return collect_demonstrations(env, OraclePolicy(teaches_goal_cell=True, seed=0), episodes=1, seed=0)


def test_the_oracle_teaches_a_goal_cell_student_and_dagger_flies_the_student(env, demonstrations, tmp_path):
    teacher = OraclePolicy(teaches_goal_cell=True, seed=0)
    demos = Demonstrations()
    demos.extend(demonstrations)
    assert len(demos) == 4 and set(demos.obs) == {"ego_map", "pose_history", "goal_mask"}
    masks = demos.obs["goal_mask"].reshape(len(demos), -1).astype(bool)
    assert masks[np.arange(len(demos)), demos.actions].all()  # every label is a goal the student may choose
    # With beta = 0 the student flies: the states differ from the teacher's own, the labels are still the teacher's.
    dagger = collect_demonstrations(env, teacher, RandomPolicy(seed=1), episodes=1, beta=0.0, seed=0)
    assert len(dagger) == 4 and not np.array_equal(dagger.obs["pose_history"], demos.obs["pose_history"])
    demos.extend(dagger)
    demos.save(tmp_path / "demos.npz")
    back = Demonstrations.load(tmp_path / "demos.npz")
    assert np.array_equal(back.actions, demos.actions) and np.array_equal(back.obs["ego_map"], demos.obs["ego_map"])
    with pytest.raises(ValueError, match="pass the student"):
        collect_demonstrations(env, teacher, episodes=1, beta=0.5)


def test_behaviour_cloning_fits_the_teachers_labels(env, demonstrations):
    demos = demonstrations

    class Spaces(gym.Env):
        observation_space = flat_observation_space(128, env.unwrapped.cfg.pose_history_length, goal_mask=True)
        action_space = gym.spaces.Discrete(128 * 128)

    model = PPO(SpatialGoalPolicy, Spaces(), policy_kwargs=spatial_policy_kwargs(), learning_rate=1e-3, n_steps=16,
                batch_size=16, seed=0, device="cpu")
    losses = behaviour_clone(model, demos, epochs=60, batch_size=len(demos), seed=0)
    assert losses[-1] < 0.3 * losses[0]
    predicted, _ = model.predict(demos.obs, deterministic=True)
    # The cloned arg-max goal lies within 0.2 m (2 ego cells) of the teacher's.
    rows, cols = np.abs(predicted // 128 - demos.actions // 128), np.abs(predicted % 128 - demos.actions % 128)
    assert (np.maximum(rows, cols) <= 2).mean() >= 0.75
    with pytest.raises(ValueError, match="no demonstrations"):
        behaviour_clone(model, Demonstrations())
