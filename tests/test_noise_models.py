"""The sensor-noise models (docs/evaluation.md, "Noise models"): with zero noise each is the noiseless
episode, depth noise has the spread it is given on a rendered wall, and the paper's "observation" model
corrupts the policy's map while coverage scores what the true cameras saw."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gleam_ms.ops.depth import RANGE_RELATIVE_REFERENCE_M, PoseNoise

from test_policies import START_A
from test_protocol import make_env

# Fixed places to look from in the two-room test scene (room A, then through the doorway into room B).
VIEWPOINTS = [(1.0, 1.0, 0.0), (3.0, 2.0, 0.8), (4.0, 3.0, 1.6), (6.5, 2.0, -0.5)]


def _step_through(env, actions) -> list[tuple]:
    """Reset at START_A, play the actions, return what each step's info and map were."""
    torch.manual_seed(0)
    env.reset(seed=0, options={"start_pose": START_A})
    base, out = env.unwrapped, []
    for action in actions:
        _, reward, _, _, info = env.step(torch.as_tensor(action, dtype=torch.float32)[None])
        out.append((float(info["coverage"][0]), float(info["coverage_3d"][0]), float(reward[0]),
                    base.agent_xy[0].tolist(), base.map_state().clone(), base.surface_coverage.hit.clone()))
    return out


@pytest.mark.render
@pytest.mark.parametrize("model", PoseNoise.MODELS)
def test_zero_noise_gives_the_noiseless_episode_under_every_model(model):
    actions = [(0.3, 0.1, 0.2), (0.2, -0.2, -0.4), (0.0, 0.3, 0.5)]
    clean = make_env("paper", 5, pose_noise_model="belief-drift")
    zero = make_env("paper", 5, pose_noise_model=model, pose_noise_std_m=0.0, depth_noise_std_m=0.0,
                    depth_noise_model="range-relative")
    try:
        expected, got = _step_through(clean, actions), _step_through(zero, actions)
        assert zero.unwrapped.explorer.mapper.truth_grid is None  # nothing to keep apart without noise
        for e, g in zip(expected, got):
            assert e[:4] == g[:4]
            assert torch.equal(e[4], g[4]) and torch.equal(e[5], g[5])
    finally:
        clean.close()
        zero.close()


def _observe(env, points) -> None:
    torch.manual_seed(1)
    env.reset(seed=0, options={"start_pose": points[0]})
    for x, y, yaw in points[1:]:
        env.unwrapped.observe_from(torch.tensor([[x, y]]), torch.tensor([yaw]))


@pytest.mark.render
def test_observation_model_scores_the_true_cameras_and_corrupts_only_the_policy_map():
    noisy = dict(pose_noise_std_m=0.4, depth_noise_std_m=0.1)
    clean = make_env("paper", 5)
    observation = make_env("paper", 5, pose_noise_model="observation", **noisy)
    drift = make_env("paper", 5, pose_noise_model="belief-drift", **noisy)
    try:
        for env in (clean, observation, drift):
            _observe(env, VIEWPOINTS)
        c, o, d = clean.unwrapped, observation.unwrapped, drift.unwrapped
        assert o.explorer.scores_true_sensor and not d.explorer.scores_true_sensor
        # the scored quantities are the noiseless ones, exactly
        assert torch.equal(o.covered, c.covered) and torch.equal(o.surface_coverage.hit, c.surface_coverage.hit)
        assert torch.equal(o.coverage, c.coverage) and torch.equal(o.coverage_3d, c.coverage_3d)
        # the policy's map is the misregistered one, the same as belief drift builds from the same draws
        assert not torch.equal(o.map_state(), c.map_state())
        assert torch.equal(o.map_state(), d.map_state())
        assert torch.equal(o.surface_reconstruction.hit, d.surface_coverage.hit)
        # belief drift scores that map, and loses coverage to the smear
        assert float(d.coverage_3d[0]) < float(c.coverage_3d[0])
        # the state dict carries both maps: restoring into a fresh env reproduces the scored and the policy map
        state = observation.unwrapped.get_state_dict()
        fresh = make_env("paper", 5, pose_noise_model="observation", **noisy)
        try:
            fresh.reset(seed=0, options={"start_pose": START_A})
            fresh.unwrapped.set_state_dict(state)
            f = fresh.unwrapped
            assert torch.equal(f.map_state(), o.map_state()) and torch.equal(f.explorer.mapper.truth_grid.log_odds, o.explorer.mapper.truth_grid.log_odds)
            assert torch.equal(f.surface_reconstruction.hit, o.surface_reconstruction.hit)
        finally:
            fresh.close()
    finally:
        for env in (clean, observation, drift):
            env.close()


