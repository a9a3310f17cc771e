"""GLEAM-Explore-v0 on the CPU backend with real SAPIEN renders of a real procedural apartment."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import gleam_ms
from gleam_ms.core.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN
from gleam_ms.ops.depth import depth_to_points
from gleam_ms.ops.planning import geodesic_distance, inflate_obstacles

pytestmark = pytest.mark.render


def make_env(**kwargs):
    kwargs.setdefault("render_backend", "cpu")
    return gym.make(gleam_ms.ENV_ID, **kwargs)


@pytest.fixture(scope="module")
def env():
    env = make_env()
    yield env
    env.close()


def se2_action_towards(base, goal_xy: np.ndarray) -> np.ndarray:
    """goal_se2 action that puts the agent at world ``goal_xy`` (heading kept)."""
    delta = goal_xy - base.agent_xy[0].cpu().numpy()
    yaw = float(base.agent_yaw[0])
    forward = math.cos(yaw) * delta[0] + math.sin(yaw) * delta[1]
    left = -math.sin(yaw) * delta[0] + math.cos(yaw) * delta[1]
    return np.array([forward, left, 0.0], np.float32) / base.cfg.translation_range_m


def reachable_free_cell(base, min_cells: float, max_cells: float) -> np.ndarray:
    """A cell the planner can reach, ``min..max`` cells of path away (world xy of its centre)."""
    state = base.map_state()
    blocked = inflate_obstacles(state == OCCUPIED, 1)
    traversable = (state == FREE) & ~blocked
    start = base.agent_cells()
    traversable[0, start[0, 0], start[0, 1]] = True
    dist = geodesic_distance(traversable, start)[0]
    ok = torch.isfinite(dist) & (dist >= min_cells) & (dist <= max_cells)
    cells = torch.nonzero(ok)
    assert len(cells), "no reachable free cell in range after the first keyframe"
    far = cells[torch.argmax(dist[ok])]
    return (base.gt.origin_xy[0] + (far.float() + 0.5) * base.cfg.map_cell_size_m).cpu().numpy()


def test_spaces_match_returned_values(env):
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    assert base.single_action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    assert env.action_space.shape == (1, 3)
    numpy_obs = {k: {kk: vv.numpy() for kk, vv in v.items()} for k, v in obs.items()}
    assert base.observation_space.contains(numpy_obs)
    ego = obs["extra"]["ego_map"]
    hist = obs["agent"]["pose_history"]
    assert ego.shape == (1, 128, 128) and ego.dtype == torch.uint8
    assert hist.shape == (1, 30, 3) and hist.dtype == torch.float32
    assert set(torch.unique(ego).tolist()) <= {UNKNOWN, FREE, OCCUPIED, FRONTIER}
    assert {FREE, OCCUPIED} <= set(torch.unique(ego).tolist()), "first keyframe should see free space and walls"
    space = base.single_observation_space
    assert space["extra"]["ego_map"].shape == (128, 128)
    assert space["agent"]["pose_history"].shape == (30, 3)
    for key in ("coverage", "coverage_3d", "collision", "success", "keyframes", "trajectory_length"):
        assert key in info and info[key].shape == (1,)
    assert 0.0 < float(info["coverage"]) < 1.0
    assert 0.0 < float(info["coverage_3d"]) < 1.0


def test_seeded_reset_is_reproducible(env):
    obs_a, _ = env.reset(seed=7)
    pose_a = env.unwrapped.agent_xy.clone()
    obs_b, _ = env.reset(seed=7)
    assert torch.equal(pose_a, env.unwrapped.agent_xy)
    assert torch.equal(obs_a["extra"]["ego_map"], obs_b["extra"]["ego_map"])
    env.reset(seed=8)
    assert not torch.equal(pose_a, env.unwrapped.agent_xy)


def test_depth_points_lie_on_scene_surfaces(env):
    env.reset(seed=1)
    base = env.unwrapped
    names = base.CAMERA_NAMES
    depth = torch.stack([base._depth_cache[n]["depth"][..., 0] for n in names], 1).float() / 1000.0
    params = [base._sensors[n].get_params() for n in names]
    points, valid = depth_to_points(depth, torch.stack([p["intrinsic_cv"] for p in params], 1),
                                    torch.stack([p["cam2world_gl"] for p in params], 1))
    pts = points[0][valid[0]].numpy()
    assert len(pts) > 0.9 * valid.shape[1], "a closed apartment returns depth almost everywhere"
    sample = pts[np.random.default_rng(0).choice(len(pts), 4000, replace=False)]
    boxes = base.scene_builder.scenes[0].geometry.boxes.astype(np.float64)
    # Distance from each point to the surface of the nearest box (outside: >0, inside: <0 -> abs).
    q = np.abs(sample[:, None, :] - boxes[None, :, :3]) - boxes[None, :, 3:]
    outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
    inside = np.minimum(q.max(-1), 0)
    surface_distance = np.abs(outside + inside).min(1)
    assert np.quantile(surface_distance, 0.99) < 0.02, f"99% quantile {np.quantile(surface_distance, 0.99):.3f} m"


def test_step_moves_agent_and_increases_coverage(env):
    _, info0 = env.reset(seed=2)
    base = env.unwrapped
    start = base.agent_xy.clone()
    goal = reachable_free_cell(base, 10, 50)
    _, reward, terminated, truncated, info = env.step(se2_action_towards(base, goal))
    assert not bool(info["rejected_goal"]) and not bool(info["collision"])
    assert float(torch.linalg.norm(base.agent_xy - start)) > 0.9
    np.testing.assert_allclose(base.agent_xy[0].numpy(), goal, atol=1e-4)
    assert float(info["trajectory_length"]) >= float(torch.linalg.norm(base.agent_xy - start)) - 0.15
    assert float(info["coverage"]) > float(info0["coverage"])
    expected = 100.0 * (float(info["coverage"]) - float(info0["coverage"]))
    assert float(reward) == pytest.approx(expected, abs=1e-4)
    assert int(info["keyframes"]) == 1 and not bool(terminated) and not bool(truncated)
    hist = base._get_obs_agent()["pose_history"][0]
    assert torch.linalg.norm(hist[0, :2]) == pytest.approx(float(torch.linalg.norm(base.agent_xy - start)), abs=1e-4)
    assert torch.all(hist[1:] == 0)


def _wall_direction(base, max_m: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """A world goal just behind the nearest wall and the wall hit point, along some heading."""
    cell = base.cfg.map_cell_size_m
    xy = base.agent_xy[0].numpy()
    collision = base.gt.collision[0].numpy()
    origin = base.gt.origin_xy[0].numpy()
    for angle in np.linspace(-np.pi, np.pi, 72, endpoint=False):
        direction = np.array([np.cos(angle), np.sin(angle)])
        for d in np.arange(0.2, max_m, cell / 2):
            ij = np.floor((xy + d * direction - origin) / cell).astype(int)
            if collision[ij[0], ij[1]]:
                beyond = xy + (d + 0.6) * direction
                bij = np.floor((beyond - origin) / cell).astype(int)
                if not collision[bij[0], bij[1]]:
                    return beyond, xy + d * direction
                break
    raise AssertionError("no thin wall found within reach")


def test_path_through_wall_is_a_collision(env):
    env.reset(seed=3)
    base = env.unwrapped
    goal, _ = _wall_direction(base)
    base.explorer.mapper.grid.log_odds[:] = base.explorer.mapper.grid.clamp[0]  # the agent wrongly believes everything is free
    base.explorer.forget_derived()  # the env caches the map codes between keyframes
    start = base.agent_xy.clone()
    _, reward, terminated, _, info = env.step(se2_action_towards(base, goal))
    assert bool(info["collision"]) and bool(info["fail"]) and bool(terminated)
    assert float(reward) == pytest.approx(-1.0)
    # The drone stops before the wall, not behind it.
    assert float(torch.linalg.norm(base.agent_xy - start)) < float(np.linalg.norm(goal - start[0].numpy()))


def _cell_with_state(base, code: int, max_m: float = 5.0) -> np.ndarray:
    """World xy of the centre of a map cell in state ``code`` within ``max_m`` of the agent."""
    state = base.map_state()[0]
    cell = base.cfg.map_cell_size_m
    ij = torch.nonzero(state == code).float()
    xy = base.gt.origin_xy[0] + (ij + 0.5) * cell
    near = torch.linalg.norm(xy - base.agent_xy[0], dim=1) < max_m
    assert near.any(), f"no cell in state {code} within {max_m} m"
    return xy[near][0].numpy()


@pytest.mark.parametrize("code, reason", [(UNKNOWN, 3), (OCCUPIED, 2)])
def test_rejected_goal_stays_with_penalty(env, code, reason):
    env.reset(seed=4)
    base = env.unwrapped
    goal = _cell_with_state(base, code)  # unknown space is unreachable; a known wall is an obstacle
    start = base.agent_xy.clone()
    _, reward, terminated, _, info = env.step(se2_action_towards(base, goal))
    assert int(base.rejected_goal) == reason
    assert bool(info["rejected_goal"]) and not bool(info["collision"]) and not bool(terminated)
    assert torch.equal(base.agent_xy, start)
    assert float(reward) == pytest.approx(-1.0)
    assert int(info["keyframes"]) == 1


def test_bad_actions(env):
    env.reset(seed=5)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.nan, 0, 0], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5, np.float32))
    # Out-of-range actions are clipped to the space (documented): same result as the bound.
    env.reset(seed=5)
    env.step(np.array([0.0, 0.0, 7.0], np.float32))
    yaw_clipped = float(env.unwrapped.agent_yaw)
    env.reset(seed=5)
    env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert float(env.unwrapped.agent_yaw) == pytest.approx(yaw_clipped)


def test_fixed_start_pose_and_bad_start(env):
    env.reset(seed=6)
    xy = env.unwrapped.agent_xy[0].numpy().copy()
    env.reset(seed=99, options={"start_pose": (float(xy[0]), float(xy[1]), 0.5)})
    assert np.allclose(env.unwrapped.agent_xy[0].numpy(), xy)
    assert float(env.unwrapped.agent_yaw) == pytest.approx(0.5)
    _, wall = _wall_direction(env.unwrapped)
    with pytest.raises(ValueError, match="obstacle"):
        env.reset(options={"start_pose": (float(wall[0]), float(wall[1]), 0.0)})


@pytest.mark.parametrize("kwargs, match", [
    (dict(control_mode="joint_pos"), "control_mode"),
    (dict(obs_mode="rgb"), "obs_mode"),
    (dict(scenes="no-such-split:train"), "scene"),
    (dict(camera_far_m=50.0), "32"),
])
def test_bad_configuration_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**kwargs)


def test_goal_cell_mode_and_depth_obs():
    env = make_env(control_mode="goal_cell", obs_mode="depth", camera_width=64, camera_height=32)
    try:
        obs, _ = env.reset(seed=0)
        base = env.unwrapped
        assert base.single_action_space == gym.spaces.Discrete(128 * 128)
        depth = obs["sensor_data"]["depth_cam_0"]["depth"]
        assert depth.shape == (1, 32, 64, 1) and depth.dtype == torch.int16
        # The ego cell two rows ahead of the agent is 0.2 m forward.
        start = base.agent_xy.clone()
        yaw = float(base.agent_yaw)
        action = (64 + 2) * 128 + 64
        _, _, _, _, info = env.step(np.array([action]))
        if not bool(info["rejected_goal"]):
            expected = start[0].numpy() + 0.2 * np.array([math.cos(yaw), math.sin(yaw)])
            np.testing.assert_allclose(base.agent_xy[0].numpy(), expected, atol=1e-4)
    finally:
        env.close()


def test_episode_budget_follows_gym_make():
    """The registered 50 steps by default, ``max_episode_steps`` when given; ManiSkill's
    TimeLimitWrapper stays the outermost wrapper and gymnasium's TimeLimit is gone, as without the budget wrapper."""
    import gymnasium as gym

    from mani_skill.utils.registration import TimeLimitWrapper

    from gleam_ms.registration import ENV_ID

    for steps, expected in ((None, 50), (7, 7)):
        kwargs = {} if steps is None else {"max_episode_steps": steps}
        env = gym.make(ENV_ID, scenes="procthor-4-room-0", render_backend="cpu", camera_width=16, camera_height=16,
                       **kwargs)
        try:
            assert env.unwrapped.episode_budget == expected
            chain, wrappers = env, []
            while isinstance(chain, gym.Wrapper):
                wrappers.append(type(chain).__name__)
                chain = chain.env
            assert "TimeLimit" not in wrappers
            assert isinstance(env, TimeLimitWrapper)
        finally:
            env.close()


