"""The fitness bands: what a fitness value says about a gait, and :func:`classify`.

A fitness is a cost to minimize. The objective (eq. 12 under the feasibility-first rule,
:func:`edagait_jax.objective.cost.combine`) and the long-replay confirmation
(:mod:`edagait_jax.confirm`) place every gait in one of three bands, so that a band always ranks
ahead of the next:

* ``feasible``: fitness in ``[0, FEASIBLE_CAP]``. The gait meets every constraint; its fitness
  is eq. 12's cost C, capped at ``FEASIBLE_CAP`` (a non-finite C is set to it).
* ``deferred``: fitness in ``[DEFERRED, DEFERRED + DEFERRED_SPAN]``. The gait is feasible and
  would have become the run's best so far, but the confirmation's rounds ran out before it was
  replayed, so the long replay has not confirmed it: ``DEFERRED + min(C, DEFERRED_SPAN)``.
* ``infeasible``: fitness ``>= INFEASIBLE``, NaN or +-inf. The gait violates a constraint or fell
  in the long replay (``INFEASIBLE + violation``); a non-finite fitness is a failed evaluation.

Fitness between ``FEASIBLE_CAP`` and ``DEFERRED`` is never produced; :func:`classify` counts it
feasible (it lies below every deferred and infeasible fitness). The confirmation replays only
the gaits below ``FEASIBLE_CAP``.

Host code (numpy, floats) and traced code (jax arrays) alike; this module imports no JAX.
"""

from __future__ import annotations

import enum
import sys
from typing import Any

import numpy as np

__all__ = ["BAND_NAMES", "DEFERRED", "DEFERRED_SPAN", "FEASIBLE_CAP", "INFEASIBLE", "Band",
           "classify"]

#: Fitness floor of an infeasible gait: its fitness is ``INFEASIBLE + total violation``.
INFEASIBLE = 1000.0
#: The largest fitness of a feasible gait: eq. 12's C is capped here (a non-finite C is set
#: to it). The long-replay confirmation replays only the gaits below it.
FEASIBLE_CAP = INFEASIBLE / 2
#: Fitness floor of a deferred gait: feasible, not confirmed by the long replay in time.
DEFERRED = 750.0
#: The most a deferred gait's cost adds to ``DEFERRED`` (``DEFERRED + min(C, DEFERRED_SPAN)``),
#: so a deferred fitness stays below ``INFEASIBLE`` and keeps its gait's rank among deferred.
DEFERRED_SPAN = 249.0


class Band(enum.IntEnum):
    """The band codes :func:`classify` returns, best first."""

    FEASIBLE = 0  # meets every constraint (and walked the long replay when it was replayed)
    DEFERRED = 1  # feasible but not confirmed by the long replay
    INFEASIBLE = 2  # violates a constraint or fell, or a failed (non-finite) evaluation


#: Band names by code: ``BAND_NAMES[classify(f)]`` for one fitness value.
BAND_NAMES = tuple(b.name.lower() for b in Band)


def _array_module(x: Any) -> Any:
    jax = sys.modules.get("jax")  # a jax array implies that jax is imported
    if jax is not None and isinstance(x, jax.Array):
        import jax.numpy as jnp

        return jnp
    return np


def classify(fitness: Any) -> Any:
    """The band of each fitness value.

    Args:
      fitness: a fitness value or an array of them (numpy, a float, or a jax array, also
        traced).

    Returns:
      An int8 array of :class:`Band` codes of ``fitness``'s shape (0-d for a scalar; a jax
      array for a jax input): ``Band.FEASIBLE`` for a finite fitness below ``DEFERRED``,
      ``Band.DEFERRED`` for ``DEFERRED <= fitness < INFEASIBLE``, ``Band.INFEASIBLE`` for
      ``fitness >= INFEASIBLE`` and for NaN and +-inf. Compare with the members
      (``classify(f) == Band.FEASIBLE``) or name one value with ``Band(classify(f))``.
    """
    xp = _array_module(fitness)
    f = xp.asarray(fitness)
    feasible = xp.isfinite(f) & (f < DEFERRED)
    deferred = (f >= DEFERRED) & (f < INFEASIBLE)
    return xp.where(feasible, int(Band.FEASIBLE),
                    xp.where(deferred, int(Band.DEFERRED), int(Band.INFEASIBLE))).astype(np.int8)
