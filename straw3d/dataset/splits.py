"""k-fold cross-validation splits, grouped by berry (the default) or by image.

The paper reports "10-fold cross-validation, 90 % / 10 %" (as quoted in issue 11) and does not
say whether the views of one berry were kept in one fold. Straw3D splits by *berry* by default:
every view of a berry is in the same fold, so no berry is ever in both the training and the test
set of a fold. ``by="image"`` splits the views themselves (a berry's views spread over all folds),
so the two protocols can be measured on the same data (BENCHMARKS.md). The split is
seeded and written to ``DATASET/splits.json`` with its seed, so a run records exactly what it was
tested on. :func:`validation_splits` splits one fold's *training* berries again, so that choices
(pooling, augmentation, ...) are made without looking at that fold's test berries.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from straw3d import atomic
from straw3d.config_file import check_value, choice, default_of, rng
from straw3d.dataset.sample import parse_key
from straw3d.errors import InputError
from straw3d.seeds import SEED_RANGE

SPLITS_VERSION = 1
GROUPINGS = ("berry", "image")


@dataclass(frozen=True)
class SplitOptions:
    """``straw3d splits``' settings (its flags are built from these fields), checked by every
    function here that takes them."""

    folds: int = rng(2, 100000, 10, integer=True, help="number of folds (k)")
    seed: int = rng(*SEED_RANGE, 0, integer=True, help="seed of the berries' (or views') order (recorded)")
    by: str = choice(GROUPINGS, "berry", help=(
        "berry: no berry in both train and test; image: views split regardless of berry"))


DEFAULT_FOLDS = default_of(SplitOptions, "folds")


def _check(k, seed, by: str = "berry") -> None:
    """``k``, ``seed`` and ``by`` against SplitOptions' declarations (numpy integers count as integers)."""
    for name, value, flag in (("folds", k, "--folds"), ("seed", seed, "--seed"), ("by", by, "--by")):
        check_value(SplitOptions, name, int(value) if isinstance(value, np.integer) else value, field=flag)


def make_splits(berry_ids, k: int = DEFAULT_FOLDS, seed: int = 0) -> dict:
    """Assign berries to ``k`` folds of (nearly) equal size, in a seeded random order.

    Returns ``{"version", "k", "seed", "grouped_by": "berry", "folds": [[berry ids], ...]}``;
    fold ``i``'s test set is ``folds[i]`` and its training set every other fold's berries.
    Deterministic in (the *set* of berry ids, k, seed): ids are sorted before shuffling.
    """
    ids = sorted(set(str(b) for b in berry_ids))
    _check(k, seed)
    if len(ids) < k:
        raise InputError(None, f"{len(ids)} berries cannot fill {k} folds grouped by berry "
                               f"(`straw3d splits DATASET --folds {max(2, len(ids))}` or fewer)")
    return {"version": SPLITS_VERSION, "k": int(k), "seed": int(seed), "grouped_by": "berry",
            "folds": _deal(ids, k, seed)}


def _deal(items: list[str], k: int, seed: int) -> list[list[str]]:
    """Sorted ``items`` in a seeded random order, dealt round-robin into ``k`` sorted folds."""
    order = np.random.default_rng(int(seed)).permutation(len(items))
    folds: list[list[str]] = [[] for _ in range(k)]
    for rank, idx in enumerate(order):
        folds[rank % k].append(items[idx])
    return [sorted(f) for f in folds]


def make_image_splits(sample_keys, k: int = DEFAULT_FOLDS, seed: int = 0) -> dict:
    """``k`` folds of *views* (sample keys), ignoring which berry a view shows.

    The other protocol: a berry's views land in several folds, so a test berry has been seen in
    training from other angles. Same layout as :func:`make_splits` with ``"grouped_by": "image"``.
    """
    keys = sorted(set(str(s) for s in sample_keys))
    _check(k, seed)
    if len(keys) < k:
        raise InputError(None, f"{len(keys)} views cannot fill {k} folds")
    return {"version": SPLITS_VERSION, "k": int(k), "seed": int(seed), "grouped_by": "image",
            "folds": _deal(keys, k, seed)}