def test_end_of_episode_bonus_at_the_budget():
    """+1 at the last step of the budget when coverage > termination_bonus_coverage (here 0)."""
    env = make_env(max_episode_steps=2, termination_bonus_coverage=0.0, camera_width=32, camera_height=32)
    try:
        env.reset(seed=0)
        assert env.unwrapped.episode_budget == 2
        _, r1, _, trunc1, _ = env.step(np.zeros(3, np.float32))
        _, r2, _, trunc2, info = env.step(np.zeros(3, np.float32))
        assert not bool(trunc1) and bool(trunc2)
        assert float(r2) == pytest.approx(100 * float(info["coverage_gain"]) + 1.0, abs=1e-4)
        assert float(r1) < 0.5
    finally:
        env.close()


def test_pose_noise_that_drifts_off_the_map_does_not_stop_the_episode():
    # A believed pose far outside the grid (std 40 m per keyframe) must not crash the mapper: rays then
    # start from the nearest border cell.
    env = make_env(camera_width=32, camera_height=32, pose_noise_std_m=40.0, pose_noise_mode="per-step")
    try:
        env.reset(seed=0)
        base = env.unwrapped
        extent = torch.tensor(base.explorer.mapper.grid.shape, dtype=torch.float32) * base.cfg.map_cell_size_m
        left_the_map = False
        for _ in range(3):
            _, _, terminated, truncated, info = env.step(torch.zeros(1, 3))
            assert torch.isfinite(info["coverage"]).all() and torch.isfinite(base.explorer.mapper.grid.log_odds).all()
            believed, _ = base.pose_noise.apply_to_pose(base.agent_xy, base.agent_yaw)
            offset = believed - base.explorer.mapper.grid.origin_xy
            left_the_map |= bool(((offset < 0) | (offset > extent)).any())
        assert left_the_map  # the case this test is about did happen
    finally:
        env.close()
