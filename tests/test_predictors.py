"""gleam_ms.predictors: crops against numpy slicing, the UNet's shapes, weight files, rollout shards, resumable
training, and the shipped weights against trivial predictors on held-out houses.

Held-out houses: ``procthor-4-room-100`` and ``procthor-2-bed-2-bath-100``, training-split houses that the shipped
predictors never saw (their data came from ``procthor:train:5``, seeds 0-4 of each category).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import ndimage

import gleam_ms
from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.policies import FrontierPolicy, RandomPolicy
from gleam_ms.predictors.egocentric_input import crop_grid, crop_window, local_map_input, paste_grid
from gleam_ms.predictors.occupancy_net import (OccupancyNet, NetConfig, anticipate_global_map, load_predictors,
                                               predict_probabilities, save_predictors)
from gleam_ms.predictor_data.rollouts import (RolloutDataConfig, check_training_scenes, generate_shards,
                                              load_shards, scene_targets, target_crop)
from gleam_ms.predictors.training import TrainConfig, masked_bce, train_predictors

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
HELD_OUT = ["procthor-4-room-100", "procthor-2-bed-2-bath-100"]
SMALL = dict(camera_width=64, camera_height=64)


def numpy_crop(grid: np.ndarray, top_left, size: int, fill=0) -> np.ndarray:
    """Oracle: pad the grid by ``size`` on every side, then slice."""
    padded = np.pad(grid, size, constant_values=fill)
    i, j = int(top_left[0]) + size, int(top_left[1]) + size
    return padded[i : i + size, j : j + size]


def make_env(scenes):
    return gym.make(gleam_ms.ENV_ID, scenes=scenes, render_backend="cpu", obs_mode="state_dict",
                    config=dict(SMALL, scene_update_prob=1.0))


@pytest.fixture(scope="module")
def env():
    env = make_env("procthor-4-room-100")
    yield env
    env.close()


def test_crop_and_paste_match_numpy_slicing():
    rng = np.random.default_rng(0)
    grid = rng.integers(0, 3, size=(2, 20, 30)).astype(np.uint8)
    top_left = torch.tensor([[-5, 22], [10, -3]])
    crops = crop_grid(torch.as_tensor(grid), top_left, 12, fill=7).numpy()
    for b in range(2):
        assert np.array_equal(crops[b], numpy_crop(grid[b], top_left[b], 12, fill=7))
    window = rng.integers(0, 3, size=(2, 12, 12)).astype(np.uint8)
    where = rng.random((2, 12, 12)) < 0.5
    pasted = paste_grid(torch.as_tensor(grid), torch.as_tensor(window), top_left, torch.as_tensor(where)).numpy()
    for b in range(2):
        expected = grid[b].copy()
        for r, c in np.argwhere(where[b]):
            i, j = r + int(top_left[b, 0]), c + int(top_left[b, 1])
            if 0 <= i < 20 and 0 <= j < 30:
                expected[i, j] = window[b, r, c]
        assert np.array_equal(pasted[b], expected)


@pytest.mark.render
def test_local_map_input_and_target_crop_match_the_maps(env):
    env.reset(seed=3)
    base = env.unwrapped
    state = base.map_state()[0].cpu().numpy()
    top_left = base.agent_cells()[0].cpu().numpy() - 32
    assert np.array_equal(crop_window(base.policy_view(), 64)[0].cpu().numpy(), top_left)
    x = local_map_input(base.policy_view(), 64)
    assert x.shape == (1, 2, 64, 64) and x.dtype == torch.float32
    codes = numpy_crop(state, top_left, 64, fill=UNKNOWN)
    assert np.array_equal(x[0, 0].numpy(), (codes == OCCUPIED).astype(np.float32))
    assert np.array_equal(x[0, 1].numpy(), (codes == FREE).astype(np.float32))
    gt = base.scene_ground_truths()[0]
    target, valid = target_crop(base, 64)
    assert np.array_equal(target[0].numpy(), numpy_crop(gt.occupancy.astype(np.uint8), top_left, 64))
    # Valid cells: inside the building. Free cells connected to the grid border never are; navigable cells are.
    _, full_valid = scene_targets(base)
    outside = ndimage.label(~gt.occupancy)[0]
    border = np.unique(np.concatenate([outside[0], outside[-1], outside[:, 0], outside[:, -1]]))
    assert not full_valid[0].numpy()[np.isin(outside, border[border > 0]) & ~gt.navigable].any()
    assert full_valid[0].numpy()[gt.navigable].all()
    assert np.array_equal(valid[0].numpy(), numpy_crop(full_valid[0].numpy(), top_left, 64, fill=False))


def test_occupancy_net_shapes_and_weight_files(tmp_path):
    torch.manual_seed(0)
    models = [OccupancyNet(NetConfig(base_channels=8, levels=lv)) for lv in (2, 3)]
    for model in models:
        for size in (64, 37):
            assert model(torch.rand(3, 2, size, size)).shape == (3, 1, size, size)
    path = tmp_path / "pair.pt"
    ensemble = [OccupancyNet(NetConfig(base_channels=8)) for _ in range(2)]
    save_predictors(path, ensemble, {"note": "test"})
    loaded = load_predictors(path)
    x = torch.rand(2, 2, 32, 32)
    probability = predict_probabilities(loaded, x)
    assert probability.shape == (2, 2, 32, 32) and float(probability.min()) >= 0 and float(probability.max()) <= 1
    assert torch.allclose(probability, predict_probabilities([m.eval() for m in ensemble], x))
    with pytest.raises(FileNotFoundError, match="not found.*train_predictor"):
        load_predictors(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable predictor file"):
        load_predictors(tmp_path / "bad.pt")
    torch.save({"something": 1}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="is not a gleam_ms-occupancy-predictors file"):
        load_predictors(tmp_path / "foreign.pt")


@pytest.mark.render
def test_anticipated_map_keeps_known_cells_and_fills_the_crop(env):
    env.reset(seed=1)
    base = env.unwrapped
    model = load_predictors(CHECKPOINTS / "occant_anticipation_cpu.pt")[0]
    state = base.map_state()[0].numpy()
    out = anticipate_global_map(base.policy_view(), model, size=64)[0].numpy()
    assert out.shape == state.shape and out.dtype == np.uint8 and set(np.unique(out)) <= {UNKNOWN, FREE, OCCUPIED}
    known = state != UNKNOWN
    assert np.array_equal(out[known], state[known])
    i0, j0 = base.agent_cells()[0].numpy() - 32
    window = np.zeros_like(known)
    window[max(i0, 0) : i0 + 64, max(j0, 0) : j0 + 64] = True
    assert (out[window & ~known] != UNKNOWN).all() and (out[~window & ~known] == UNKNOWN).all()
    assert (out[window & ~known] == OCCUPIED).any() and (out[window & ~known] == FREE).any()


def held_out_samples(keyframes=(0, 2, 4)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inputs, target, valid) crops along FBE and Random episodes in the held-out houses."""
    env = make_env(HELD_OUT)
    base, samples = env.unwrapped, []
    try:
        for episode, policy in enumerate([FrontierPolicy(seed=0), RandomPolicy(seed=1)] * 2):
            obs, _ = env.reset(seed=100 + episode)
            policy.reset(base, seed=episode)
            for keyframe in range(max(keyframes) + 1):
                if keyframe in keyframes:
                    target, valid = target_crop(base, 64)
                    samples.append((local_map_input(base.policy_view(), 64)[0].numpy(), target[0].numpy(), valid[0].numpy()))
                obs, *_ = env.step(policy.act(obs, base))
    finally:
        env.close()
    return tuple(np.stack(part) for part in zip(*samples))


