"""Shared fixtures: one CPU env per module (each gym.make compiles shaders for ~5 s)."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")
torch.set_num_threads(1)


def devices() -> list:
    """Devices to run batched-op tests on: CPU always, CUDA when present (else a skip with a reason)."""
    return ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                                 reason="CUDA not available on this machine"))]
