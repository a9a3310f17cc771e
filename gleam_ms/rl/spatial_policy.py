"""A spatial action head for the ``goal_cell`` control mode: one logit per egocentric map cell.

The paper's policy outputs a continuous long-term goal (``goal_se2``) from a pooled feature vector, so
it has to learn, through a Gaussian mean, *where* on its own map the useful cells lie. With the discrete
``goal_cell`` action (a cell of the 128 x 128 egocentric map, the same grid the policy observes) the
policy can instead score every cell in place, "spatial action maps" style: the score of a cell is

    logit(r, c) = local(r, c) + global(r, c)

- ``local``: a small fully-convolutional net on the map embedding, shared over all positions, so one
  sample teaches every position at once what a good goal looks like (free, next to unknown space, away
  from walls): three 3 x 3 convs at half resolution (0.2 m; receptive field 2.2 m), upsampled, plus a
  1 x 1 conv at full resolution so that the cells of one 2 x 2 block still differ by their own state
  (a goal on an unknown cell is rejected by the task);
- ``global``: the LocoTransformer's map-token outputs (12 x 12, after attention over the whole map and
  the pose history) projected to a few channels and upsampled, which says *which* region to go to.

The critic reads the LocoTransformer's pooled features as in :class:`LocoTransformerExtractor`.

With the task's ``observe_goal_mask``, the observation carries ``goal_mask`` (the safe goals the planner reaches)
and the head sets every other cell's logit to :data:`MASKED_LOGIT`: the mask is part of the policy, in training
rollouts, in PPO's update (the masked log-probabilities) and in evaluation alike.

SB3 plumbing: :class:`SpatialGoalExtractor` returns ``[cell logits | pooled features]`` as one flat
feature vector; :class:`SpatialGoalPolicy` (a ``MultiInputActorCriticPolicy``) takes the first
``H * W`` entries as the categorical logits and puts its value head on the rest. Nothing else in
SB3's PPO changes, so ``PPO.load`` / ``predict`` / the evaluation's :class:`SB3Policy` work as usual
(deterministic actions are the arg-max cell).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from torch import nn
from torch.nn import functional as F

from stable_baselines3.common.policies import MultiInputActorCriticPolicy

from gleam_ms.policies.feature_slice import FeatureSlice
from gleam_ms.policies.flat_observation import MASK_KEY
from gleam_ms.rl.encoders import LocoTransformerExtractor, extractor_policy_kwargs

__all__ = ["MASKED_LOGIT", "SpatialGoalExtractor", "SpatialGoalPolicy", "spatial_policy_kwargs"]

MASKED_LOGIT = -1e9
"""The logit of a cell outside the goal mask: finite (the entropy stays a number), far below any real logit."""


class SpatialGoalExtractor(LocoTransformerExtractor):
    """LocoTransformer features plus one goal logit per ego-map cell.

    Args (beyond :class:`LocoTransformerExtractor`'s):
        local_channels: width of the full-resolution local scorer.
        global_channels: channels of the upsampled token context fed to the scorer.
        logit_gain: fixed factor on the cell logits, so that the head learns faster than the rest of the
            network under one learning rate (Adam moves each weight by about the learning rate whatever the
            gradient's size; SB3 keeps one learning rate for every parameter group). Why 10: docs/training.md.

    Output: (B, H * W + features_dim): the cell logits (row-major, the ``goal_cell`` action's index
    order) followed by the pooled features for the critic. ``features_dim`` keeps its meaning (the
    pooled part); the flat size SB3 sees is ``self.features_dim`` = ``H * W + features_dim``.
    """

    def __init__(self, observation_space: gym.spaces.Dict, features_dim: int = 256, map_input: str = "semantic",
                 map_embed_dim: int = 8, token_dim: int = 64, num_layers: int = 2, num_heads: int = 4,
                 ff_dim: int = 256, pooling: str = "mean", pose_hidden_dim: int = 256, head_hidden_dim: int = 512,
                 local_channels: int = 16, global_channels: int = 4, logit_gain: float = 10.0):
        super().__init__(observation_space, features_dim, map_input, map_embed_dim, token_dim, num_layers, num_heads,
                         ff_dim, pooling, pose_hidden_dim, head_hidden_dim)
        self.map_shape = tuple(int(s) for s in observation_space["ego_map"].shape)
        self.num_cells = self.map_shape[0] * self.map_shape[1]
        self.pooled_dim = features_dim
        self._features_dim = self.num_cells + features_dim
        c_in = self.map_encoding.out_channels
        # Half resolution (stride 2) keeps the scorer cheap on CPUs; receptive field 22 x 22 cells.
        self.local_scorer = nn.Sequential(
            nn.Conv2d(c_in, local_channels, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(local_channels, local_channels, 3, padding=2, dilation=2), nn.ReLU(),
            nn.Conv2d(local_channels, local_channels, 3, padding=2, dilation=2), nn.ReLU(),
        )
        self.cell_state_logit = nn.Conv2d(c_in, 1, 1)
        self.token_context = nn.Linear(token_dim, global_channels)
        self.cell_logit = nn.Conv2d(local_channels + global_channels, 1, 1)
        self.logit_gain = float(logit_gain)
        # Start near a uniform distribution over the cells (small logits), as SB3 does for its heads.
        for layer in (self.cell_logit, self.cell_state_logit):
            nn.init.normal_(layer.weight, std=0.01 / self.logit_gain)
            nn.init.zeros_(layer.bias)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        image = self.map_encoding(observations["ego_map"])               # (B, C, H, W)
        grid = self.tokenizer(image)                                     # (B, D, h, w)
        out = self.transformer(self.tokens_from_grid(grid, observations))  # (B, 1 + h*w [+ coarse], D)
        pooled = self.pooled_features(out)
        h, w = self.grid_shape
        map_tokens = out[:, 1 : 1 + h * w]
        context = self.token_context(map_tokens).transpose(1, 2).reshape(out.shape[0], -1, h, w)
        local = self.local_scorer(image)                                 # (B, c, H/2, W/2)
        context = F.interpolate(context, size=local.shape[-2:], mode="bilinear", align_corners=False)
        coarse = self.cell_logit(torch.cat([local, context], 1))          # (B, 1, H/2, W/2)
        logits = F.interpolate(coarse, size=self.map_shape, mode="nearest") + self.cell_state_logit(image)
        logits = (self.logit_gain * logits).flatten(1)
        if MASK_KEY in observations:  # the mask is part of the policy: masked cells are never chosen or sampled
            logits = logits.masked_fill(observations[MASK_KEY].flatten(1) < 0.5, MASKED_LOGIT)
        return torch.cat([logits, pooled], 1)


class SpatialGoalPolicy(MultiInputActorCriticPolicy):
    """Actor-critic whose categorical logits are the extractor's per-cell scores (``goal_cell`` actions)."""

    def __init__(self, observation_space: gym.spaces.Space, action_space: gym.spaces.Space, *args: Any, **kwargs: Any):
        if not isinstance(action_space, gym.spaces.Discrete):
            raise ValueError(f"SpatialGoalPolicy needs the goal_cell control mode (a Discrete action space), got "
                             f"{action_space}; make the env with control_mode='goal_cell'")
        kwargs.setdefault("features_extractor_class", SpatialGoalExtractor)
        if not issubclass(kwargs["features_extractor_class"], SpatialGoalExtractor):
            raise ValueError("SpatialGoalPolicy needs a SpatialGoalExtractor features extractor")
        super().__init__(observation_space, action_space, *args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        extractor: SpatialGoalExtractor = self.features_extractor  # shared by actor and critic
        if extractor.num_cells != self.action_space.n:
            raise ValueError(f"the ego map has {extractor.num_cells} cells but the action space has "
                             f"{self.action_space.n} actions; they must match (goal_cell indexes ego cells)")
        # Replace SB3's linear heads: the logits are already computed; the critic reads the pooled part.
        self.action_net = FeatureSlice(0, extractor.num_cells)
        self.value_net = nn.Sequential(FeatureSlice(extractor.num_cells, extractor.features_dim),
                                       nn.Linear(extractor.pooled_dim, 1))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)


def spatial_policy_kwargs(map_input: str = "semantic", features_dim: int = 256,
                          extractor_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """``policy_kwargs`` for ``PPO(SpatialGoalPolicy, env, policy_kwargs=...)`` (same conventions as
    :func:`gleam_ms.rl.encoders.make_policy_kwargs`: shared extractor, no MLP, no orthogonal init)."""
    return extractor_policy_kwargs(SpatialGoalExtractor, "spatial-head", map_input, features_dim,
                                   extractor_kwargs=extractor_kwargs)
