"""The task passes gymnasium's and stable-baselines3's own environment checkers (CPU, real scene, 64 x 64 cameras).

Both checkers run on the task under ManiSkill's ``CPUGymWrapper`` (numpy, unbatched), the form a
gymnasium user sees with ``num_envs=1``. Two parts of gymnasium's ``check_env`` cannot run through
ManiSkill's wrappers: its render and close checks rebuild the env with ``env.spec.make()``, which
gymnasium refuses because ManiSkill's ``TimeLimitWrapper`` and ``CPUGymWrapper`` do not record their
constructor arguments. The close check (closing twice is allowed) is done here directly.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import gleam_ms  # noqa: F401  (registers GLEAM-Explore-v0)
from gleam_ms.registration import ENV_ID

pytestmark = pytest.mark.render

ENV_KWARGS = dict(scenes="procthor-4-room:train:1", camera_width=64, camera_height=64, max_episode_steps=5,
                  obs_mode="state_dict", render_backend="cpu", sim_backend="physx_cpu", num_envs=1)

# Warnings that do not point at a defect of the task, and why:
GYMNASIUM_EXPECTED = (
    "is different from the unwrapped version",  # the checker runs under CPUGymWrapper on purpose
    # pose_history holds poses relative to the agent, bounded only by the scene's size; ManiSkill derives
    # the space from the first observation, and saved models keep that space.
    "observation space minimum value is -infinity",
    "observation space maximum value is infinity",
)
SB3_EXPECTED = (
    # SB3 trains on FlattenGleamObservation's one-level dict (checked in test_rl_vec_env.py), not on this one.
    "Nested observation spaces are not supported",
)


def _make_env() -> gym.Env:
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
    return CPUGymWrapper(gym.make(ENV_ID, **ENV_KWARGS))


@pytest.fixture(scope="module")
def env():
    env = _make_env()
    yield env
    env.close()


def _run_checker(check, expected: tuple[str, ...]) -> None:
    """Run ``check()``; fail on any warning whose message contains none of ``expected``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check()
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in expected)]
    assert not unexpected, unexpected


def test_gymnasium_check_env(env):
    from gymnasium.utils.env_checker import check_env
    _run_checker(lambda: check_env(env, skip_render_check=True, skip_close_check=True), GYMNASIUM_EXPECTED)


def test_sb3_check_env(env):
    from stable_baselines3.common.env_checker import check_env
    _run_checker(lambda: check_env(env, warn=True, skip_render_check=True), SB3_EXPECTED)


def _start_pose(env) -> np.ndarray:
    base = env.unwrapped
    return np.concatenate([base.agent_xy.cpu().numpy().reshape(-1), base.agent_yaw.cpu().numpy().reshape(-1)])


def test_seeded_reset_seeds_np_random_and_leaves_episodes_to_maniskill(env):
    base = env.unwrapped
    env.reset(seed=7)
    # gymnasium's seeding: a PCG64 generator from the seed (numpy's own constructor as the oracle).
    assert base.np_random.random() == np.random.Generator(np.random.PCG64(7)).random()
    assert int(base._episode_seed[0]) == 7  # ManiSkill's episode RNG gets the same seed as before
    first = _start_pose(env)
    base.np_random.random(100)  # drawing from np_random must not move the next episodes
    env.reset()
    following = _start_pose(env)

    env.reset(seed=7)
    np.testing.assert_array_equal(_start_pose(env), first)
    env.reset()
    np.testing.assert_array_equal(_start_pose(env), following)
    assert not np.array_equal(first, following)


def test_close_twice_is_allowed():
    env = _make_env()
    env.reset(seed=0)
    env.close()
    env.close()
