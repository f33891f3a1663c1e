"""Summaries of repeated runs: the statistics, tables and figure files that the studies share.

The studies of ``experiments/`` (and ``edagait compare``) summarize seeds and robots the same
way, and this module is that one way:

* :func:`median_iqr`: the median and the interquartile range (25th and 75th percentiles,
  numpy's linear interpolation) over seeds, optionally ignoring the NaN of what was not
  measured; :func:`median_iqr_text` writes it as ``0.4561 [0.4402, 0.4710]``;
* :func:`mann_whitney`: the two-sided Mann-Whitney U test of two samples (scipy);
* :func:`wilson_interval`: the 95 % Wilson interval of a success share (that of
  :mod:`edagait_jax.robust`, which the robustness check reports);
* :func:`markdown_table` and :func:`markdown_row`: a table as the docs print them,
  ``| a | b |`` under ``|---|---:|``;
* :func:`pyplot` and :func:`save_figure`: matplotlib on its file backend and a figure written
  at the package's resolution with a tight bounding box (the ``viz`` extra: without it, one
  line that names it, :class:`~edagait_jax._extras.ExtraMissing`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edagait_jax._extras import pyplot
from edagait_jax.robust import wilson_interval

#: Dots per inch of every figure the package and the experiments write (the run figures too).
DPI = 120

__all__ = ["DPI", "median_iqr", "median_iqr_text", "mann_whitney", "wilson_interval",
           "markdown_table", "markdown_row", "pyplot", "save_figure"]


def median_iqr(values: Any, axis: int | None = None, *, ignore_nan: bool = False):
    """``(median, q25, q75)`` of ``values`` (over ``axis``; all of it by default).

    With ``ignore_nan`` the NaN entries (what was not measured) are left out, and where every
    entry is NaN the three are NaN, without a warning; without it a NaN propagates, as in
    ``np.median``. Floats for ``axis=None``, arrays otherwise.
    """
    a = np.asarray(values, np.float64)
    if ignore_nan:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN slice: NaN
            q = np.nanpercentile(a, [50, 25, 75], axis=axis)
    else:
        q = np.percentile(a, [50, 25, 75], axis=axis)
    return tuple(float(v) for v in q) if axis is None else (q[0], q[1], q[2])


def median_iqr_text(values: Any, spec: str = ".4f", *, scale: float = 1.0, unit: str = "",
                    ignore_nan: bool = False) -> str:
    """``"median [q25, q75]"`` of ``values`` times ``scale``, each with format ``spec`` and
    ``unit`` after the median (``"97.5 % [95.0, 99.0]"``); ``"-"`` where the median is NaN."""
    med, lo, hi = (scale * v for v in median_iqr(values, ignore_nan=ignore_nan))
    if np.isnan(med):
        return "-"
    return f"{med:{spec}}{unit} [{lo:{spec}}, {hi:{spec}}]"


def mann_whitney(a: Any, b: Any):
    """The two-sided Mann-Whitney U test of samples ``a`` and ``b``:
    ``scipy.stats.mannwhitneyu(a, b, alternative="two-sided")`` (``.statistic``, ``.pvalue``)."""
    from scipy.stats import mannwhitneyu

    return mannwhitneyu(np.asarray(a, np.float64), np.asarray(b, np.float64),
                        alternative="two-sided")


def markdown_row(cells: Sequence[Any]) -> str:
    """One line of a markdown table, ``| a | b |`` (cells written with ``str``)."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]] = (),
                   align: str | None = None) -> list[str]:
    """The lines of a markdown table: ``| h1 | h2 |``, the rule, then a line per row
    (:func:`markdown_row`; a table printed row by row starts with ``rows`` empty).
    ``align``: one letter a column, ``l`` (``---``) or ``r`` (``---:``); default ``l``."""
    align = align or "l" * len(header)
    if len(align) != len(header) or set(align) - {"l", "r"}:
        raise ValueError(f"align {align!r}: one of l or r for each of {len(header)} columns")
    lines = [markdown_row(header),
             "|" + "|".join("---:" if a == "r" else "---" for a in align) + "|"]
    for r in rows:
        if len(r) != len(header):
            raise ValueError(f"a row of {len(r)} cells in a table of {len(header)} columns")
        lines.append(markdown_row(r))
    return lines


def save_figure(fig, path: str | Path, dpi: int = DPI) -> Path:
    """Writes ``fig`` to ``path`` (its folder created) at ``dpi`` (:data:`DPI`, that of the
    run figures) with a tight bounding box, and closes it; returns the
    path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    pyplot().close(fig)
    return path
