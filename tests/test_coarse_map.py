"""The coarse whole-map input: its fractions against a scalar resampling of the map, and the LocoTransformer's
coarse tokens (a policy reads them; a policy without them is unchanged)."""

from __future__ import annotations

import math

import numpy as np
import torch

from gleam_ms.core.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN
from gleam_ms.explorer.coarse_map import COARSE_CELL_SIZE_M, COARSE_MAP_SIZE, COARSE_SAMPLES, coarse_map
from gleam_ms.policies.flat_observation import COARSE_KEY, flat_observation_space
from gleam_ms.rl.spatial_policy import SpatialGoalExtractor, spatial_policy_kwargs


def _house() -> np.ndarray:
    """A 9 m x 14 m map: walls all round, a pillar, an unseen room (whose free neighbours are frontier)."""
    state = np.full((90, 140), FREE, np.uint8)
    state[[0, -1], :] = state[:, [0, -1]] = OCCUPIED
    state[30:40, 60:75] = OCCUPIED
    state[50:85, 100:135] = UNKNOWN
    return state


def _scalar_coarse(state: np.ndarray, cell: float, agent_xy: tuple, yaw: float) -> np.ndarray:
    """Every sample's code by hand (4-neighbour frontier rule, outside the map unknown), then the fractions."""
    h, w = state.shape
    codes = state.copy()
    for i in range(h):
        for j in range(w):
            if state[i, j] == FREE and any(0 <= a < h and 0 <= b < w and state[a, b] == UNKNOWN
                                           for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))):
                codes[i, j] = FRONTIER
    n = COARSE_MAP_SIZE * COARSE_SAMPLES
    step = COARSE_CELL_SIZE_M / COARSE_SAMPLES
    out = np.zeros((4, COARSE_MAP_SIZE, COARSE_MAP_SIZE))
    for r in range(n):
        for c in range(n):
            forward, left = (r - n // 2) * step, (c - n // 2) * step
            x = agent_xy[0] + math.cos(yaw) * forward - math.sin(yaw) * left
            y = agent_xy[1] + math.sin(yaw) * forward + math.cos(yaw) * left
            i, j = math.floor(x / cell), math.floor(y / cell)
            code = codes[i, j] if 0 <= i < h and 0 <= j < w else UNKNOWN
            out[code, r // COARSE_SAMPLES, c // COARSE_SAMPLES] += 1.0 / COARSE_SAMPLES ** 2
    return out


def test_coarse_map_fractions_equal_a_scalar_resampling_of_the_map():
    state = _house()
    for agent_xy, yaw in (((3.03, 5.07), 0.0), ((6.11, 10.02), 2.3)):
        got = coarse_map(torch.tensor(state)[None], torch.zeros(1, 2), 0.1, torch.tensor([agent_xy]),
                         torch.tensor([yaw]))[0].numpy()
        want = _scalar_coarse(state, 0.1, agent_xy, yaw)
        # A sample within float rounding of a cell edge may land on either side: allow a few.
        assert np.abs(got - want).sum() * COARSE_SAMPLES ** 2 <= 2 * 8
        assert got[FRONTIER].sum() > 0 and got[OCCUPIED].sum() > 0 and got[UNKNOWN].sum() > 0
        np.testing.assert_allclose(got.sum(0), 1.0, atol=1e-6)


def _obs(batch: int, coarse: bool, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    obs = {"ego_map": torch.randint(0, 4, (batch, 128, 128), generator=g).float(),
           "pose_history": torch.randn(batch, 30, 3, generator=g)}
    if coarse:
        obs[COARSE_KEY] = torch.softmax(torch.randn(batch, 4, 32, 32, generator=g), 1)
    return obs


def test_a_policy_with_the_coarse_map_reads_it_and_one_without_is_unchanged():
    kwargs = spatial_policy_kwargs()["features_extractor_kwargs"]
    torch.manual_seed(0)
    plain = SpatialGoalExtractor(flat_observation_space(128, 30), **kwargs)
    torch.manual_seed(0)
    with_coarse = SpatialGoalExtractor(flat_observation_space(128, 30, coarse_map=True), **kwargs)
    assert plain.coarse_tokens is None
    assert len(plain.tokens(_obs(2, False))[0]) == 1 + 144
    assert len(with_coarse.tokens(_obs(2, True))[0]) == 1 + 144 + 64
    # The same seed builds the same weights for everything but the coarse tokens (drawn on a forked generator).
    shared = {k: v for k, v in with_coarse.state_dict().items() if not k.startswith("coarse_tokens.")}
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in shared.items())
    obs = _obs(2, True)
    other = dict(obs, **{COARSE_KEY: obs[COARSE_KEY].flip(-1)})
    out, out_other = with_coarse(obs), with_coarse(other)
    assert not torch.allclose(out[:, : 128 * 128], out_other[:, : 128 * 128])  # the cell logits read it
    out.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in with_coarse.coarse_tokens.parameters())
