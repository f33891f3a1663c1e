"""UMDA-c (Larranaga et al.): a diagonal Gaussian refit to the Q best, smoothed by alpha."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax

from edagait_jax.eda._base import (
    REL_MIN_STD,
    EDAState,
    Strategy,
    _all_finite,
    _check_alpha,
    _check_constant_alpha_args,
    _check_rel_min_std,
    _clip,
    _gaussian_ask,
    _initial_state,
    _keep_if_failed,
    _prepare_mean_std,
    _selected_moments,
    _sigma_floor,
    _update_best,
    rank,
)

__all__ = ["umda"]


def umda(
    num_dims: int,
    population_size: int,
    num_selected: int,
    learning_rate: float = 1.0,
    lower: Any = None,
    upper: Any = None,
    min_std: float = 0.0,
    rel_min_std: float = REL_MIN_STD,
) -> Strategy[EDAState]:
    """UMDA-c (Larranaga et al.): a diagonal Gaussian fit to the Q best individuals.

    ``mu <- (1 - alpha) mu + alpha xbar_Q`` and ``sigma <- (1 - alpha) sigma + alpha sd_Q``, with
    ``xbar_Q, sd_Q`` the mean and population std (ddof 0) of the Q best finite individuals;
    ``alpha = 1`` is plain UMDA-c. Failures, overflow, bounds, ``min_std`` and ``rel_min_std``
    as in :func:`pbilc`; the relative floor matters most here: with alpha = 1, Q coinciding
    selected individuals (e.g. all clipped to one bound) give sd_Q = 0 exactly.

    Args:
      num_dims: D.
      population_size: P.
      num_selected: Q in [2, P].
      learning_rate: smoothing alpha in (0, 1]; may be overridden (traced) at ``init``.
      lower: optional lower bound, scalar or ``[D]``.
      upper: optional upper bound, scalar or ``[D]``.
      min_std: absolute floor on sigma, >= 0.
      rel_min_std: floor on sigma relative to ``|mu|``, in [0, 1).

    Returns:
      A :class:`Strategy` whose state is an :class:`EDAState` (``opt_state`` is empty).
    """
    lower, upper = _check_constant_alpha_args("umda", num_dims, population_size,
                                              num_selected, learning_rate, lower, upper,
                                              min_std)
    _check_rel_min_std(rel_min_std)

    def init(key: jax.Array, mean: Any, std: Any, learning_rate: Any = None) -> EDAState:
        """Builds the initial state (``key`` unused); see :func:`pbilc`'s init."""
        del key
        mean, std = _prepare_mean_std(mean, std, num_dims)
        if learning_rate is not None:
            _check_alpha(learning_rate)
        alpha = jnp.asarray(learning_rate if learning_rate is not None else alpha0, jnp.float32)
        return _initial_state(mean, std, alpha, optax.EmptyState())

    alpha0 = float(learning_rate)

    @jax.jit
    def tell(state: EDAState, population: jax.Array, fitness: jax.Array) -> EDAState:
        """Refits the diagonal Gaussian to the Q best; population ``[P, D]``, fitness ``[P]``."""
        order, _, n = rank(fitness)
        xbar, sd, _ = _selected_moments(population, order, n, num_selected)
        a = state.alpha
        mean = _clip((1.0 - a) * state.mean + a * xbar, lower, upper)
        std = _sigma_floor((1.0 - a) * state.std + a * sd, state.mean, min_std, rel_min_std)
        ok = (n > 0) & _all_finite(mean, std)
        mean, std = _keep_if_failed(ok, (mean, std), (state.mean, state.std))
        best_solution, best_fitness = _update_best(
            state.best_solution, state.best_fitness, population, fitness
        )
        return state.replace(mean=mean, std=std, generation=state.generation + 1,
                             best_solution=best_solution, best_fitness=best_fitness)

    return Strategy(init, _gaussian_ask(num_dims, population_size, lower, upper), tell,
                    "umda", num_dims, population_size)
