"""k-fold splits grouped by berry: no berry in both train and test, deterministic, written down."""

import json

import numpy as np
import pytest

from straw3d.dataset.splits import (fold_berries, fold_members, load_splits, make_image_splits, make_splits,
                                    splits_hash, validation_splits, write_splits)
from straw3d.errors import InputError

BERRIES = [f"b{i:02d}" for i in range(23)]


def test_folds_partition_berries_and_train_test_disjoint():
    s = make_splits(BERRIES, k=10, seed=4)
    flat = [b for f in s["folds"] for b in f]
    assert sorted(flat) == sorted(BERRIES)
    assert {len(f) for f in s["folds"]} <= {2, 3}
    for k in range(10):
        train, test = fold_berries(s, k)
        assert not set(train) & set(test)
        assert sorted(train + test) == sorted(BERRIES)


def test_deterministic_in_seed_and_independent_of_input_order():
    a = make_splits(BERRIES, k=5, seed=9)
    assert make_splits(list(reversed(BERRIES)), k=5, seed=9) == a
    assert make_splits(BERRIES, k=5, seed=10)["folds"] != a["folds"]
    assert a["seed"] == 9 and a["grouped_by"] == "berry"
    assert make_splits(BERRIES, k=np.int64(5), seed=np.int64(9)) == a  # numpy integers are integers


def test_split_settings_are_checked_as_splits_options_declares_them():
    """k, seed and by are SplitOptions' (the `straw3d splits` flags' declarations), refused by flag."""
    with pytest.raises(InputError, match=r"--folds: 1 is out of range \[2, "):
        make_splits(BERRIES, k=1)
    with pytest.raises(InputError, match="--seed: -1 is out of range"):
        make_image_splits(KEYS, k=2, seed=-1)
    with pytest.raises(InputError, match="--folds: expected an integer"):
        make_splits(BERRIES, k=2.5)


def test_too_few_berries_and_bad_fold_are_input_errors():
    with pytest.raises(InputError, match="cannot fill 10 folds"):
        make_splits(BERRIES[:4], k=10)
    with pytest.raises(InputError, match="fold 5 is out of range"):
        fold_berries(make_splits(BERRIES, k=5), 5)


def test_written_with_seed_and_checked_on_load(train_dataset, tmp_path):
    s = load_splits(train_dataset)
    assert s["k"] == 3 and "seed" in s
    manifest = json.loads((train_dataset / "manifest.json").read_text())
    ids = sorted({k.rsplit("__", 1)[0] for k in manifest["samples"]})
    assert sorted(b for f in s["folds"] for b in f) == ids
    # Rewriting with other folds is refused: runs refer to the file.
    with pytest.raises(InputError, match="exists with other folds"):
        write_splits(train_dataset, k=2, seed=s["seed"])
    bad = tmp_path / "splits.json"
    bad.write_text(json.dumps({"k": 2, "seed": 0, "folds": [["a", "b"], ["b"]]}))
    with pytest.raises(InputError, match="berry 'b' is in folds 0 and 1"):
        load_splits(tmp_path)


KEYS = [f"b{i:02d}__{v:03d}" for i in range(5) for v in range(12)]


def test_image_splits_deal_views_regardless_of_berry():
    """Every view in exactly one fold; a test berry's other views are in training. Mutant
    rejected: dealing berries (grouped) under by="image" (no berry in both)."""
    s = make_image_splits(KEYS, k=6, seed=3)
    assert s["grouped_by"] == "image" and sorted(k for f in s["folds"] for k in f) == sorted(KEYS)
    assert {len(f) for f in s["folds"]} == {10}
    m = fold_members(s, 2)
    assert not set(m["train_keys"]) & set(m["test_keys"]) and len(m["train_keys"]) == 50
    assert set(m["test_berries"]) <= set(m["train_berries"])  # views of one berry on both sides
    assert make_image_splits(list(reversed(KEYS)), k=6, seed=3) == s


def test_validation_splits_use_only_the_fold_s_training_berries():
    """Mutant rejected: validation folds drawn from all berries (the fold's test berries leak in)."""
    outer = make_splits(BERRIES, k=5, seed=1)
    train, test = fold_berries(outer, 2)
    val = validation_splits(outer, 2, k=4, seed=0)
    assert sorted(b for f in val["folds"] for b in f) == sorted(train)
    assert not set(test) & {b for f in val["folds"] for b in f}
    assert val["validation_of"]["fold"] == 2 and val["validation_of"]["splits_sha256"] == splits_hash(outer)
    with pytest.raises(InputError, match="grouped by berry"):
        validation_splits(make_image_splits(KEYS, k=3), 0)


def test_training_and_evaluating_on_an_image_split(train_dataset, tmp_path):
    """A run on a split by image trains on its training views only and is evaluated on its test
    views; the report names the protocol."""
    import torch

    from straw3d import atomic
    from straw3d.dataset.splits import dataset_keys
    from straw3d.train.evaluate import evaluate
    from straw3d.train.trainer import train

    splits = make_image_splits(dataset_keys(train_dataset), k=3, seed=0)
    atomic.write_json(tmp_path / "image_splits.json", splits)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run = train("keypoints", train_dataset, 0, tmp_path / "kp", "cpu-small", seed=0, progress=False,
                    splits_file=tmp_path / "image_splits.json",
                    overrides={"n_stacks": 1, "channels": 8, "depth": 1, "input_size": 32, "heatmap_size": 8,
                               "sigma": 0.25, "epochs": 1})
    finally:
        torch.set_num_threads(before)
    rec = json.loads((run / "run.json").read_text())
    assert rec["fold"]["grouped_by"] == "image" and rec["fold"]["test_keys"] == splits["folds"][0]
    res = evaluate(train_dataset, [run], tmp_path / "report", timing_repeats=1, progress=False)
    assert sorted(r["key"] for r in res["samples"]) == splits["folds"][0]
    assert res["split"]["grouped_by"] == "image"
    assert "split by image" in (tmp_path / "report" / "report.md").read_text()