def numpy_iou(predicted: np.ndarray, truth: np.ndarray, cells: np.ndarray) -> float:
    predicted, truth = predicted & cells, truth & cells
    return float((predicted & truth).sum() / max((predicted | truth).sum(), 1))


@pytest.fixture(scope="module")
def held_out():
    return held_out_samples()


@pytest.mark.render
@pytest.mark.parametrize("weights", ["occant_anticipation_cpu.pt", "upen_ensemble_cpu.pt"])
def test_trained_predictors_beat_trivial_ones_on_held_out_houses(held_out, weights):
    inputs, target, valid = held_out
    models = load_predictors(CHECKPOINTS / weights)
    probability = predict_probabilities(models, torch.as_tensor(inputs)).mean(0).numpy()
    unseen = valid & (inputs.sum(1) == 0)
    truth = target.astype(bool)
    assert unseen.sum() > 5000, "the held-out crops should hold many unseen cells"
    learned = numpy_iou(probability > 0.5, truth, unseen)
    all_free = numpy_iou(np.zeros_like(truth), truth, unseen)  # 0 by construction
    all_occupied = numpy_iou(np.ones_like(truth), truth, unseen)  # = the occupancy rate of unseen cells
    # "walls go on": unseen cells next to (within 2 cells of) an observed obstacle are occupied.
    near_walls = ndimage.binary_dilation(inputs[:, 0] > 0, structure=np.ones((1, 5, 5), bool))
    walls_go_on = numpy_iou(near_walls, truth, unseen)
    assert learned > max(all_free, all_occupied, walls_go_on) + 0.05, (learned, all_occupied, walls_go_on)


