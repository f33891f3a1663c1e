"""The columns of distribution.csv: the mean and std of every decision dimension, by name.

Shared by the run files (``runs/files.py`` writes the table) and the figures (``plots.py``
reads it back for Fig. 4), so that both sides of the format live in one place below them;
numpy only, no I/O.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from edagait_jax.biped.gait import DECISION_NAMES

if TYPE_CHECKING:  # annotations only: this module stays numpy only
    from edagait_jax.eda import StrategyState

__all__ = ["distribution_columns", "distribution_row", "distribution_value"]


def distribution_columns(names: tuple[str, ...] = DECISION_NAMES) -> list[str]:
    """``generation``, then ``mean_<name>`` and ``std_<name>`` of each decision dimension
    (``names``: the problem's ``decision_names``, e.g. ``mean_toe_off.swing.hip``)."""
    return (["generation"] + [f"mean_{n}" for n in names] + [f"std_{n}" for n in names])


def distribution_row(state: StrategyState, names: tuple[str, ...] = DECISION_NAMES
                     ) -> dict[str, float]:
    mean = np.asarray(state.mean, np.float64)
    std = np.asarray(state.std, np.float64)
    if not len(mean) == len(std) == len(names):
        raise ValueError(f"{len(names)} decision names for a distribution of {len(mean)} dims")
    row: dict[str, Any] = {"generation": int(np.asarray(state.generation))}
    row.update({f"mean_{n}": float(v) for n, v in zip(names, mean, strict=True)})
    row.update({f"std_{n}": float(v) for n, v in zip(names, std, strict=True)})
    return row


def distribution_value(row: dict[str, float], stat: str, dim: int,
                       names: tuple[str, ...] = DECISION_NAMES) -> float:
    """``stat`` (``mean`` or ``std``) of decision dimension ``dim`` in a distribution.csv row,
    by name (``mean_toe_off.swing.hip``) or, in files written before the columns carried the
    names, by index (``mean_0``)."""
    named = f"{stat}_{names[dim]}"
    return row[named] if named in row else row[f"{stat}_{dim}"]
