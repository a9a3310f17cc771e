"""The spatial (per-cell) action head for goal_cell: shapes, gradients, index order, SB3 round trip, and that
the cell it picks is the cell the task flies to (real env)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from gleam_ms.core.constants import FREE, FRONTIER
from gleam_ms.rl.encoders import count_parameters
from gleam_ms.rl.spatial_policy import SpatialGoalExtractor, SpatialGoalPolicy, spatial_policy_kwargs
from gleam_ms.policies.flat_observation import flat_observation_space

SPACE = flat_observation_space(128, 30)
N_CELLS = 128 * 128


class FlatEnv(gym.Env):
    """A stand-in env with the flat GLEAM observation space and goal_cell actions (no simulator needed to
    build an SB3 model; the real env is used below where the task's semantics matter)."""

    observation_space = SPACE
    action_space = gym.spaces.Discrete(N_CELLS)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def _obs(batch=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"ego_map": torch.randint(0, 4, (batch, 128, 128), generator=g).float(),
            "pose_history": torch.randn(batch, 30, 3, generator=g)}


def _extractor(**kw):
    pk = spatial_policy_kwargs(extractor_kwargs=kw)
    return SpatialGoalExtractor(SPACE, **pk["features_extractor_kwargs"])


def _only_state_logits(extractor, frontier_logit=5.0):
    """Zero every path into the logits except the full-resolution per-state term, which scores
    FRONTIER cells ``frontier_logit`` and every other state 0."""
    with torch.no_grad():
        extractor.cell_logit.weight.zero_()
        extractor.cell_logit.bias.zero_()
        embedding = extractor.map_encoding.embedding.weight          # (4 states, C)
        # Solve w . e_s = target_s for the 1 x 1 conv weights (least squares; C >= 4 makes it exact).
        target = torch.zeros(4)
        target[FRONTIER] = frontier_logit / extractor.logit_gain
        w = torch.linalg.lstsq(embedding, target[:, None]).solution[:, 0]
        extractor.cell_state_logit.weight.copy_(w.view(1, -1, 1, 1))
        extractor.cell_state_logit.bias.zero_()


def test_output_layout_size_and_gradients():
    torch.manual_seed(0)
    model = _extractor()
    out = model(_obs(batch=2))
    assert model.features_dim == N_CELLS + 256 and out.shape == (2, N_CELLS + 256)
    assert torch.isfinite(out).all()
    assert 0.4e6 <= count_parameters(model) <= 0.6e6
    out[:, :N_CELLS].logsumexp(1).sum().backward(retain_graph=True)
    out[:, N_CELLS:].square().mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not missing, missing


def test_logit_index_is_the_goal_cell_index():
    torch.manual_seed(0)
    model = _extractor()
    _only_state_logits(model)
    obs = {"ego_map": torch.full((2, 128, 128), float(FREE)), "pose_history": torch.zeros(2, 30, 3)}
    cells = [(10, 100), (127, 3)]
    for b, (r, c) in enumerate(cells):
        obs["ego_map"][b, r, c] = FRONTIER
    logits = model(obs)[:, :N_CELLS]
    assert logits.argmax(1).tolist() == [r * 128 + c for r, c in cells]
    # the other cells tie: the per-state term is the only non-zero path
    assert torch.allclose(logits[0, :5], torch.zeros(5), atol=1e-5)


def test_initial_policy_is_near_uniform_and_sb3_round_trip(tmp_path):
    model = PPO(SpatialGoalPolicy, FlatEnv(), policy_kwargs=spatial_policy_kwargs(), n_steps=16, batch_size=16,
                seed=0, device="cpu")
    obs = {k: torch.as_tensor(v) for k, v in _obs(batch=4).items()}
    actions = torch.randint(0, N_CELLS, (4,))
    _, log_prob, entropy = model.policy.evaluate_actions(obs, actions)
    assert entropy.min().item() > 0.99 * np.log(N_CELLS)
    assert torch.allclose(log_prob, torch.full_like(log_prob, -np.log(N_CELLS)), atol=0.05)
    model.learn(32)
    model.save(tmp_path / "spatial.zip")
    loaded = PPO.load(tmp_path / "spatial.zip", device="cpu")
    assert isinstance(loaded.policy, SpatialGoalPolicy)
    batch = {k: v.numpy().astype(SPACE[k].dtype) for k, v in _obs(batch=4, seed=1).items()}
    a1, _ = model.predict(batch, deterministic=True)
    a2, _ = loaded.predict(batch, deterministic=True)
    assert a1.shape == (4,) and (a1 == a2).all()
    # the evaluator picks the control mode a checkpoint acts in
    from gleam_ms.evaluation.cli import control_mode_for
    assert control_mode_for(str(tmp_path / "spatial.zip")) == "goal_cell"
    assert control_mode_for("random") == "goal_se2"


def test_wrong_action_space_is_a_clear_error():
    class BoxEnv(FlatEnv):
        action_space = gym.spaces.Box(-1, 1, (3,), np.float32)

    with pytest.raises(ValueError, match="goal_cell"):
        PPO(SpatialGoalPolicy, BoxEnv(), policy_kwargs=spatial_policy_kwargs(), device="cpu")
    with pytest.raises(ValueError, match="unknown spatial-head options"):
        spatial_policy_kwargs(extractor_kwargs={"width": 3})


@pytest.mark.render
def test_the_chosen_cell_is_where_the_task_flies():
    """In the real two-room scene: score one known-free ego cell highest, step, and the agent lands on the
    world position of that cell (index order, ego frame and the task's decoding all agree)."""
    from tests.test_policies import make_test_env

    from gleam_ms.ops.egocentric import ego_cell_to_world
    from gleam_ms.policies.flat_observation import flatten_observation

    env = make_test_env(control_mode="goal_cell")
    try:
        obs, _ = env.reset(seed=0, options={"start_pose": (1.0, 1.0, 0.3)})
        base = env.unwrapped
        flat = flatten_observation(obs)
        ego = flat["ego_map"][0].cpu().numpy()
        # A free cell ~1.5 m away with free neighbours: the planner accepts it.
        rows, cols = np.nonzero(ego == FREE)
        dist = np.hypot(rows - 64, cols - 64)
        pick = np.argmin(np.abs(dist - 15) + 100 * (ego[rows.clip(1, 126) + 1, cols] != FREE))
        r, c = int(rows[pick]), int(cols[pick])
        torch.manual_seed(0)
        extractor = _extractor()
        _only_state_logits(extractor)
        marked = {k: torch.as_tensor(v).float() for k, v in flat.items()}
        ego_codes = marked["ego_map"].clone()
        ego_codes[ego_codes == FRONTIER] = FREE
        ego_codes[0, r, c] = FRONTIER  # the chosen cell is now the only best-scoring one
        marked["ego_map"] = ego_codes
        action = extractor(marked)[:, :N_CELLS].argmax(1)
        assert action.item() == r * 128 + c
        expected = ego_cell_to_world(torch.tensor([float(r)]), torch.tensor([float(c)]), base.agent_xy,
                                     base.agent_yaw, base.cfg.ego_map_size, base.cfg.ego_cell_size_m)[0]
        env.step(action)
        assert int(base.rejected_goal[0]) == 0
        assert torch.allclose(base.agent_xy[0], expected, atol=1e-4), (base.agent_xy, expected)
    finally:
        env.close()


MASKED_SPACE = flat_observation_space(128, 30, goal_mask=True)


class MaskedFlatEnv(FlatEnv):
    observation_space = MASKED_SPACE


def test_the_goal_mask_is_part_of_the_policy(tmp_path):
    """With goal_mask in the observation, no masked cell is chosen, sampled or given probability, in predict and in
    PPO's evaluate_actions alike; the mask survives save / load."""
    model = PPO(SpatialGoalPolicy, MaskedFlatEnv(), policy_kwargs=spatial_policy_kwargs(), n_steps=16, batch_size=16,
                seed=0, device="cpu")
    g = torch.Generator().manual_seed(3)
    mask = torch.zeros(2, 128, 128, dtype=torch.uint8)
    allowed = [(10, 20), (64, 70), (100, 5)]
    for r, c in allowed:
        mask[0, r, c] = 1
    mask[1, 40:44, 90:92] = 1
    obs = {"ego_map": torch.randint(0, 4, (2, 128, 128), generator=g).to(torch.uint8).numpy(),
           "pose_history": torch.randn(2, 30, 3, generator=g).numpy(), "goal_mask": mask.numpy()}
    allowed_index = {r * 128 + c for r, c in allowed}
    for deterministic in (True, False):
        for _ in range(20):
            action, _ = model.predict(obs, deterministic=deterministic)
            assert int(action[0]) in allowed_index and 40 <= int(action[1]) // 128 < 44
    tensors, _ = model.policy.obs_to_tensor(obs)
    actions = torch.tensor([0, 40 * 128 + 90])  # a masked cell, an allowed one
    _, log_prob, entropy = model.policy.evaluate_actions(tensors, actions)
    assert log_prob[0] < -1e6 and log_prob[1] > -np.log(8) - 0.1 and torch.isfinite(entropy).all()
    assert entropy[0] <= np.log(3) + 1e-4
    model.save(tmp_path / "masked.zip")
    loaded = PPO.load(tmp_path / "masked.zip", device="cpu")
    assert int(loaded.predict(obs, deterministic=True)[0][0]) in allowed_index


def test_the_task_observes_the_goal_mask_the_view_gives():
    import gleam_ms  # noqa: F401 - registers the task

    env = gym.make("GLEAM-Explore-v0", scenes="procthor-4-room:test:1", render_backend="cpu", camera_width=32,
                   camera_height=32, control_mode="goal_cell", observe_goal_mask=True)
    try:
        obs, _ = env.reset(seed=2)
        base = env.unwrapped
        space = base.single_observation_space["extra"]["goal_mask"]
        assert space.dtype == np.uint8 and space.high.max() == 1 and space.shape == (128, 128)
        for _ in range(2):
            mask = obs["extra"]["goal_mask"]
            assert torch.equal(mask.bool().reshape(1, -1), base.policy_view().goal_mask())
            assert 0 < int(mask.sum()) < 128 * 128  # some goals are safe, most are not
            cell = int(torch.nonzero(mask.reshape(-1))[0, 0])
            obs, _, _, _, info = env.step(torch.tensor([cell]))
            assert not bool(info["rejected_goal"][0])  # a goal the mask allows is one the planner accepts
    finally:
        env.close()
