"""Risk measures: one fitness per gait from its eq. 12 over K robots.

A gait simulated on K perturbed robots has K fitnesses (``fit [P, K]``, eq. 12 with the
feasibility-first rule) and K costs (``cost [P, K]``, eq. 12 alone). :func:`aggregate` ranks it:

* infeasible on any robot: its worst fitness (the penalty still ranks infeasible gaits);
* otherwise ``risk`` of its K costs: ``"mean"``, ``"cvar"`` (the mean of the worst ``1 -
  level`` share, at least one robot) or ``"worst"``.

:data:`EXACT` (``"exact"``) ranks by the exact model instead, with the robots as a constraint:
a gait feasible on the exact model and on all K robots gets its exact-model cost; any other its
worst fitness (the exact model's included). It takes the exact model's ``(fitness [P], cost
[P])`` as ``exact``.

A new risk measure of the K costs is one entry of :data:`RISKS` (a function ``costs [P, K],
level -> [P]``); :data:`NAMES`, what ``ObjectiveConfig.robust_risk`` accepts, follows.
"""

from __future__ import annotations

import math

import numpy as np

from edagait_jax.objective.bands import INFEASIBLE

__all__ = ["EXACT", "NAMES", "RISKS", "aggregate"]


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
#: The exact model's cost, the K robots a constraint (module docstring).
EXACT = "exact"
#: Every risk :func:`aggregate` takes (``ObjectiveConfig.robust_risk``'s accepted values).
NAMES = (*RISKS, EXACT)


def aggregate(fit, cost, risk: str = "mean", level: float = 0.75, exact=None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fit, cost [P, K]`` -> ``(fitness [P] float32, risk cost [P], feasible share [P])``
    (module docstring); ``exact``: the exact model's ``(fitness [P], cost [P])``, for
    :data:`EXACT`."""
    if risk not in NAMES:
        raise ValueError(f"risk must be one of {NAMES}, got {risk!r}")
    fit = np.asarray(fit, np.float64)
    cost = np.asarray(cost, np.float64)
    feasible = fit < INFEASIBLE
    if risk == EXACT:
        if exact is None:
            raise ValueError("risk 'exact' ranks by the exact model: pass its (fitness, cost)")
        fit_x, cost_x = (np.asarray(v, np.float64) for v in exact)
        ok = feasible.all(axis=1) & (fit_x < INFEASIBLE)
        worst = np.maximum(fit.max(axis=1), fit_x)
        return np.where(ok, cost_x, worst).astype(np.float32), cost_x, feasible.mean(axis=1)
    agg = RISKS[risk](cost, level)
    fitness = np.where(feasible.all(axis=1), agg, fit.max(axis=1)).astype(np.float32)
    return fitness, agg, feasible.mean(axis=1)
