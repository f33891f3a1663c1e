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


@pytest.mark.parametrize("k, n", [(0, 10), (1, 10), (5, 10), (10, 10), (3, 7), (970, 1000),
                                  (993, 1000), (1000, 1000), (1, 1)])
def test_the_wilson_interval_is_scipys(k, n):
    """The law: the Wilson score interval at z = 1.96 (95 %), as scipy's binomial test computes
    it independently (``binomtest(k, n).proportion_ci(0.95, method="wilson")``, whose z is
    ``norm.ppf(0.975)``, 1.95996...: hence 1e-4, not round-off), and the hand value of n = 10,
    k = 5: ``0.5 -+ 1.96 sqrt(0.025 + 0.0096) / 1.384`` = (0.2366, 0.7634)."""
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert robust.wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-4)
    if (k, n) == (5, 10):
        assert robust.wilson_interval(k, n) == pytest.approx((0.2366, 0.7634), abs=1e-4)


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
