"""One Straw3D sample in memory, and its key (docs/dataset_format.md, "Samples")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FORMAT_VERSION = 1


def sample_key(berry_id: str, view_index: int) -> str:
    return f"{berry_id}__{int(view_index):03d}"


def parse_key(key: str) -> tuple[str, int]:
    berry_id, view = key.rsplit("__", 1)
    return berry_id, int(view)


@dataclass
class Sample:
    """rgb (H, W, 3) uint8, mask (H, W) uint8 with 255 = fruit, meta = the json annotation."""

    key: str
    rgb: np.ndarray
    mask: np.ndarray
    meta: dict
    depth: np.ndarray | None = None
