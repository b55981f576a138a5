"""Random draws derived from a seed and what they are for, never from a shared stream.

A resumed mission must decide exactly as an uninterrupted one, so every draw is keyed by its
purpose (``rng_for(seed, "oracle", "waypoint", 3)``) and a restart reproduces it.
"""

from __future__ import annotations

import hashlib

import numpy as np


def rng_for(seed: int, *purpose: str | int | float) -> np.random.Generator:
    """A generator determined by ``seed`` and the ``purpose`` keys alone."""
    h = hashlib.sha256(repr((int(seed), *purpose)).encode()).digest()
    words = [int.from_bytes(h[i : i + 4], "little") for i in range(0, 32, 4)]
    return np.random.default_rng(np.random.SeedSequence(words))
