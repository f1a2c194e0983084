"""Seeds derived from names, so that a berry's views do not depend on which berries came before.

``derive_seed(dataset_seed, "render", berry_id, view_index)`` is stable across runs, machines and
Python versions (sha256, not ``hash()``), and every sample records the seed it was drawn from.
"""

from __future__ import annotations

import hashlib

import numpy as np

# What a recorded seed may be (every config and option that takes one declares this range).
SEED_RANGE = (0, 2**63 - 1)


def derive_seed(base: int, *keys) -> int:
    h = hashlib.sha256(str(int(base)).encode())
    for k in keys:
        h.update(b"\x00" + str(k).encode())
    return int.from_bytes(h.digest()[:4], "little") & 0x7FFFFFFF


def rng(base: int, *keys) -> np.random.Generator:
    return np.random.default_rng(derive_seed(base, *keys))
