"""Goal masking for goal-cell policies: every goal it allows is one the task's planner accepts, along a path clear of
unknown cells as of obstacles, on a real render of the two-room scene; the masked policy only ever picks allowed
cells."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy.ndimage import distance_transform_edt

from gleam_ms.core.constants import OCCUPIED, UNKNOWN
from gleam_ms.explorer.planner import Planner
from gleam_ms.ops.navigation import decode_goal_cell, narrow_inflation_cells, plan_moves, planner_options
from gleam_ms.policies import load_policy


from test_policies import START_A, make_test_env


def assert_paths_keep_clear_of_unknown(base) -> None:
    """Every allowed goal's task path keeps clear of unknown cells as well as of obstacles (the agent's own cell
    excepted); SciPy's distance transform of the hazards is the independent check."""
    view = base.policy_view()
    allowed = torch.nonzero(view.goal_mask()[0])[:, 0]
    allowed = allowed[torch.randperm(len(allowed), generator=torch.Generator().manual_seed(0))[:100]]
    goal_xy, _ = decode_goal_cell(allowed, base.agent_xy.expand(len(allowed), 2),
                                  base.agent_yaw.expand(len(allowed)), base.cfg.ego_map_size, base.cfg.ego_cell_size_m)
    state = base.map_state()
    hazard_distance = distance_transform_edt((state[0] != OCCUPIED).numpy() & (state[0] != UNKNOWN).numpy())
    planner = base.explorer.planner()
    start = base.agent_cells()
    paths, lengths, accepted = Planner(base.cfg, state.expand(len(allowed), -1, -1),
                                       start.expand(len(allowed), -1)).candidate_paths()(
        base.explorer.frame.cell_of(goal_xy))
    assert bool(accepted.all())
    # A path of the first search keeps the planner's clearance; one of the narrow second search (a doorway), the
    # drone radius with its whole square known free.
    narrow = narrow_inflation_cells(base.cfg)
    wide = 0
    for path, length in zip(paths.tolist(), lengths.tolist()):
        clearance = min(hazard_distance[tuple(cell)] for cell in path[1:length]) if length > 1 else np.inf
        assert clearance > narrow, path
        wide += clearance > planner.inflation_cells()
    assert wide > 0


@pytest.mark.render
def test_every_allowed_goal_is_accepted_by_the_planner_and_the_masked_policy_keeps_to_them():
    env = make_test_env(control_mode="goal_cell", max_episode_steps=4)
    try:
        obs, _ = env.reset(seed=0, options={"start_pose": START_A})
        base = env.unwrapped
        mask = base.policy_view().goal_mask()[0]
        allowed = torch.nonzero(mask)[:, 0]
        assert 0 < len(allowed) < mask.numel()
        rng = np.random.default_rng(0)
        picks = torch.as_tensor(rng.choice(allowed.numpy(), size=min(40, len(allowed)), replace=False))
        goal_xy, _ = decode_goal_cell(picks, base.agent_xy.expand(len(picks), 2), base.agent_yaw.expand(len(picks)),
                                      base.cfg.ego_map_size, base.cfg.ego_cell_size_m)
        cfg = base.cfg
        for xy in goal_xy:  # the task's own planner, one goal at a time
            plan = plan_moves(base.map_state(), base.agent_cells(), base.explorer.frame.cell_of(xy[None], clip=False),
                              **planner_options(cfg))
            assert bool(plan.accepted[0]), int(plan.reason[0])
        policy = load_policy("gleam", base, seed=0, deterministic=False, goal_mask=True)
        policy.reset(base)
        for _ in range(3):
            allowed_now = base.policy_view().goal_mask()[0]
            action = policy.act(obs, base)
            assert bool(allowed_now[int(action[0])])
            obs, _, _, _, info = env.step(action)
            assert int(info["rejected_goal"][0]) == 0
            assert_paths_keep_clear_of_unknown(base)
        with pytest.raises(ValueError, match="goal-mask"):
            load_policy("fbe", base, goal_mask=True)
    finally:
        env.close()


@pytest.mark.render
def test_a_checkpoint_trained_with_the_mask_acts_with_it(tmp_path):
    """A head trained on the goal_mask observation is evaluated with the same mask: the evaluator's policy gives it
    the view's mask, and every goal it picks is one the mask allows."""
    from stable_baselines3 import PPO

    from gleam_ms.policies.flat_observation import flat_observation_space
    from gleam_ms.rl.spatial_policy import SpatialGoalPolicy, spatial_policy_kwargs

    class MaskedSpaces(gym.Env):
        observation_space = flat_observation_space(128, 30, goal_mask=True)
        action_space = gym.spaces.Discrete(128 * 128)

    model = PPO(SpatialGoalPolicy, MaskedSpaces(), policy_kwargs=spatial_policy_kwargs(), n_steps=16, batch_size=16,
                seed=0, device="cpu")
    model.save(tmp_path / "masked.zip")
    env = make_test_env(control_mode="goal_cell", max_episode_steps=4)
    try:
        base = env.unwrapped
        policy = load_policy(str(tmp_path / "masked.zip"), base, seed=0, deterministic=False, trust_checkpoint=True)
        obs, _ = env.reset(seed=3, options={"start_pose": START_A})
        for _ in range(3):
            allowed = base.policy_view().goal_mask()[0]
            assert not allowed.all()  # a real mask: some goals are ruled out
            action = policy.act(obs, base)
            assert bool(allowed[int(action[0])])
            obs, _, _, _, info = env.step(action)
            assert not bool(info["rejected_goal"][0])
    finally:
        env.close()


def test_revisits_are_the_cells_near_the_agent_or_a_real_history_pose():
    """A scalar loop over cells and poses is the oracle; unfilled history rows never count."""
    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.explorer.goal_mask import REVISIT_RADIUS_M, revisits

    cfg = ExploreConfig(ego_map_size=16, ego_cell_size_m=0.4)
    rng = np.random.default_rng(3)
    history = torch.tensor(rng.uniform(-3, 3, (2, 5, 3)), dtype=torch.float32)
    filled = torch.tensor([3, 0])
    got = revisits(cfg, history, filled).reshape(2, 16, 16).numpy()
    for b in range(2):
        poses = [(0.0, 0.0)] + [tuple(history[b, k, :2].tolist()) for k in range(int(filled[b]))]
        for r in range(16):
            for c in range(16):
                forward, left = (r - 8) * 0.4, (c - 8) * 0.4
                want = any(np.hypot(forward - x, left - y) < REVISIT_RADIUS_M for x, y in poses)
                assert bool(got[b, r, c]) == want, (b, r, c)
    assert got[0].sum() > got[1].sum() > 0  # env 1: only the agent's own neighbourhood
