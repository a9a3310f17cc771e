"""``get_state_dict`` / ``set_state_dict`` carry the whole episode: step, save, diverge, restore, step again.

After a restore, the same actions must give the same observations, rewards and info, field by field and bit
for bit, as the run that never left. The restore is also checked row by row (the batched form) on the task's
own buffers, without the simulator.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import gleam_ms
from gleam_ms.ops.depth import PoseNoise
from gleam_ms.ops.mapping import OccupancyGrid
from gleam_ms.ops.metrics import SurfaceCoverage3D
from gleam_ms.tasks import state_io
from gleam_ms.explorer.state import EpisodeState

SMALL = dict(scenes="procthor-4-room:train", camera_width=32, camera_height=32, render_backend="cpu")


def _numpy_tree(tree):
    """A state as a trajectory file gives it back: nested dicts of numpy arrays."""
    if isinstance(tree, dict):
        return {k: _numpy_tree(v) for k, v in tree.items()}
    return tree.detach().cpu().numpy().copy() if isinstance(tree, torch.Tensor) else np.asarray(tree)


def _assert_same(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}/{key}")
        return
    a, b = np.asarray(_numpy_tree(a)), np.asarray(_numpy_tree(b))
    assert a.shape == b.shape and np.array_equal(a, b), f"{where} differs after the restore"


def _run(env, actions) -> list:
    return [env.step(a) for a in actions]


@pytest.mark.render
@pytest.mark.parametrize("kwargs", [dict(obs_mode="depth"),
                                    dict(obs_mode="state_dict", pose_noise_std_m=0.05, control_mode="goal_cell")],
                         ids=["depth", "pose-noise"])
def test_set_then_step_equals_never_having_left(kwargs):
    env = gym.make(gleam_ms.ENV_ID, max_episode_steps=6, **SMALL, **kwargs)
    env.action_space.seed(0)
    env.reset(seed=3)
    for action in [env.action_space.sample() for _ in range(3)]:
        env.step(action)
    base = env.unwrapped
    saved = _numpy_tree(base.get_state_dict())
    saved_rng = torch.get_rng_state()  # noise draws come from torch's RNG, which the state does not own
    saved_obs = base.get_obs()
    later = [env.action_space.sample() for _ in range(3)]  # the third reaches the time limit
    reference = _run(env, later)

    base.set_state_dict(saved)  # diverge from the saved state (a truncated env takes no further step)
    _run(env, [env.action_space.sample() for _ in range(2)])
    base.set_state_dict(saved)
    torch.set_rng_state(saved_rng)
    _assert_same(base.get_obs(), saved_obs, "obs at the restore")
    replayed = _run(env, later)
    for t, (ref, got) in enumerate(zip(reference, replayed)):
        for name, a, b in zip(("obs", "reward", "terminated", "truncated", "info"), ref, got):
            _assert_same(a, b, f"step {t} {name}")
    assert bool(reference[-1][3].all()), "the time limit must be part of what is restored"
    env.close()


def _parts(num_envs: int, seed: int) -> state_io.TaskStateParts:
    """Task buffers of ``num_envs`` envs filled with random values (no simulator)."""
    g = torch.Generator().manual_seed(seed)
    episode = EpisodeState.allocate(num_envs, (6, 5), 4, 3, "cpu")
    for name in EpisodeState.field_names():
        buf = getattr(episode, name)
        if buf.dtype == torch.bool:
            buf.copy_(torch.rand(buf.shape, generator=g) > 0.5)
        elif buf.dtype == torch.long:
            buf.copy_(torch.randint(0, 4, buf.shape, generator=g))
        else:
            buf.copy_(torch.rand(buf.shape, generator=g))
    episode.last_path = torch.randint(0, 5, (num_envs, seed + 2, 2), generator=g)
    episode.last_path_lengths = torch.randint(0, seed + 3, (num_envs,), generator=g)
    past_end = torch.arange(seed + 2)[None] >= episode.last_path_lengths[:, None]
    episode.last_path[past_end] = -1  # as the planner pads
    grid = OccupancyGrid(num_envs, (6, 5))
    grid.log_odds.copy_(torch.rand(grid.log_odds.shape, generator=g))
    surface = SurfaceCoverage3D(num_envs, (3, 3, 2))
    surface.reset(torch.arange(num_envs), [np.array([[0, 0, 0], [1, 2, 1]])] * num_envs,
                  np.zeros((num_envs, 3)), np.ones((num_envs, 3)))
    surface.hit.copy_(torch.rand(surface.hit.shape, generator=g) > 0.5)
    noise = PoseNoise(num_envs, std_xy_m=0.1)
    noise.offset_xy = torch.rand(num_envs, 2, generator=g)
    return state_io.TaskStateParts(episode, grid, surface, noise, torch.randint(0, 9, (num_envs,), generator=g),
                                   [0] * num_envs, path_capacity=12)


def test_restore_writes_only_the_chosen_rows():
    source, target = _parts(3, seed=1), _parts(3, seed=2)
    untouched = state_io.capture(target)
    saved = state_io.capture(source)
    rows = torch.tensor([2, 0])
    state_io.restore(target, {k: _take(v, rows) for k, v in saved.items()}, env_idx=rows)
    after = state_io.capture(target)
    restored = {k: _take(v, rows) for k, v in after.items()}
    _assert_same(restored, {k: _take(v, rows) for k, v in saved.items()}, "restored rows")
    _assert_same({k: _take(v, torch.tensor([1])) for k, v in after.items()},
                 {k: _take(v, torch.tensor([1])) for k, v in untouched.items()}, "the other row")
    seen = (target.surface.hit & target.surface.surface).flatten(1).sum(1).float()  # recounted for restored rows
    total = target.surface.surface.flatten(1).sum(1).float()
    assert torch.equal(target.surface.coverage()[rows], (seen / total)[rows])


def _take(tree, rows: torch.Tensor):
    if isinstance(tree, dict):
        return {k: _take(v, rows) for k, v in tree.items()}
    return tree[rows]


def test_a_state_of_other_scenes_is_refused():
    parts = _parts(2, seed=1)
    saved = state_io.capture(parts)
    saved["scene_idxs"] = torch.tensor([0, 1])
    with pytest.raises(ValueError, match="saved in scenes"):
        state_io.restore(parts, saved)


@pytest.mark.render
def test_a_state_of_another_scene_at_the_same_index_is_refused_before_anything_is_written():
    """Two envs, each with one scene at index 0 (two different houses): a state of one is refused by the other, by
    the scenes' content, and the refused env steps on exactly as if nothing had been tried."""
    kwargs = dict(camera_width=32, camera_height=32, render_backend="cpu", obs_mode="state_dict")
    here = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room-1000000", **kwargs)
    there = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room-1000001", **kwargs)
    twin = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room-1000000", **kwargs)
    try:
        for env in (here, there, twin):
            env.reset(seed=0)
        there.step(np.array([0.2, 0.0, 0.3], np.float32))
        foreign = there.unwrapped.get_state_dict()
        before = here.unwrapped.get_state_dict()
        with pytest.raises(ValueError, match="another scene"):
            here.unwrapped.set_state_dict(foreign)
        _assert_same(before, here.unwrapped.get_state_dict(), "state")  # actors and task alike: nothing written
        action = np.array([0.3, 0.1, -0.2], np.float32)
        stepped, reference = here.step(action), twin.step(action)
        assert float(stepped[4]["coverage_3d"][0]) == float(reference[4]["coverage_3d"][0])
        np.testing.assert_array_equal(here.unwrapped.agent_xy.numpy(), twin.unwrapped.agent_xy.numpy())
    finally:
        for env in (here, there, twin):
            env.close()