def fold_members(splits: dict, fold: int) -> dict:
    """What fold ``fold`` trains and tests on: ``train_berries``, ``test_berries`` and, for a split
    by image, ``train_keys`` and ``test_keys`` (the views; a berry can then be in both lists)."""
    k = int(splits["k"])
    if not 0 <= int(fold) < k:
        raise InputError(None, f"fold {fold} is out of range [0, {k - 1}] (splits.json has k = {k})",
                         field="--fold")
    test = sorted(splits["folds"][fold])
    train = sorted(m for i, f in enumerate(splits["folds"]) if i != fold for m in f)
    if splits.get("grouped_by", "berry") == "berry":
        return {"train_berries": train, "test_berries": test}
    berries = lambda keys: sorted({parse_key(key)[0] for key in keys})  # noqa: E731
    return {"train_berries": berries(train), "test_berries": berries(test), "train_keys": train, "test_keys": test}


def fold_berries(splits: dict, fold: int) -> tuple[list[str], list[str]]:
    """(train berry ids, test berry ids) of fold ``fold``."""
    m = fold_members(splits, fold)
    return m["train_berries"], m["test_berries"]


def validation_splits(splits: dict, fold: int, k: int = 5, seed: int = 0) -> dict:
    """Splits of fold ``fold``'s *training* berries alone (``k`` folds grouped by berry), for
    choosing settings: train on ``k - 1`` of them, score on the held-out ones, and the test berries
    of ``fold`` are never looked at. Records which fold and splits it came from."""
    if splits.get("grouped_by", "berry") != "berry":
        raise InputError(None, "validation splits are made from a split grouped by berry")
    train, _ = fold_berries(splits, fold)
    val = make_splits(train, k=k, seed=seed)
    val["validation_of"] = {"fold": int(fold), "k": int(splits["k"]), "seed": int(splits["seed"]),
                            "splits_sha256": splits_hash(splits)}
    return val


def splits_hash(splits: dict) -> str:
    return hashlib.sha256(json.dumps(splits, sort_keys=True).encode()).hexdigest()


def dataset_berries(dataset_dir) -> list[str]:
    """Berry ids of a dataset, from its manifest's ``berries``."""
    from straw3d.dataset.manifest import load_manifest

    return sorted(b["id"] for b in load_manifest(dataset_dir)["berries"])


def dataset_keys(dataset_dir) -> list[str]:
    """Sample keys of a dataset, from its manifest's ``samples``."""
    from straw3d.dataset.manifest import load_manifest

    return sorted(load_manifest(dataset_dir)["samples"])


def write_splits(dataset_dir, k: int = DEFAULT_FOLDS, seed: int = 0, overwrite: bool = False,
                 by: str = "berry") -> dict:
    """Make the splits of a dataset (grouped ``by`` berry or image) and write ``DATASET/splits.json``.

    An existing file with different content is kept unless ``overwrite``: runs refer to it.
    """
    path = Path(dataset_dir) / "splits.json"
    _check(k, seed, by)
    if by == "berry":
        splits = make_splits(dataset_berries(dataset_dir), k=k, seed=seed)
    else:
        splits = make_image_splits(dataset_keys(dataset_dir), k=k, seed=seed)
    if path.exists() and not overwrite:
        old = load_splits(dataset_dir)
        if old["folds"] != splits["folds"] or old.get("grouped_by", "berry") != by:
            raise InputError(path, f"exists with other folds (k={old['k']}, seed={old['seed']}, "
                                   f"by {old.get('grouped_by', 'berry')}); "
                                   "pass --overwrite to replace it (runs trained on it keep their copy)")
        return old
    atomic.write_json(path, splits)
    return splits


def load_splits(dataset_dir, path=None) -> dict:
    """Read and check ``DATASET/splits.json`` or ``path`` (no berry, or view, in two folds)."""
    path = Path(path) if path is not None else Path(dataset_dir) / "splits.json"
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
                what = "view" if splits.get("grouped_by", "berry") == "image" else "berry"
                raise InputError(path, f"{what} '{b}' is in folds {seen[b]} and {i}", field="folds")
            seen[b] = i
    return splits
