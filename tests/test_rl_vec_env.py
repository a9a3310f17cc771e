"""The SB3 adapters on the real GLEAM-Explore-v0 (CPU, 64 x 64 cameras, 3-step episodes)."""

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import gleam_ms  # noqa: F401
from gleam_ms.policies.flat_observation import flat_observation_space

try:
    gym.spec("GLEAM-Explore-v0")
    HAVE_ENV = True
except Exception:  # pragma: no cover - while the task is being assembled
    HAVE_ENV = False

pytestmark = [pytest.mark.render, pytest.mark.skipif(not HAVE_ENV, reason="GLEAM-Explore-v0 not registered")]

ENV_KWARGS = dict(max_episode_steps=3, camera_width=64, camera_height=64, terminate_on_collision=False)
SCENES = "default"


@pytest.fixture(scope="module")
def single_env():
    from gleam_ms.rl.vec_env import make_single_env
    env = make_single_env(SCENES, env_kwargs=ENV_KWARGS)
    yield env
    env.close()


def test_single_env_passes_sb3_check_env(single_env):
    from stable_baselines3.common.env_checker import check_env
    assert single_env.observation_space == flat_observation_space(128, single_env.observation_space["pose_history"].shape[0])
    check_env(single_env, warn=True, skip_render_check=True)
    obs, _ = single_env.reset(seed=0)
    assert obs["ego_map"].dtype == np.uint8 and obs["ego_map"].max() <= 3
    assert single_env.observation_space.contains(obs)


def _run_until_done(venv, steps=3):
    venv.reset()
    infos = None
    for _ in range(steps):
        actions = np.stack([venv.action_space.sample() * 0.3 for _ in range(venv.num_envs)])
        obs, rewards, dones, infos = venv.step(actions)
    return obs, rewards, dones, infos


def _check_episode_info(obs, rewards, dones, infos, venv):
    assert dones.all() and rewards.dtype == np.float32
    for info in infos:
        ep = info["episode"]
        assert ep["l"] == 3 and np.isfinite(ep["r"])
        assert 0.0 <= float(ep["coverage"]) <= 1.0 and 0.0 <= float(ep["auc"]) <= float(ep["coverage"]) + 1e-6
        assert info["TimeLimit.truncated"] is True or bool(info["TimeLimit.truncated"])
        term = info["terminal_observation"]
        assert venv.observation_space.contains({k: np.asarray(v) for k, v in term.items()})
    # After the auto-reset the new observation is a fresh episode: empty pose history.
    assert np.all(obs["pose_history"] == 0)


def test_dummy_vec_env_episode_info():
    from gleam_ms.rl.vec_env import make_vec_env
    venv = make_vec_env(1, SCENES, seed=0, env_kwargs=ENV_KWARGS, subprocess=False)
    try:
        _check_episode_info(*_run_until_done(venv), venv)
        assert venv.get_attr("num_envs") == [1]
    finally:
        venv.close()


def test_maniskill_sb3_vec_env_adapter_episode_info():
    """The GPU adapter runs with num_envs=1 on CPU too: same contract as the SubprocVecEnv path."""
    from gleam_ms.rl.vec_env import ManiSkillSB3VecEnv
    from gleam_ms.rl.wrappers import EpisodeCoverageAUC, FlattenGleamObservation
    env = gym.make("GLEAM-Explore-v0", num_envs=1, render_backend="cpu", obs_mode="state_dict", scenes=SCENES,
                   **ENV_KWARGS)
    venv = ManiSkillSB3VecEnv(EpisodeCoverageAUC(FlattenGleamObservation(env)))
    try:
        venv.seed(0)
        obs, rewards, dones, infos = _run_until_done(venv)
        _check_episode_info(obs, rewards, dones, infos, venv)
        # episode info is a copy: later steps must not change it
        snapshot = dict(infos[0]["episode"])
        venv.step(np.zeros((1, 3), np.float32))
        assert infos[0]["episode"] == snapshot
        assert venv.get_attr("num_envs") == [1] and venv.env_method("map_state")[0].shape[0] == 1
        assert venv.env_is_wrapped(FlattenGleamObservation) == [True]
    finally:
        venv.close()


def test_fixed_start_wrapper_repeats_the_start():
    from gleam_ms.rl.vec_env import make_single_env
    env = make_single_env(SCENES, env_kwargs=ENV_KWARGS, random_starts=False)
    try:
        env.reset(seed=0)
        first = env.unwrapped.agent_xy.clone()
        env.reset(seed=1)
        assert np.allclose(first.cpu().numpy(), env.unwrapped.agent_xy.cpu().numpy())
    finally:
        env.close()


def test_scene_rotation_rebuilds_sub_scenes_between_rollouts():
    """GPU training rotates scenes by reconfiguring; the same adapter path runs with num_envs=1 on CPU."""
    from stable_baselines3 import PPO

    from gleam_ms.rl.callbacks import SceneRotationCallback
    from gleam_ms.rl.encoders import make_policy_kwargs
    from gleam_ms.rl.vec_env import ManiSkillSB3VecEnv
    from gleam_ms.rl.wrappers import EpisodeCoverageAUC, FlattenGleamObservation
    env = gym.make("GLEAM-Explore-v0", num_envs=1, render_backend="cpu", obs_mode="state_dict",
                   scenes="procthor-4-room:test:2,default", scene_update_prob=0.0, **ENV_KWARGS)
    venv = ManiSkillSB3VecEnv(EpisodeCoverageAUC(FlattenGleamObservation(env)))
    try:
        venv.seed(0)
        venv.reset()
        seen = set()
        for seed in range(6):
            obs = venv.reconfigure(seed)
            assert obs["ego_map"].shape == (1, 128, 128) and (obs["ego_map"] > 0).any()
            seen.add(int(venv.base_env.scene_idxs[0]))
        assert len(seen) >= 2  # new scenes were drawn, not the same one rebuilt
        model = PPO("MultiInputPolicy", venv, n_steps=4, batch_size=4, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs=make_policy_kwargs("cnn"))
        rotation = SceneRotationCallback(every_rollouts=1, seed=0)
        model.learn(12, callback=rotation)
        assert rotation.rollouts == 3 and rotation.rotations == 2
    finally:
        venv.close()
