"""Boolean masks of whole maps and image batches, made without torch's slow bool paths on CPU.

On this package's CPU builds of torch, an elementwise op that writes or reads ``bool`` next to another dtype runs a
scalar (non-vectorised) loop: a comparison written to bool, ``bool.to(float)``, ``bool.any()``, a bool mask
broadcast against another shape, ``torch.where`` and ``torch.nonzero`` all cost 10-100x a same-dtype op. On a
600 x 600 map that is 0.2-1.7 ms per op (docs/performance.md, "Bool masks"). Ops between bool tensors of one shape
(``&``, ``|``, ``~``) are fast, and so is every op between two tensors of one numeric dtype. The helpers below
keep the dtypes equal and reinterpret 0/1 bytes as bool (``uint8`` and ``bool`` share their storage layout), so
their results are exactly those of the plain ops, on any device.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["and_per_env", "any_true", "as_float", "code_equals", "code_not_equals", "flat_nonzero", "set_codes_where"]


def _uint8_codes(codes: torch.Tensor) -> torch.Tensor:
    if codes.dtype != torch.uint8:
        raise ValueError(f"map codes must be a uint8 tensor, got {codes.dtype}")
    return codes


def _bool_mask(mask: torch.Tensor) -> torch.Tensor:
    if mask.dtype != torch.bool:
        raise ValueError(f"mask must be a bool tensor, got {mask.dtype}")
    return mask


def code_equals(codes: torch.Tensor, value: int) -> torch.Tensor:
    """``codes == value`` (bool) for a uint8 map of codes: compared into uint8, then viewed as bool."""
    return torch.eq(_uint8_codes(codes), value, out=torch.empty_like(codes)).view(torch.bool)


def code_not_equals(codes: torch.Tensor, value: int) -> torch.Tensor:
    """``codes != value`` (bool) for a uint8 map of codes."""
    return torch.ne(_uint8_codes(codes), value, out=torch.empty_like(codes)).view(torch.bool)


def set_codes_where(mask: torch.Tensor, value: int, codes: torch.Tensor) -> torch.Tensor:
    """``torch.where(mask, value, codes)`` for uint8 ``codes`` and a bool ``mask`` that broadcasts to them.

    ``codes + mask * (value - codes)`` in uint8: the differences wrap modulo 256 and wrap back, so every code is
    exact.
    """
    return _uint8_codes(codes) + _bool_mask(mask).view(torch.uint8) * (value - codes)


def and_per_env(mask: torch.Tensor, env_mask: torch.Tensor) -> torch.Tensor:
    """``mask & env_mask[:, None, ...]`` for a bool ``mask`` (B, ...) and a bool ``env_mask`` (B,), in uint8."""
    per_env = _bool_mask(env_mask).view(torch.uint8).view(-1, *(1,) * (mask.dim() - 1))
    return (_bool_mask(mask).view(torch.uint8) & per_env).view(torch.bool)


def as_float(mask: torch.Tensor) -> torch.Tensor:
    """``mask.to(torch.float32)`` of a bool mask, through its uint8 view."""
    return _bool_mask(mask).view(torch.uint8).to(torch.float32)


def any_true(mask: torch.Tensor) -> bool:
    """``bool(mask.any())`` of a bool mask, through its uint8 view (a host sync on accelerators, as ``any`` is)."""
    return bool(_bool_mask(mask).view(torch.uint8).any())


def flat_nonzero(mask: torch.Tensor) -> torch.Tensor:
    """(n,) long indices of the True elements of the bool ``mask`` in its flat (row-major) order, ascending:
    ``torch.nonzero(mask.view(-1))[:, 0]``.

    On CPU NumPy's ``flatnonzero`` of the same memory (about 3x faster on a 4 x 256^2 image batch, 10x on a
    600 x 600 map), elsewhere ``torch.nonzero``.
    """
    if _bool_mask(mask).device.type == "cpu":
        return torch.from_numpy(np.flatnonzero(mask.numpy()))
    return torch.nonzero(mask.reshape(-1))[:, 0]
