"""k-fold splits grouped by berry: no berry in both train and test, deterministic, written down."""

import json

import pytest

from straw3d.dataset.splits import fold_berries, load_splits, make_splits, write_splits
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
