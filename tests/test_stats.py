"""edagait_jax.stats: the summaries the studies of experiments/ share (and edagait compare)."""

import math

import numpy as np
import pytest

from edagait_jax import robust, stats


def test_median_iqr_is_numpys_and_leaves_out_nan_only_when_asked():
    v = [0.4, 0.1, 0.3, 0.2]
    assert stats.median_iqr(v) == tuple(float(q) for q in np.percentile(v, [50, 25, 75]))
    assert all(math.isnan(q) for q in stats.median_iqr([*v, np.nan]))
    assert stats.median_iqr([*v, np.nan], ignore_nan=True) == stats.median_iqr(v)
    with np.errstate(all="raise"):  # an all-NaN sample: NaN, without a warning
        assert all(math.isnan(q) for q in stats.median_iqr([np.nan] * 3, ignore_nan=True))
    a = np.arange(12.0).reshape(4, 3)
    med, lo, hi = stats.median_iqr(a, axis=0)
    np.testing.assert_array_equal(med, np.median(a, axis=0))
    np.testing.assert_array_equal(lo, np.quantile(a, 0.25, axis=0))
    np.testing.assert_array_equal(hi, np.quantile(a, 0.75, axis=0))


def test_median_iqr_text():
    assert stats.median_iqr_text([0.1, 0.2, 0.3]) == "0.2000 [0.1500, 0.2500]"
    assert stats.median_iqr_text([0.9, 1.0], ".1f", scale=100, unit=" %") == \
        "95.0 % [92.5, 97.5]"
    assert stats.median_iqr_text([np.nan], ignore_nan=True) == "-"


def test_mann_whitney_and_wilson():
    assert stats.mann_whitney([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]).pvalue == 1.0
    assert stats.mann_whitney(np.arange(10), np.arange(10) + 100).pvalue < 0.001
    assert stats.wilson_interval is robust.wilson_interval  # one implementation


def test_markdown_table():
    assert stats.markdown_table(["a", "b"], [[1, "x"]], "lr") == ["| a | b |", "|---|---:|",
                                                                  "| 1 | x |"]
    assert stats.markdown_table(["a"]) == ["| a |", "|---|"]
    with pytest.raises(ValueError):
        stats.markdown_table(["a", "b"], [[1]])
    with pytest.raises(ValueError):
        stats.markdown_table(["a", "b"], [], "l")


def test_save_figure_writes_and_closes(tmp_path):
    plt = stats.pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    path = stats.save_figure(fig, tmp_path / "sub" / "f.png")
    assert path.stat().st_size > 0 and not plt.fignum_exists(fig.number)
