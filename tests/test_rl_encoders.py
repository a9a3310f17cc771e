"""Encoders on synthetic observations: shapes, parameter counts, gradients, map inputs."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from gleam_ms.core.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN
from gleam_ms.rl.encoders import ENCODERS, MAP_INPUTS, MapInput, count_parameters, make_policy_kwargs
from gleam_ms.policies.flat_observation import flat_observation_space, flatten_observation

SPACE = flat_observation_space(128, 30)


def _obs(batch=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"ego_map": torch.randint(0, 4, (batch, 128, 128), generator=g).float(),
            "pose_history": torch.randn(batch, 30, 3, generator=g)}


def _extractor(encoder="locotransformer", map_input="semantic", **kw):
    pk = make_policy_kwargs(encoder, map_input, extractor_kwargs=kw)
    return pk["features_extractor_class"](SPACE, **pk["features_extractor_kwargs"])


def test_space_is_not_an_image_for_sb3():
    from stable_baselines3.common.preprocessing import is_image_space, preprocess_obs
    ego = SPACE["ego_map"]
    assert ego.dtype == np.uint8 and ego.low.max() == 0 and ego.high.min() == 3
    assert not is_image_space(ego)
    x = preprocess_obs({"ego_map": torch.full((1, 128, 128), 3, dtype=torch.uint8),
                        "pose_history": torch.zeros(1, 30, 3)}, SPACE)
    assert x["ego_map"].max().item() == 3.0  # not divided by 255


@pytest.mark.parametrize("encoder", ENCODERS)
@pytest.mark.parametrize("map_input", MAP_INPUTS)
def test_output_shape_and_size(encoder, map_input):
    torch.manual_seed(0)
    model = _extractor(encoder, map_input)
    out = model(_obs())
    assert out.shape == (3, 256) and torch.isfinite(out).all()
    assert 0.4e6 <= count_parameters(model) <= 0.6e6, count_parameters(model)


@pytest.mark.parametrize("encoder,pooling", [("locotransformer", "mean"), ("locotransformer", "attention"),
                                             ("unet", None), ("cnn", None)])
def test_gradients_reach_every_parameter(encoder, pooling):
    torch.manual_seed(0)
    model = _extractor(encoder, "semantic", **({"pooling": pooling} if pooling else {}))
    model(_obs(batch=4)).square().mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not missing, missing


def test_locotransformer_tokens_and_positional_encoding():
    torch.manual_seed(0)
    model = _extractor()
    tokens = model.tokens(_obs(batch=2))
    assert model.grid_shape == (12, 12) and tokens.shape == (2, 1 + 144, 64)
    # Same map content at every cell -> tokens differ only through the positional encoding.
    uniform = {"ego_map": torch.full((1, 128, 128), float(FREE)), "pose_history": torch.zeros(1, 30, 3)}
    t = model.tokens(uniform)[0, 1:]
    assert (t[0] - t[-1]).abs().max() > 0
    # Every map token reaches the output directly (all-token pooling, unlike the reference's 32 of 144).
    tokens = model.tokens(_obs(batch=1)).detach().requires_grad_(True)
    model.readout(tokens).sum().backward()
    assert (tokens.grad[0].abs().sum(-1) > 0).all()


def test_map_input_definitions():
    codes = torch.tensor([[[UNKNOWN, FREE, OCCUPIED, FRONTIER]]]).float()
    assert MapInput("binary")(codes).flatten().tolist() == [0.0, 0.0, 1.0, 0.0]
    assert MapInput("probabilistic")(codes).flatten().tolist() == [0.5, 0.0, 1.0, 0.0]
    sem = MapInput("semantic", embed_dim=5)(codes)
    assert sem.shape == (1, 5, 1, 4)
    with pytest.raises(ValueError, match="map_input"):
        MapInput("rgb")


def test_bad_spaces_and_options_are_clear():
    with pytest.raises(ValueError, match="ego_map"):
        _extractor_cls = make_policy_kwargs()["features_extractor_class"]
        _extractor_cls(gym.spaces.Dict({"depth": gym.spaces.Box(0, 255, (4, 64, 64), np.uint8)}))
    with pytest.raises(ValueError, match="encoder"):
        make_policy_kwargs("resnet")
    with pytest.raises(ValueError, match="pooling"):
        _extractor(pooling="max")


def test_flatten_observation_nested_flat_numpy_torch():
    nested = {"agent": {"pose_history": np.zeros((30, 3), np.float32)},
              "extra": {"ego_map": np.ones((128, 128), np.int64)}}
    flat = flatten_observation(nested)
    assert set(flat) == {"ego_map", "pose_history"} and flat["ego_map"].dtype == np.uint8
    assert flatten_observation(flat)["ego_map"] is flat["ego_map"]
    t = flatten_observation({"agent": {"pose_history": torch.zeros(2, 30, 3)},
                             "extra": {"ego_map": torch.zeros(2, 128, 128, dtype=torch.uint8)}})
    assert t["ego_map"].shape == (2, 128, 128)
    with pytest.raises(KeyError, match="ego_map"):
        flatten_observation({"sensor_data": {}})
