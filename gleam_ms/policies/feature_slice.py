"""A slice of the feature vector as a module: how the spatial policies' heads read their part of it.

SB3 calls ``action_net`` and ``value_net`` on the extractor's latent. The spatial policies (the ego-map
``goal_cell`` head, :class:`gleam_ms.rl.spatial_policy.SpatialGoalPolicy`, and ANS's global-map head,
:class:`gleam_ms.policies.ans.GlobalGoalPolicy`) put one logit per cell first and the pooled features after
them, so each head is a slice of that latent rather than a layer on top of it.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["FeatureSlice"]


class FeatureSlice(nn.Module):
    """``x[:, start:stop]`` as a module (no parameters, so checkpoints hold nothing for it)."""

    def __init__(self, start: int, stop: int):
        super().__init__()
        self.start, self.stop = start, stop

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, self.start:self.stop]

    def extra_repr(self) -> str:
        return f"start={self.start}, stop={self.stop}"
