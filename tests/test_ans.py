"""ANS / OccAnt global policy: the G x G observation, goal decoding, the training wrapper, training,
checkpoints and the OccAnt reward.

Oracles are plain numpy loops over hand-made maps; the env tests run GLEAM-Explore-v0 on the procedural
4-room house with 64 x 64 cameras (one env for the module, one more inside the wrapper tests).
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import gleam_ms  # noqa: F401  (registers the env)
from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.ops.navigation import decode_goal_se2
from gleam_ms.policies.global_goal import global_goal_action, observed_map
from gleam_ms.policies.global_map import (correct_area_m2, global_grid, global_map_observation, goal_cell_in_block,
                                          known_area_m2)
from gleam_ms.rl.global_goal_env import GlobalGoalEnv, ground_truth_occupancy, make_global_goal_env

REPO = Path(__file__).resolve().parents[1]
SCENE = "procthor-4-room-0"
SMALL = dict(camera_width=64, camera_height=64)


# ---------------------------------------------------------------------------------------------------------------
# observation builder and goal decoding against numpy oracles
# ---------------------------------------------------------------------------------------------------------------

def oracle_observation(state: np.ndarray, agent: tuple[int, int], visited: np.ndarray, g: int) -> np.ndarray:
    """Block-by-block loops: blocks of k = ceil(max(H, W) / g) cells, cells beyond the map unknown."""
    h, w = state.shape
    k = math.ceil(max(h, w) / g)
    out = np.zeros((4, g, g), np.float32)
    for bi in range(g):
        for bj in range(g):
            cells = [(i, j) for i in range(bi * k, bi * k + k) for j in range(bj * k, bj * k + k) if i < h and j < w]
            out[0, bi, bj] = any(state[i, j] == OCCUPIED for i, j in cells)
            out[1, bi, bj] = sum(state[i, j] in (FREE, OCCUPIED) for i, j in cells) / (k * k)
            out[2, bi, bj] = agent in cells
            out[3, bi, bj] = any(visited[i, j] for i, j in cells)
    return out


def test_observation_matches_a_block_by_block_oracle():
    rng = np.random.default_rng(0)
    state = rng.choice([UNKNOWN, FREE, OCCUPIED], size=(2, 11, 7), p=[0.5, 0.4, 0.1]).astype(np.uint8)
    visited = rng.random((2, 11, 7)) < 0.1
    agents = np.array([[10, 6], [4, 0]])
    obs = global_map_observation(torch.as_tensor(state), torch.as_tensor(agents), torch.as_tensor(visited), size=4)
    assert obs.shape == (2, 4, 4, 4) and obs.dtype == torch.float32
    for b in range(2):
        expected = oracle_observation(state[b], tuple(agents[b]), visited[b], 4)
        np.testing.assert_allclose(obs[b].numpy(), expected, atol=1e-6)
    assert global_grid((11, 7), 4).block == 3  # 11 cells -> 3 per block, padded to 12


def test_observation_of_a_map_smaller_than_the_grid_keeps_every_cell():
    state = np.full((1, 5, 3), FREE, np.uint8)
    state[0, 2, 1] = OCCUPIED
    obs = global_map_observation(torch.as_tensor(state), torch.tensor([[0, 0]]), torch.zeros(1, 5, 3, dtype=torch.bool),
                                 size=8)
    np.testing.assert_allclose(obs[0].numpy(), oracle_observation(state[0], (0, 0), np.zeros((5, 3), bool), 8))
    assert float(obs[0, 1].sum()) == 15.0 and float(obs[0, 0, 2, 1]) == 1.0


def test_goal_cell_prefers_the_block_then_the_nearest_allowed_cell():
    g, h, w = 4, 12, 12  # k = 3
    grid = global_grid((h, w), g)
    allowed = np.zeros((h, w), bool)
    allowed[3:6, 3:6] = True          # all of block (1, 1)
    allowed[0, 11] = True             # one cell of block (0, 3), off its centre
    allowed[10, 1] = True             # far away
    cases = {1 * g + 1: "block", 0 * g + 3: "block", 3 * g + 3: "nearest"}
    actions = torch.tensor(list(cases))
    cells = goal_cell_in_block(actions, torch.as_tensor(allowed)[None].expand(len(cases), -1, -1), grid).numpy()
    free_cells = np.argwhere(allowed)
    for (action, kind), cell in zip(cases.items(), cells):
        bi, bj = divmod(action, g)
        centre = np.array([bi * 3 + 1, bj * 3 + 1])
        assert allowed[cell[0], cell[1]]
        in_block = [c for c in free_cells if c[0] // 3 == bi and c[1] // 3 == bj]
        pool = in_block if kind == "block" else free_cells
        best = min(float(np.sum((c - centre) ** 2)) for c in pool)
        assert float(np.sum((cell - centre) ** 2)) == best
        if kind == "block":
            assert (cell[0] // 3, cell[1] // 3) == (bi, bj)
    assert tuple(cells[0]) == (4, 4)  # the free block's own centre
    none = goal_cell_in_block(torch.tensor([5]), torch.zeros(1, h, w, dtype=torch.bool), grid)
    assert tuple(none[0].tolist()) == (4, 4)  # nothing allowed: the block centre, for the task to judge


def test_area_rewards_against_numpy():
    rng = np.random.default_rng(1)
    state = rng.choice([UNKNOWN, FREE, OCCUPIED], size=(3, 9, 13)).astype(np.uint8)
    occupancy = rng.random((3, 9, 13)) < 0.3
    expected_correct = (((state == FREE) & ~occupancy) | ((state == OCCUPIED) & occupancy)).sum((1, 2)) * 0.01
    expected_known = (state != UNKNOWN).sum((1, 2)) * 0.01
    np.testing.assert_allclose(correct_area_m2(torch.as_tensor(state), torch.as_tensor(occupancy), 0.1).numpy(),
                               expected_correct, rtol=1e-6)
    np.testing.assert_allclose(known_area_m2(torch.as_tensor(state), 0.1).numpy(), expected_known, rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# the real env
# ---------------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def env():
    env = gym.make("GLEAM-Explore-v0", scenes=SCENE, render_backend="cpu", **SMALL)
    env.reset(seed=0)
    yield env
    env.close()


def test_goals_are_valid_for_the_task(env):
    base = env.unwrapped
    env.reset(seed=3)
    grid = global_grid(base.gt.shape, 64)
    rng = np.random.default_rng(3)
    accepted = 0
    for step in range(8):
        state = base.map_state()[0].cpu().numpy()
        cell = int(rng.integers(0, 64 * 64))
        action = global_goal_action(base.policy_view(), torch.tensor([cell]), grid)
        xy, _ = decode_goal_se2(action, base.agent_xy, base.agent_yaw, base.cfg.translation_range_m,
                                base.cfg.rotation_range_rad)
        goal = torch.floor((xy - base.gt.origin_xy) / base.cfg.map_cell_size_m).long()[0].numpy()
        h, w = state.shape
        assert 0 <= goal[0] < h and 0 <= goal[1] < w, "goal outside the map"
        env.step(action)
        rejected = int(base.rejected_goal[0])
        assert state[goal[0], goal[1]] == FREE or rejected != 0
        accepted += rejected == 0
    assert accepted == 8  # every goal lands on a reachable known-free cell within reach


def test_visited_trace_and_position_channel_follow_the_agent(env):
    from gleam_ms.policies.global_map import VisitedTrace

    base = env.unwrapped
    env.reset(seed=4)
    trace = VisitedTrace()
    trace.reset(base.policy_view())
    grid = global_grid(base.gt.shape, 64)
    cells = [tuple(base.agent_cells()[0].tolist())]
    for cell in (100, 2000, 3000):
        env.step(global_goal_action(base.policy_view(), torch.tensor([cell]), grid))
        trace.update(base.policy_view())
        cells.append(tuple(base.agent_cells()[0].tolist()))
        path = base.last_path[0, : int(base.last_path_lengths[0])].numpy()
        assert all(trace.cells[0, i, j] for i, j in path)
    assert all(bool(trace.cells[0, i, j]) for i, j in cells)
    obs = global_map_observation(base.map_state(), base.agent_cells(), trace.cells, 64)[0].numpy()
    k = grid.block
    i, j = cells[-1]
    assert obs[2, i // k, j // k] == 1.0 and obs[2].sum() == 1.0
    assert all(obs[3, a // k, b // k] == 1.0 for a, b in cells)


def test_ground_truth_occupancy_lies_in_the_collision_map_and_holds_the_layout(env):
    base = env.unwrapped
    occupancy = ground_truth_occupancy(base.privileged_inputs())
    assert occupancy.shape == base.map_state().shape and occupancy.dtype == torch.bool
    assert not (occupancy & ~base.gt.collision).any()  # collision = occupancy grown by the drone radius
    assert not (base.gt.layout & ~occupancy).any()     # the layout is obstacle outline
    assert 0.02 < float(occupancy.float().mean()) < 0.9


@pytest.fixture(scope="module")
def wrapped():
    env = make_global_goal_env(SCENE, dict(SMALL, max_episode_steps=6), size=64, reward="correct_area")
    yield env
    env.close()


def test_wrapper_passes_sb3_check_env(wrapped):
    from stable_baselines3.common.env_checker import check_env

    check_env(wrapped, warn=False, skip_render_check=True)
    assert wrapped.observation_space.shape == (4, 64, 64) and wrapped.action_space.n == 64 * 64


def test_correct_area_reward_against_a_numpy_oracle(wrapped):
    base = wrapped.unwrapped
    obs, _ = wrapped.reset(seed=7)
    h, w = base.gt.shape
    truth = np.ones((h, w), bool)  # padded as the task pads: outside the footprint is occupied
    occ = base.scene_ground_truths()[0].occupancy
    truth[: occ.shape[0], : occ.shape[1]] = occ

    def correct(state):
        return (((state == FREE) & ~truth) | ((state == OCCUPIED) & truth)).sum() * base.cfg.map_cell_size_m ** 2

    before = correct(base.map_state()[0].cpu().numpy())
    for cell in (500, 1500):
        obs, reward, _, _, info = wrapped.step(cell)
        after = correct(base.map_state()[0].cpu().numpy())
        penalty = base.cfg.collision_penalty * (bool(info["collision"]) or bool(info["goal_penalty"]))
        assert reward == pytest.approx(0.1 * (after - before) + penalty, abs=1e-4)
        before = after
    assert obs.dtype == np.float32 and obs.shape == (4, 64, 64)


# ---------------------------------------------------------------------------------------------------------------
# training, checkpoints, policies
# ---------------------------------------------------------------------------------------------------------------

TINY = ["--scenes", SCENE, "--num-envs", "1", "--camera-size", "64", "--max-episode-steps", "4", "--n-steps", "8",
        "--batch-size", "8", "--n-epochs", "1", "--checkpoint-freq", "8", "--no-progress-bar", "--seed", "2"]


def _train(*extra):
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_ans.py"), *TINY, *extra],
                          capture_output=True, text=True, timeout=900, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc


def test_training_saves_resumes_exports_and_the_policy_drives_the_env(env, tmp_path):
    from stable_baselines3 import PPO

    from gleam_ms.policies import load_policy
    from gleam_ms.policies.ans import ANSPolicy

    out = tmp_path / "run"
    _train("--out", str(out), "--total-timesteps", "8")
    assert PPO.load(out / "final.zip", device="cpu").num_timesteps == 8
    _train("--out", str(out), "--resume", str(out / "checkpoints"), "--total-timesteps", "16")
    model = PPO.load(out / "final.zip", device="cpu")
    assert model.num_timesteps == 16 and model.gleam_global_map == {"source": "observed"}
    shipped = tmp_path / "ans.pt"
    subprocess.run([sys.executable, str(REPO / "examples" / "train_ans.py"), "--export", str(out / "final.zip"),
                    str(shipped)], check=True, capture_output=True, cwd=REPO, timeout=120)

    base = env.unwrapped
    obs, _ = env.reset(seed=5)
    policy = load_policy(f"ans:{shipped}", base, seed=0)
    assert isinstance(policy, ANSPolicy)
    policy.reset(base)
    for _ in range(3):
        obs, *_ = env.step(policy.act(obs, base))
        assert int(base.rejected_goal[0]) == 0
    with pytest.raises(ValueError, match="occant"):
        ANSPolicy.from_checkpoint(str(_relabel(shipped, tmp_path)), base)


def _relabel(path: Path, tmp_path: Path) -> Path:
    """A copy of an ANS checkpoint that claims to be OccAnt's (to check the guard between the two)."""
    from stable_baselines3 import PPO

    model = PPO.load(path, device="cpu")
    model.gleam_global_map = {"source": "anticipated", "anticipation": "missing.pt"}
    out = tmp_path / "relabelled.zip"
    model.save(out)
    return out


