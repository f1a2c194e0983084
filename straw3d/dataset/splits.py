"""k-fold cross-validation splits grouped by berry (issue 3, "splits grouped by berry").

The paper evaluates with 10-fold cross-validation (90 % train, 10 % test) over *images*, so views
of one berry land in both train and test and its numbers are optimistic. Straw3D splits by
*berry*: every view of a berry is in the same fold, and no berry is ever in both the training and
the test set of a fold. The split is seeded and written to ``DATASET/splits.json`` with its seed,
so a run records exactly which berries it was tested on.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from straw3d import atomic
from straw3d.errors import InputError

SPLITS_VERSION = 1
DEFAULT_FOLDS = 10


def make_splits(berry_ids, k: int = DEFAULT_FOLDS, seed: int = 0) -> dict:
    """Assign berries to ``k`` folds of (nearly) equal size, in a seeded random order.

    Returns ``{"version", "k", "seed", "grouped_by": "berry", "folds": [[berry ids], ...]}``;
    fold ``i``'s test set is ``folds[i]`` and its training set every other fold's berries.
    Deterministic in (the *set* of berry ids, k, seed): ids are sorted before shuffling.
    """
    ids = sorted(set(str(b) for b in berry_ids))
    if k < 2:
        raise InputError(None, f"need at least 2 folds, got {k}", field="k")
    if len(ids) < k:
        raise InputError(None, f"{len(ids)} berries cannot fill {k} folds grouped by berry "
                               f"(use --folds {max(2, len(ids))} or fewer)", field="k")
    order = np.random.default_rng(int(seed)).permutation(len(ids))
    folds = [[] for _ in range(k)]
    for rank, idx in enumerate(order):
        folds[rank % k].append(ids[idx])
    return {"version": SPLITS_VERSION, "k": int(k), "seed": int(seed), "grouped_by": "berry",
            "folds": [sorted(f) for f in folds]}


def fold_berries(splits: dict, fold: int) -> tuple[list[str], list[str]]:
    """(train berry ids, test berry ids) of fold ``fold``."""
    k = int(splits["k"])
    if not 0 <= int(fold) < k:
        raise InputError(None, f"fold {fold} is out of range [0, {k - 1}]", field="fold")
    test = list(splits["folds"][fold])
    train = sorted(b for i, f in enumerate(splits["folds"]) if i != fold for b in f)
    return train, test


def splits_hash(splits: dict) -> str:
    return hashlib.sha256(json.dumps(splits, sort_keys=True).encode()).hexdigest()


def dataset_berries(dataset_dir) -> list[str]:
    """Berry ids of a dataset, from its manifest's ``berries``."""
    from straw3d.dataset.manifest import load_manifest

    return sorted(b["id"] for b in load_manifest(dataset_dir)["berries"])


def write_splits(dataset_dir, k: int = DEFAULT_FOLDS, seed: int = 0, overwrite: bool = False) -> dict:
    """Make the grouped splits of a dataset's berries and write ``DATASET/splits.json``.

    An existing file with different content is kept unless ``overwrite``: runs refer to it.
    """
    path = Path(dataset_dir) / "splits.json"
    splits = make_splits(dataset_berries(dataset_dir), k=k, seed=seed)
    if path.exists() and not overwrite:
        old = load_splits(dataset_dir)
        if old["folds"] != splits["folds"]:
            raise InputError(path, f"exists with other folds (k={old['k']}, seed={old['seed']}); "
                                   "pass --overwrite to replace it (runs trained on it keep their copy)")
        return old
    atomic.write_json(path, splits)
    return splits


def load_splits(dataset_dir) -> dict:
    """Read and check ``DATASET/splits.json`` (no berry in two folds)."""
    path = Path(dataset_dir) / "splits.json"
    if not path.exists():
        raise InputError(path, "no splits: run `straw3d splits DATASET --folds K --seed S` first")
    try:
        splits = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(path, f"not valid JSON: {e}") from None
    for field in ("k", "seed", "folds"):
        if field not in splits:
            raise InputError(path, "missing", field=field)
    if len(splits["folds"]) != int(splits["k"]):
        raise InputError(path, f"{len(splits['folds'])} folds listed but k = {splits['k']}", field="folds")
    seen: dict[str, int] = {}
    for i, fold in enumerate(splits["folds"]):
        for b in fold:
            if b in seen:
                raise InputError(path, f"berry '{b}' is in folds {seen[b]} and {i}", field="folds")
            seen[b] = i
    return splits
