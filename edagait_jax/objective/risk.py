"""Risk measures: one fitness per gait from its eq. 12 over K robots.

A gait simulated on K perturbed robots has K fitnesses (``fit [P, K]``, eq. 12 with the
feasibility-first rule) and K costs (``cost [P, K]``, eq. 12 alone). :func:`aggregate` ranks it:

* infeasible on any robot: its worst fitness (the penalty still ranks infeasible gaits);
* otherwise ``risk`` of its K costs: ``"mean"``, ``"cvar"`` (the mean of the worst ``1 -
  level`` share, at least one robot) or ``"worst"``.

A new risk measure is one entry of :data:`RISKS` (a function ``costs [P, K], level -> [P]``)
and its name in ``ObjectiveConfig``'s accepted list.
"""

from __future__ import annotations

import math

import numpy as np

from edagait_jax.objective.bands import INFEASIBLE

__all__ = ["RISKS", "aggregate"]


def _mean(cost, level):
    del level
    return cost.mean(axis=1)


def _worst(cost, level):
    del level
    return cost.max(axis=1)


def _cvar(cost, level):
    ordered = np.sort(cost, axis=1)[:, ::-1]  # worst first
    n = max(1, int(math.ceil((1.0 - level) * cost.shape[1])))
    return ordered[:, :n].mean(axis=1)


# risk -> f(costs [P, K], level) -> [P]
RISKS = {"mean": _mean, "cvar": _cvar, "worst": _worst}


def aggregate(fit, cost, risk: str = "mean", level: float = 0.75
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fit, cost [P, K]`` -> ``(fitness [P] float32, risk cost [P], feasible share [P])``
    (module docstring)."""
    if risk not in RISKS:
        raise ValueError(f"risk must be one of {tuple(RISKS)}, got {risk!r}")
    fit = np.asarray(fit, np.float64)
    cost = np.asarray(cost, np.float64)
    feasible = fit < INFEASIBLE
    agg = RISKS[risk](cost, level)
    fitness = np.where(feasible.all(axis=1), agg, fit.max(axis=1)).astype(np.float32)
    return fitness, agg, feasible.mean(axis=1)
