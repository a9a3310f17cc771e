"""The whole map at a coarse scale, around the agent: what lies beyond the 12.8 m egocentric crop.

The egocentric map (:func:`gleam_ms.ops.egocentric.egocentric_map`, 128 cells of 0.1 m) shows the policy a
12.8 m window. In a large home the frontiers left can all lie outside it, and a policy that sees none of them
ends by stagnation with much of the home unseen. :func:`coarse_map` gives the policy a second, heading-aligned
view of the same map, 32 x 32 cells of 1.6 m (51.2 m a side), as ANS's global policy sees the whole map: each
coarse cell holds the fraction of its area that is unknown, free, occupied and frontier (the egocentric map's
codes, sampled every 0.1 m, the global map's cell, and averaged over 16 x 16 samples: a sparser sampling misses
the one-cell lines of frontier and thin walls).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from gleam_ms.core.constants import NUM_MAP_STATES
from gleam_ms.ops.egocentric import egocentric_map

__all__ = ["COARSE_MAP_SIZE", "COARSE_CELL_SIZE_M", "COARSE_SAMPLES", "coarse_map", "coarse_map_shape"]

COARSE_MAP_SIZE = 32
"""Coarse cells a side."""
COARSE_CELL_SIZE_M = 1.6
"""Edge of a coarse cell, metres (the crop spans 51.2 m)."""
COARSE_SAMPLES = 16
"""Samples a side per coarse cell (every 0.1 m)."""


def coarse_map_shape() -> tuple[int, int, int]:
    """(codes, S, S): the observation's ``extra/coarse_map`` shape for one env."""
    return NUM_MAP_STATES, COARSE_MAP_SIZE, COARSE_MAP_SIZE


def coarse_map(state: torch.Tensor, origin_xy: torch.Tensor, cell_size_m: float, agent_xy: torch.Tensor,
               agent_yaw: torch.Tensor, frontier_variant: str = "yamauchi") -> torch.Tensor:
    """(B, codes, S, S) float32 fractions of each coarse cell per map code, heading-aligned around the agent
    (the egocentric map's layout, at :data:`COARSE_CELL_SIZE_M`); every cell's fractions sum to 1."""
    fine = egocentric_map(state, origin_xy, cell_size_m, agent_xy, agent_yaw, size=COARSE_MAP_SIZE * COARSE_SAMPLES,
                          ego_cell_size_m=COARSE_CELL_SIZE_M / COARSE_SAMPLES, frontier_variant=frontier_variant)
    one_hot = F.one_hot(fine.long(), NUM_MAP_STATES).permute(0, 3, 1, 2).float()
    return F.avg_pool2d(one_hot, COARSE_SAMPLES)
