"""A 2D grid shifted by whole cells, without wrap-around: the neighbour tests of the ground truth and the floor
plans (``np.roll`` would carry a border row over to the other side)."""

from __future__ import annotations

import numpy as np

__all__ = ["shift_grid"]


def shift_grid(m: np.ndarray, dx: int, dy: int, fill=False) -> np.ndarray:
    """``out[i, j] = m[i - dx, j - dy]``, ``fill`` where that lies outside ``m``."""
    out = np.full_like(m, fill)
    nx, ny = m.shape
    out[max(dx, 0) : nx + min(dx, 0), max(dy, 0) : ny + min(dy, 0)] = m[max(-dx, 0) : nx + min(-dx, 0),
                                                                        max(-dy, 0) : ny + min(-dy, 0)]
    return out