@pytest.mark.render
def test_ensemble_variance_is_higher_on_unseen_cells(held_out):
    inputs, _, valid = held_out
    models = load_predictors(CHECKPOINTS / "upen_ensemble_cpu.pt")
    assert len(models) == 4
    variance = predict_probabilities(models, torch.as_tensor(inputs)).var(0, unbiased=False).numpy()
    unseen = valid & (inputs.sum(1) == 0)
    seen = inputs.sum(1) > 0
    assert variance[unseen].mean() > 2 * variance[seen].mean(), (variance[unseen].mean(), variance[seen].mean())


def test_masked_bce_ignores_invalid_cells():
    rng = np.random.default_rng(0)
    logits, target = rng.normal(size=(2, 5, 5)), rng.random((2, 5, 5)) < 0.3
    valid = rng.random((2, 5, 5)) < 0.6
    p = 1 / (1 + np.exp(-logits))
    oracle = -(target * np.log(p) + (1 - target) * np.log(1 - p))[valid].mean()
    got = masked_bce(torch.as_tensor(logits), torch.as_tensor(target), torch.as_tensor(valid))
    assert abs(float(got) - oracle) < 1e-6


def test_training_resumes_to_the_same_weights(tmp_path):
    rng = np.random.default_rng(0)
    data = {"inputs": rng.integers(0, 2, size=(12, 2, 16, 16)).astype(np.uint8),
            "target": rng.integers(0, 2, size=(12, 16, 16)).astype(np.uint8),
            "valid": rng.random((12, 16, 16)) < 0.8}
    cfg = dict(members=2, batch_size=4, base_channels=4, levels=2)
    straight = train_predictors(data, str(tmp_path / "a.pt"), TrainConfig(epochs=2, **cfg), progress=False)
    train_predictors(data, str(tmp_path / "b.pt"), TrainConfig(epochs=1, **cfg), progress=False)
    resumed = train_predictors(data, str(tmp_path / "b.pt"), TrainConfig(epochs=2, **cfg), progress=False)
    for a, b in zip(straight, resumed):
        for (name, wa), wb in zip(a.state_dict().items(), b.state_dict().values()):
            assert torch.equal(wa, wb), name
    # members differ (seed and bootstrap sample)
    assert not torch.equal(straight[0].head.weight, straight[1].head.weight)
    assert len(load_predictors(tmp_path / "b.pt")) == 2


@pytest.mark.render
def test_rollout_shards_resume_identically(tmp_path):
    cfg = RolloutDataConfig(scenes="procthor-4-room:train:1", episodes=2, episodes_per_shard=1, keyframes=(0, 1))
    paths = generate_shards(str(tmp_path), cfg, progress=False)
    first = {k: v.copy() for k, v in np.load(paths[1]).items()}
    paths[1].unlink()
    generate_shards(str(tmp_path), cfg, progress=False)
    again = np.load(paths[1])
    assert all(np.array_equal(first[k], again[k]) for k in first)
    data = load_shards(str(tmp_path))
    assert data["inputs"].shape == (4, 2, 64, 64) and data["target"].shape == data["valid"].shape == (4, 64, 64)
    assert set(np.unique(data["inputs"])) <= {0, 1} and not (data["inputs"].sum(1) > 1).any()


def test_rollouts_refuse_the_test_split():
    with pytest.raises(ValueError, match="training houses"):
        check_training_scenes("procthor-4-room:train:3,procthor-4-room:test:2")
    check_training_scenes("procthor:train:5")
