"""Seeded randomness of the procedural generator: one generator per (program, seed), and a float draw."""

from __future__ import annotations

import zlib

import numpy as np


def _rng_for(program: str, seed: int) -> np.random.Generator:
    """The program's crc32 keeps programs' streams apart; the seed goes in as 32-bit words so any int works."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(seed) >> 32,
                                                         zlib.crc32(program.encode())]))


def _u(rng, a, b):
    """U(a, b) as a plain Python float (these values end up in the JSON-able metadata)."""
    return float(rng.uniform(a, b))
