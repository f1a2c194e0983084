"""straw3d.train.synthetic_to_real.bootstrap_median: the intervals synthetic_to_real.py prints.

Mutants each check was seen to fail on (applied one at a time, then reverted):
* the draws' values resampled one by one instead of by row (a crop's errors under several seeds
  drawn independently): a table whose seeds agree no longer gives the one-column interval;
* the generator unseeded (``default_rng()``): two calls differ;
* ``None`` (an absent key point) read as 0: the median moves.
"""

from __future__ import annotations

import numpy as np
import pytest

from straw3d.train.synthetic_to_real import bootstrap_median


def test_seeded_and_bracketing():
    v = np.random.default_rng(1).gamma(2.0, 10.0, size=30)
    a, b = bootstrap_median(v, n_boot=500, seed=3), bootstrap_median(v, n_boot=500, seed=3)
    assert a == b
    assert a["median"] == pytest.approx(np.median(v)) and a["lo"] <= a["median"] <= a["hi"]
    assert a["n"] == a["n_units"] == 30 and a["n_boot"] == 500 and a["level"] == 0.95
    assert bootstrap_median(v, n_boot=500, seed=4) != a
    # The interval is an interval of sample medians: its ends are values of v (odd n) or means of two.
    assert a["lo"] >= v.min() and a["hi"] <= v.max()


def test_rows_are_resampled_together():
    """Columns (seeds) of a row (crop) travel together: identical columns give the 1-D answer."""
    v = np.random.default_rng(2).normal(50, 20, size=24)
    one = bootstrap_median(v, n_boot=400, seed=0)
    three = bootstrap_median(np.stack([v, v, v], axis=1), n_boot=400, seed=0)
    assert (three["median"], three["lo"], three["hi"]) == pytest.approx((one["median"], one["lo"], one["hi"]))
    assert three["n"] == 72 and three["n_units"] == 24


def test_absent_values_are_left_out():
    r = bootstrap_median([1.0, None, 3.0, None, 5.0], n_boot=100, seed=0)
    assert r["median"] == 3.0 and r["n"] == 3 and r["n_units"] == 3
    assert bootstrap_median([[1.0, None], [None, None], [2.0, 4.0]], n_boot=50)["n_units"] == 2
    empty = bootstrap_median([None, None], n_boot=10)
    assert empty["median"] is None and empty["n"] == 0
