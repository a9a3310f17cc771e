"""What the physx_cuda path relies on, checked on the CPU backend: scene lifetime, pose-row order, action batching."""

from __future__ import annotations

import gc
import weakref

import gymnasium as gym
import numpy as np
import pytest
import torch
from transforms3d.euler import euler2quat

import gleam_ms
from gleam_ms.tasks.batching import batch_action, rig_pose_rows

CELLS = 128 * 128


@pytest.fixture(scope="module")
def env():
    env = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room:train:2", camera_width=64, camera_height=64,
                   render_backend="cpu")
    env.reset(seed=0, options=dict(build_config_idxs=[0]))
    yield env
    env.close()


@pytest.mark.render
def test_reconfigure_frees_the_old_scene(env):
    base = env.unwrapped
    old = base.scene
    refs = dict(scene=weakref.ref(old), sub_scene=weakref.ref(old.sub_scenes[0]), physx=weakref.ref(old.px),
                rig=weakref.ref(base.rig))
    del old
    gc.collect()
    gc.disable()  # only BaseEnv._clear's own gc.collect() may free it
    try:
        env.reset(seed=1, options=dict(reconfigure=True, build_config_idxs=[1]))
        alive = [name for name, ref in refs.items() if ref() is not None]
    finally:
        gc.enable()
    assert not alive, f"still alive after a reconfigure: {alive}"
    # The new scene is complete: the cameras ride on the new rig and the env steps.
    assert base.scene_idxs == [1]
    _, _, _, _, info = env.step(np.zeros(3, np.float32))
    cam = base._sensors[base.CAMERA_NAMES[0]].get_params()["cam2world_gl"][0, :2, 3]
    np.testing.assert_allclose(cam.numpy(), base.agent_xy[0].numpy(), atol=1e-4)
    assert float(info["coverage"][0]) > 0


@pytest.mark.render
def test_reset_with_env_idx_puts_rig_and_drone_at_the_start(env):
    base = env.unwrapped
    start = base.agent_xy[0].tolist()
    env.reset(options=dict(env_idx=torch.tensor([0]), start_pose=(start[0], start[1], 1.0)))
    for actor in (base.rig, base.drone):
        pose = actor.pose
        np.testing.assert_allclose(pose.p[0].numpy(), [start[0], start[1], base.cfg.flight_height_m], atol=1e-5)
        np.testing.assert_allclose(np.abs(pose.q[0].numpy() @ euler2quat(0, 0, 1.0)), 1.0, atol=1e-5)


def masked_write(buffer: np.ndarray, env_idx, rows: np.ndarray) -> np.ndarray:
    """What ManiSkill's GPU pose setter does: rows go to ``buffer[reset_mask]`` (ascending env order)."""
    mask = np.zeros(len(buffer), bool)
    mask[np.asarray(env_idx)] = True
    out = buffer.copy()
    out[mask] = rows
    return out


@pytest.mark.parametrize("env_idx", [[3, 0, 2], [2, 2, 0], [1], None])
def test_rig_pose_rows_land_on_their_envs(env_idx):
    rng = np.random.default_rng(0)
    xy = rng.uniform(-5, 5, (4, 2)).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi, 4).astype(np.float32)
    idx = None if env_idx is None else torch.tensor(env_idx)
    p, q = rig_pose_rows(torch.from_numpy(xy), torch.from_numpy(yaw), 1.5, idx)
    written = masked_write(np.zeros((4, 7), np.float32), range(4) if env_idx is None else env_idx,
                           torch.cat([p, q], -1).numpy())
    for e in (range(4) if env_idx is None else set(env_idx)):
        np.testing.assert_allclose(written[e, :3], [xy[e, 0], xy[e, 1], 1.5], atol=1e-6)
        np.testing.assert_allclose(written[e, 3:], euler2quat(0, 0, yaw[e]), atol=1e-6)


def test_unbatched_goal_se2_action_is_broadcast():
    one = np.array([0.5, -2.0, 0.25], np.float32)
    for action in (one, one[None], torch.from_numpy(one)):
        out = batch_action(action, "goal_se2", 4, CELLS)
        assert out.shape == (4, 3) and out.dtype == torch.float32
        np.testing.assert_array_equal(out.numpy(), np.tile(np.clip(one, -1, 1), (4, 1)))
    batched = np.linspace(-1, 1, 12, dtype=np.float32).reshape(4, 3)
    np.testing.assert_array_equal(batch_action(batched, "goal_se2", 4, CELLS).numpy(), batched)


def test_unbatched_goal_cell_action_is_broadcast():
    for action in (7, np.int64(7), [7], torch.tensor(7.4)):
        np.testing.assert_array_equal(batch_action(action, "goal_cell", 3, CELLS).numpy(), [7, 7, 7])
    out = batch_action(np.array([[1], [CELLS + 5], [-3]]), "goal_cell", 3, CELLS)
    np.testing.assert_array_equal(out.numpy(), [1, CELLS - 1, 0])


@pytest.mark.parametrize("mode, action, message", [
    ("goal_se2", np.zeros((2, 3)), r"shape \(3,\) for all 4 env\(s\) or \(4, 3\), got \(2, 3\)"),
    ("goal_se2", np.zeros(4), r"got \(4,\)"),
    ("goal_se2", [np.nan, 0, 0], "NaN or inf"),
    ("goal_cell", np.zeros(2, np.int64), r"one integer for all 4 env\(s\) or 4 integers .*got shape \(2,\)"),
    ("goal_cell", [np.inf] * 4, "NaN or inf"),
    ("goal_cell", None, "needs an action"),
])
def test_bad_actions_say_what_is_wrong(mode, action, message):
    with pytest.raises(ValueError, match=message):
        batch_action(action, mode, 4, CELLS)