def test_missing_or_corrupt_weights_give_one_clear_error(env, tmp_path):
    from gleam_ms.policies import load_policy
    from gleam_ms.policies.ans import ANSPolicy, OccAntPolicy

    base = env.unwrapped
    with pytest.raises(FileNotFoundError, match="not found"):
        load_policy(f"ans:{tmp_path / 'none.pt'}", base)
    with pytest.raises(FileNotFoundError, match="train_ans.py"):
        ANSPolicy.from_checkpoint(str(tmp_path / "none.pt"), base)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a zip at all")
    for cls in (ANSPolicy, OccAntPolicy):
        with pytest.raises(ValueError, match="could not load") as info:
            cls.from_checkpoint(str(corrupt), base)
        assert "\n" not in str(info.value).strip()


def test_occant_trains_on_the_anticipated_map_and_records_its_weights(env, tmp_path):
    """Uses an untrained OccupancyNet: checks the plumbing, not the anticipation's quality."""
    occupancy_net = pytest.importorskip("gleam_ms.predictors.occupancy_net")
    from stable_baselines3 import PPO

    from gleam_ms.core.file_digest import file_sha256
    from gleam_ms.policies.ans import OccAntPolicy

    torch.manual_seed(0)
    weights = tmp_path / "anticipation.pt"
    occupancy_net.save_predictors(weights, [occupancy_net.OccupancyNet(occupancy_net.NetConfig(base_channels=8))])
    out = tmp_path / "occant"
    _train("--out", str(out), "--total-timesteps", "8", "--anticipation", str(weights))
    record = PPO.load(out / "final.zip", device="cpu").gleam_global_map
    assert record == {"source": "anticipated", "anticipation": str(weights), "anticipation_sha256": file_sha256(str(weights))}

    base = env.unwrapped
    obs, _ = env.reset(seed=6)
    policy = OccAntPolicy.from_checkpoint(str(out / "final.zip"), base, seed=0)
    policy.reset(base)
    anticipated = policy.map_source(base)
    observed = base.map_state()
    known = observed != UNKNOWN
    assert torch.equal(anticipated[known], observed[known]) and (anticipated != UNKNOWN).sum() > known.sum()
    obs, *_ = env.step(policy.act(obs, base))
    assert int(base.rejected_goal[0]) == 0
    weights.unlink()
    with pytest.raises(FileNotFoundError, match="anticipation weights"):
        OccAntPolicy.from_checkpoint(str(out / "final.zip"), base)
