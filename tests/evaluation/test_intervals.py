"""Paired bootstrap intervals: they hold the mean difference, exclude 0 for a clear win, hold 0 for noise, and are a
function of the scores (fixed seed)."""

import numpy as np
import pandas as pd
import pytest

from kw.evaluation.intervals import Comparison, compare_rows, paired


def test_a_clear_win_is_significant_and_noise_is_not():
    rng = np.random.default_rng(0)
    b = rng.normal(16, 1, 40)
    win = paired(b + 0.5 + rng.normal(0, 0.2, 40), b)
    assert win.significant and win.low > 0 and win.low < win.difference < win.high and win.episodes == 40
    noise = paired(b + rng.normal(0, 1, 40), b)
    assert not noise.significant and noise.low < 0 < noise.high
    assert noise.describe().endswith("not significant")


def test_the_interval_is_reproducible_and_pairs_episodes():
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 1, 30), rng.normal(0, 1, 30)
    assert paired(a, b) == paired(a, b)
    shared = rng.normal(0, 10, 30)  # a large per-episode effect both rows share cancels in the pairing
    plain, shifted = paired(a, b), paired(a + shared, b + shared)
    for field in ("difference", "low", "high"):
        assert getattr(shifted, field) == pytest.approx(getattr(plain, field), abs=1e-9)


def test_nan_episodes_are_left_out_and_constant_differences_are_exact():
    c = paired([1.0, np.nan, 3.0], [0.0, 5.0, 2.0])
    assert c == Comparison(1.0, 1.0, 1.0, 2) and c.significant
    assert paired([0.0, 0.0], [0.0, 0.0]).describe() == "+0.00 [0.00, 0.00], not significant"


def test_compare_rows_per_group():
    table = pd.DataFrame(
        {
            "suite": ["a", "a", "b", "b"],
            "x/psnr": [2.0, 3.0, 1.0, 1.0],
            "y/psnr": [1.0, 1.0, 1.0, 1.0],
            "x/ssim": [0.5] * 4,
        }
    )
    out = compare_rows(table, [("x", "y")], {"all": table["suite"] != "", "a": table["suite"] == "a"})
    assert out[["group", "metric", "difference", "episodes"]].values.tolist() == [
        ["all", "psnr", 0.75, 4],
        ["a", "psnr", 1.5, 2],
    ]
