"""Random baseline: actions drawn from a Gaussian in the action space, clipped to it (paper, Sec. 5)."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import torch

from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import ExplorationPolicy

__all__ = ["RandomPolicy"]


class RandomPolicy(ExplorationPolicy):
    """Samples each action dimension from N(0, ``std``^2) and clips it to [-1, 1].

    ``goal_se2``: the three normalised dimensions (forward, left, turn). ``goal_cell``: the same
    normalised (forward, left) draw mapped onto the ego-map cells (the agent sits in the centre cell).
    The default ``std = 0.5`` keeps about 95 % of the draws inside the space before clipping.
    """

    name = "random"

    def __init__(self, std: float = 0.5, seed: Optional[int] = None) -> None:
        super().__init__(seed)
        if not std > 0:
            raise ValueError(f"std must be > 0, got {std}")
        self.std = float(std)

    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        b = view.num_envs
        draw = np.clip(self.rng.normal(0.0, self.std, size=(b, 3)), -1.0, 1.0).astype(np.float32)
        if view.control_mode == "goal_se2":
            return torch.as_tensor(draw, device=view.device)
        size, half = view.cfg.ego_map_size, view.cfg.ego_map_size // 2
        cells = np.clip(np.round(draw[:, :2] * half).astype(np.int64) + half, 0, size - 1)
        return torch.as_tensor(cells[:, 0] * size + cells[:, 1], device=view.device)