@pytest.mark.render
@pytest.mark.parametrize("model", ["gaussian", "range-relative"])
def test_depth_noise_has_the_given_spread_on_a_rendered_wall(model):
    sigma = 0.05
    env = make_env("gleam-ms", 3, depth_noise_std_m=sigma, depth_noise_model=model)
    try:
        torch.manual_seed(2)
        env.reset(seed=0, options={"start_pose": START_A})
        base = env.unwrapped
        true_depth, _, _ = base._render_rays()  # the same pose renders the same image
        noisy_depth = base.keyframe_rays()[0]
        valid = true_depth > 0
        residual = (noisy_depth - true_depth)[valid].double()
        if model == "range-relative":
            residual = residual / (true_depth[valid].double() / RANGE_RELATIVE_REFERENCE_M) ** 2
        n = residual.numel()
        assert n > 5000
        # the sample std of n Gaussian draws is within 4 / sqrt(2n) of sigma (relative) with near certainty
        assert abs(float(residual.std()) / sigma - 1.0) < 4.0 / np.sqrt(2 * n)
        assert abs(float(residual.mean())) < 4.0 * sigma / np.sqrt(n)
    finally:
        env.close()


@pytest.mark.render
def test_observation_model_plans_from_the_believed_pose_and_flies_from_the_true_one():
    from gleam_ms.ops.egocentric import egocentric_map  # the task's crop

    env = make_env("paper", 5, pose_noise_model="observation", pose_noise_std_m=0.3)
    try:
        torch.manual_seed(0)
        env.reset(seed=0, options={"start_pose": START_A})
        base = env.unwrapped
        assert base.explorer.belief.plans_in_belief
        base.pose_noise.std_xy_m = 0.0
        base.pose_noise.offset_xy[:] = torch.tensor([0.3, -0.2])  # cumulative with zero increments: it stays
        start = base.agent_xy[0].clone()
        assert torch.allclose(base.believed_xy[0], start + torch.tensor([0.3, -0.2]))
        _, _, terminated, _, info = env.step(torch.tensor([[0.2, 0.0, 0.0]]))  # 1.28 m forward (+x)
        assert not bool(info["collision"][0]) and int(info["rejected_goal"][0]) == 0
        # the drone flew the planned displacement from its true pose ...
        assert torch.allclose(base.agent_xy[0], start + torch.tensor([1.28, 0.0]), atol=1e-5)
        # ... planned from the believed cell on its map ...
        believed_start = torch.floor((start + torch.tensor([0.3, -0.2]) - base.gt.origin_xy[0]) / base.cfg.map_cell_size_m)
        assert base.last_path[0, 0].tolist() == believed_start.long().tolist()
        # ... and sees its map around the pose it believes
        cfg = base.cfg
        expected = egocentric_map(base.map_state(), base.gt.origin_xy, cfg.map_cell_size_m, base.believed_xy,
                                  base.believed_yaw, size=cfg.ego_map_size, ego_cell_size_m=cfg.ego_cell_size_m,
                                  frontier_variant=cfg.frontier_variant)
        assert torch.equal(base.ego_map(), expected)
        assert not torch.equal(base.believed_xy, base.agent_xy)
    finally:
        env.close()
