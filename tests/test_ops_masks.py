"""The bool-mask helpers give exactly the plain ops' results (they only avoid torch's slow bool paths on CPU)."""

from __future__ import annotations

import pytest
import torch
from conftest import devices

from gleam_ms.ops import masks


@pytest.mark.parametrize("device", devices())
def test_mask_helpers_equal_the_plain_ops(device):
    g = torch.Generator().manual_seed(0)
    codes = torch.randint(0, 4, (3, 17, 23), generator=g, dtype=torch.uint8).to(device)
    mask = (torch.rand(3, 17, 23, generator=g) < 0.4).to(device)
    per_env = torch.tensor([True, False, True], device=device)
    for value in range(4):
        assert torch.equal(masks.code_equals(codes, value), codes == value)
        assert torch.equal(masks.code_not_equals(codes, value), codes != value)
        # value below and above the codes: the uint8 differences wrap and wrap back.
        assert torch.equal(masks.set_codes_where(mask, value, codes), torch.where(mask, value, codes))
    broadcast = mask[:1]  # one mask for every env
    assert torch.equal(masks.set_codes_where(broadcast, 3, codes), torch.where(broadcast, 3, codes))
    assert torch.equal(masks.and_per_env(mask, per_env), mask & per_env[:, None, None])
    assert torch.equal(masks.as_float(mask), mask.to(torch.float32))
    assert masks.any_true(mask) and not masks.any_true(torch.zeros(5, dtype=torch.bool, device=device))
    assert not masks.any_true(torch.zeros(0, dtype=torch.bool, device=device))
    assert torch.equal(masks.flat_nonzero(mask).cpu(), torch.nonzero(mask.reshape(-1))[:, 0].cpu())
    strided = mask[:, 3:, ::2]
    assert torch.equal(masks.flat_nonzero(strided).cpu(), torch.nonzero(strided.reshape(-1))[:, 0].cpu())


def test_mask_helpers_refuse_other_dtypes():
    """A byte view of a wider dtype would silently change the shape: other dtypes are refused in one line."""
    with pytest.raises(ValueError, match="uint8"):
        masks.code_equals(torch.zeros(2, 3, dtype=torch.long), 1)
    with pytest.raises(ValueError, match="bool"):
        masks.as_float(torch.zeros(2, 3))
