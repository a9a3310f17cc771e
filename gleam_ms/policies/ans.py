"""ANS and OccAnt as the GLEAM paper adapted them: a learned global policy over the global map, with
ground-truth poses, whose long-term goals our planner reaches (docs/baselines.md).

- :class:`GlobalGoalCNN` / :class:`GlobalGoalPolicy`: the SB3 network. It reads the (4, G, G) map of
  :func:`gleam_ms.policies.global_map.global_map_observation` and scores every grid cell in place (a categorical
  over ``Discrete(G * G)``, one logit per cell, like the project's spatial ``goal_cell`` head), with a
  critic on pooled features. A categorical over cells can hold several good regions at once; a 2D Gaussian
  (ANS's original output) would average two frontiers into the wall between them.
- :class:`ANSPolicy`: loads a PPO checkpoint trained by ``examples/train_ans.py`` and drives the unwrapped
  env through the same observation builder and goal decoding as the training wrapper
  (:class:`gleam_ms.rl.global_goal_env.GlobalGoalEnv`).
- :class:`OccAntPolicy`: the same on the anticipated map (:class:`gleam_ms.policies.global_goal.AnticipatedMap`),
  with the anticipation weights the checkpoint records.

Checkpoint format: SB3's ``PPO.save`` zip (``PPO.load`` reads it under any file name, so the shipped
files are named ``*.pt`` as the registry expects). The model's ``gleam_global_map`` attribute, saved in
the zip, says which map it was trained on (``{"source": "observed"}`` or ``{"source": "anticipated",
"anticipation": PATH, "anticipation_sha256": ...}``).
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from stable_baselines3.common.policies import ActorCriticCnnPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from gleam_ms import checkpoints
from gleam_ms.core.file_digest import file_sha256
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import EnvIndex, ExplorationPolicy, as_env_index
from gleam_ms.policies.feature_slice import FeatureSlice
from gleam_ms.policies.global_goal import AnticipatedMap, MapSource, global_goal_action, observed_map
from gleam_ms.policies.global_map import CHANNELS, VisitedTrace, global_grid, global_map_observation

__all__ = ["GlobalGoalCNN", "GlobalGoalPolicy", "global_policy_kwargs", "ANSPolicy", "OccAntPolicy"]



class GlobalGoalCNN(BaseFeaturesExtractor):
    """Encoder-decoder CNN: per-cell goal logits at G x G plus pooled features for the critic.

    Three stride-2 convs (G -> G/8) feed a linear layer (the pooled ``features_dim`` features, the whole
    map's context); the context is broadcast back, joined with a skip from full resolution and the G/4
    features upsampled, and a 1 x 1 conv gives one logit per cell, scaled by ``logit_gain`` (the reason is
    in :class:`gleam_ms.rl.spatial_policy.SpatialGoalExtractor`).

    Output: (B, G * G + features_dim).
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 256, channels: int = 32,
                 context_channels: int = 8, logit_gain: float = 10.0):
        c_in, g, g2 = (int(s) for s in observation_space.shape)
        if g != g2 or g % 8:
            raise ValueError(f"GlobalGoalCNN needs a square map with a side divisible by 8, got {g} x {g2}")
        self.grid, self.num_cells, self.pooled_dim = g, g * g, features_dim
        super().__init__(observation_space, g * g + features_dim)
        self.stem = nn.Sequential(nn.Conv2d(c_in, channels, 3, padding=1), nn.ReLU())
        self.down = nn.Sequential(
            nn.Conv2d(channels, channels, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(channels, 2 * channels, 3, stride=2, padding=1), nn.ReLU())
        self.bottom = nn.Sequential(nn.Conv2d(2 * channels, 2 * channels, 3, stride=2, padding=1), nn.ReLU(),
                                    nn.Flatten(), nn.Linear(2 * channels * (g // 8) ** 2, features_dim), nn.ReLU())
        self.context = nn.Linear(features_dim, context_channels)
        self.head = nn.Sequential(nn.Conv2d(channels + 2 * channels + context_channels, channels, 3, padding=1),
                                  nn.ReLU(), nn.Conv2d(channels, 1, 1))
        self.logit_gain = float(logit_gain)
        nn.init.normal_(self.head[-1].weight, std=0.01 / self.logit_gain)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        full = self.stem(observations)                                   # (B, C, G, G)
        quarter = self.down(full)                                        # (B, 2C, G/4, G/4)
        pooled = self.bottom(quarter)                                    # (B, F)
        g = self.grid
        context = self.context(pooled)[:, :, None, None].expand(-1, -1, g, g)
        up = F.interpolate(quarter, size=(g, g), mode="nearest")
        logits = self.logit_gain * self.head(torch.cat([full, up, context], 1))
        return torch.cat([logits.flatten(1), pooled], 1)


class GlobalGoalPolicy(ActorCriticCnnPolicy):
    """Actor-critic whose categorical logits are :class:`GlobalGoalCNN`'s per-cell scores."""

    def __init__(self, observation_space: gym.spaces.Space, action_space: gym.spaces.Space, *args: Any, **kwargs: Any):
        if not isinstance(action_space, gym.spaces.Discrete):
            raise ValueError(f"GlobalGoalPolicy needs a Discrete(G * G) action space, got {action_space}")
        kwargs.setdefault("features_extractor_class", GlobalGoalCNN)
        super().__init__(observation_space, action_space, *args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        extractor: GlobalGoalCNN = self.features_extractor
        if extractor.num_cells != self.action_space.n:
            raise ValueError(f"the grid has {extractor.num_cells} cells but the action space {self.action_space.n}")
        self.action_net = FeatureSlice(0, extractor.num_cells)
        self.value_net = nn.Sequential(FeatureSlice(extractor.num_cells, extractor.features_dim),
                                       nn.Linear(extractor.pooled_dim, 1))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)


def global_policy_kwargs(features_dim: int = 256, channels: int = 32) -> dict[str, Any]:
    """``policy_kwargs`` for ``PPO(GlobalGoalPolicy, env, ...)``: shared extractor, no MLP, maps not /255."""
    return dict(features_extractor_class=GlobalGoalCNN,
                features_extractor_kwargs=dict(features_dim=features_dim, channels=channels),
                share_features_extractor=True, net_arch=[], ortho_init=False, normalize_images=False,
                optimizer_class=torch.optim.Adam, optimizer_kwargs=dict(eps=1e-5))


def _load_ppo(path: str):
    """The PPO model of an ANS / OccAnt checkpoint on the CPU, with one clear error for a missing or unreadable
    file (:func:`gleam_ms.policies.policy_card.load_ppo`)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no global-policy checkpoint at {path!r}; train one with examples/train_ans.py "
                                "(docs/baselines.md)")
    from gleam_ms.policies.policy_card import load_ppo

    # The shipped weights have a policy card: nothing in the file is unpickled.
    return load_ppo(path, "an ANS/OccAnt PPO checkpoint (an SB3 zip written by examples/train_ans.py)")


class ANSPolicy(ExplorationPolicy):
    """The trained global policy: every keyframe a long-term goal on the G x G map, reached by our planner.

    Args:
        model: the loaded SB3 PPO model (observation ``Box(0, 1, (4, G, G))``, action ``Discrete(G * G)``).
        map_source: the map it reads (the agent's own map for ANS).
        deterministic: arg-max goal cell (True) or a sample.
        seed: seed of SB3's sampling when not deterministic.
        name: written into result files.
    """

    name = "ans"
    source = "observed"

    def __init__(self, model: Any, map_source: MapSource = observed_map, deterministic: bool = True,
                 seed: Optional[int] = None, name: Optional[str] = None) -> None:
        super().__init__(seed)
        space = model.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 3 or space.shape[0] != len(CHANNELS):
            raise ValueError(f"expected a global-policy model with observation (4, G, G), got {space}")
        self.model, self.map_source, self.deterministic = model, map_source, deterministic
        self.size = int(space.shape[1])
        self.trace = VisitedTrace()
        if name:
            self.name = name

    @classmethod
    def from_checkpoint(cls, path: str, view: ExplorerView, seed: Optional[int] = None, deterministic: bool = True) -> "ANSPolicy":
        """Load ``path`` (PPO zip from examples/train_ans.py) for the policy's ``view``."""
        model = _load_ppo(path)
        recorded = getattr(model, "gleam_global_map", {"source": "observed"}).get("source")
        if recorded != "observed":
            raise ValueError(f"{path!r} is a global policy trained on the {recorded} map (OccAnt); "
                             "load it with --policy occant:PATH")
        return cls(model, deterministic=deterministic, seed=seed, name=f"ans:{os.path.basename(path)}")

    def _reset(self, view: ExplorerView, env_idx: EnvIndex = None, seed: Optional[int] = None) -> None:
        if seed is not None:
            self.model.set_random_seed(seed)
        idx = None if env_idx is None else as_env_index(env_idx, view.num_envs, view.device)
        self.trace.reset(view, idx)

    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        visited = self.trace.update(view)
        state = self.map_source(view)
        x = global_map_observation(state, view.believed_cells(), visited, self.size)
        cells, _ = self.model.predict(x.cpu().numpy(), deterministic=self.deterministic)
        grid = global_grid(tuple(state.shape[-2:]), self.size)
        return global_goal_action(view, torch.as_tensor(np.asarray(cells), device=state.device).reshape(-1), grid)


class OccAntPolicy(ANSPolicy):
    """ANS fed the anticipated map (OccAnt, Ramakrishnan et al., ECCV 2020), with ground-truth poses."""

    name = "occant"
    source = "anticipated"

    @classmethod
    def from_checkpoint(cls, path: str, view: ExplorerView, seed: Optional[int] = None,
                        deterministic: bool = True) -> "OccAntPolicy":
        """Load ``path`` and the anticipation weights it records (``checkpoints/FILE`` is the shipped file:
        :func:`gleam_ms.checkpoints.resolve_recorded`)."""
        model = _load_ppo(path)
        record = getattr(model, "gleam_global_map", {"source": "observed"})
        if record.get("source") != "anticipated":
            raise ValueError(f"{path!r} was trained on the observed map (ANS), not an anticipated one; "
                             "load it with --policy ans:PATH or train OccAnt with --anticipation")
        weights = checkpoints.resolve_recorded(record["anticipation"])
        if not weights.is_file():
            raise FileNotFoundError(f"{path!r} needs the anticipation weights {str(weights)!r}, which are missing; "
                                    "train them (docs/baselines.md) or retrain OccAnt with --anticipation PATH")
        if record.get("anticipation_sha256") and file_sha256(str(weights)) != record["anticipation_sha256"]:
            warnings.warn(f"{weights} differs from the anticipation weights {path!r} was trained with; "
                          "retrain OccAnt on the new weights", stacklevel=2)
        return cls(model, map_source=AnticipatedMap(str(weights)), deterministic=deterministic, seed=seed,
                   name=f"occant:{os.path.basename(path)}")
