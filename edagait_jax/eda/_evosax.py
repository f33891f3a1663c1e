"""An adapter for evosax 0.3 strategies (CMA-ES, SimpleGA) behind the common surface.

evosax is imported when an adapter is built, not when :mod:`edagait_jax.eda` is imported.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.eda._base import (
    Strategy,
    _check_bounds,
    _clip,
    _keep_if_failed,
    _prepare_mean_std,
    _update_best,
)

__all__ = ["EvosaxState", "evosax_strategy"]


@chex.dataclass(frozen=True)
class EvosaxState:
    """State of an evosax strategy seen through the common surface; a
    :class:`~edagait_jax.eda.StrategyState`."""

    mean: jax.Array  # [D] distribution mean (CMA-ES) or mean of the GA's elite archive
    std: jax.Array  # [D] per-dimension std: sigma * sqrt(diag C) for CMA-ES, mutation std for GA
    generation: jax.Array  # [] int32
    best_solution: jax.Array  # [D]
    best_fitness: jax.Array  # [] float32, +inf initially
    inner: Any  # the evosax state (flax struct dataclass)
    params: Any  # the evosax params (traced, so they may be vmapped)
    tell_key: jax.Array  # key_data of the key split off in ask, for the tell that follows it


def evosax_strategy(
    algorithm: str,
    num_dims: int,
    population_size: int,
    lower: Any = None,
    upper: Any = None,
    **algorithm_kwargs: Any,
) -> Strategy[EvosaxState]:
    """Wraps an evosax 0.3 strategy behind the common init/ask/tell surface.

    Supported ``algorithm`` names: ``"cma_es"`` (evosax ``CMA_ES``) and ``"ga"`` (evosax
    ``SimpleGA``). NaN/+-inf costs are mapped to +inf before evosax sees them (evosax minimizes),
    and a generation with no finite cost leaves the evosax state unchanged. Samples are clipped
    into the bounds and the clipped population is what evosax is told about.

    Keys: ``init`` splits its key for evosax's init, the GA's first sample and the first tell;
    ``ask`` splits its key for evosax's ask and for the tell of that generation (kept in
    ``state.tell_key``), so every evosax call gets a key of its own, derived from the caller's.

    * CMA-ES: ``init`` sets evosax's ``std_init`` to ``mean(std)`` and, for a per-dimension
      ``std``, starts ``C = diag((std / mean(std))^2)``; ``state.std = sigma sqrt(diag C)``.
    * GA: ``init`` samples a first archive from N(mean, diag(std^2)) with cost +inf, so the
      first generation is a mutation of that sample; the mutation std stays ``std`` (per
      dimension); ``state.mean`` is the mean of the archive's elite half.

    Args:
      algorithm: ``"cma_es"`` or ``"ga"``.
      num_dims: D.
      population_size: P.
      lower: optional lower bound.
      upper: optional upper bound.
      **algorithm_kwargs: passed to the evosax constructor.

    Returns:
      A :class:`Strategy` whose state is an :class:`EvosaxState`.
    """
    from evosax.algorithms import CMA_ES, SimpleGA

    classes = {"cma_es": CMA_ES, "ga": SimpleGA}
    if algorithm not in classes:
        raise ValueError(f"algorithm must be one of {sorted(classes)}, got {algorithm!r}")
    if not isinstance(num_dims, int | np.integer) or num_dims < 1:
        raise ValueError(f"num_dims must be an integer >= 1, got {num_dims!r}")
    if not isinstance(population_size, int | np.integer) or population_size < 2:
        raise ValueError(f"population_size must be an integer >= 2, got {population_size!r}")
    lower, upper = _check_bounds(lower, upper, num_dims)
    es = classes[algorithm](population_size=population_size,
                            solution=jnp.zeros(num_dims), **algorithm_kwargs)
    is_cma = algorithm == "cma_es"

    def _report(inner: Any) -> tuple[jax.Array, jax.Array]:
        if is_cma:
            return inner.mean, inner.std * jnp.sqrt(jnp.diag(inner.C))
        elite = inner.population[jnp.argsort(inner.fitness)[: es.num_elites]]
        return jnp.mean(elite, axis=0), jnp.broadcast_to(inner.std, (num_dims,))

    def init(key: jax.Array, mean: Any, std: Any, learning_rate: Any = None) -> EvosaxState:
        """Builds the initial state (``learning_rate`` is not supported by evosax strategies)."""
        if learning_rate is not None:
            raise ValueError(f"learning_rate override is not supported by {algorithm}")
        mean, std = _prepare_mean_std(mean, std, num_dims)
        return _init(key, mean, std)

    @jax.jit
    def _init(key: jax.Array, mean: jax.Array, std: jax.Array) -> EvosaxState:
        key_init, key_sample, key_tell = jax.random.split(key, 3)
        if is_cma:
            s0 = jnp.mean(std)
            params = es.default_params.replace(std_init=s0)
            inner = es.init(key_init, mean, params)
            inner = inner.replace(C=jnp.diag((std / s0) ** 2))
        else:
            params = es.default_params
            pop0 = mean + std * jax.random.normal(key_sample, (population_size, num_dims))
            inner = es.init(key_init, _clip(pop0, lower, upper),
                            jnp.full((population_size,), jnp.inf), params)
            inner = inner.replace(std=std, best_solution=mean)
        m, s = _report(inner)
        return EvosaxState(mean=m, std=s, generation=jnp.zeros((), jnp.int32),
                           best_solution=mean, best_fitness=jnp.asarray(jnp.inf, jnp.float32),
                           inner=inner, params=params, tell_key=jax.random.key_data(key_tell))

    @jax.jit
    def ask(key: jax.Array, state: EvosaxState) -> tuple[jax.Array, EvosaxState]:
        """Returns ``population [P, D]`` from evosax's ask, clipped into the bounds.

        ``key`` is split in two: one half for evosax's ask, the other kept in the state
        (``tell_key``) for the evosax tell of this generation, whose surface takes no key.
        """
        key_ask, key_tell = jax.random.split(key)
        population, inner = es.ask(key_ask, state.inner, state.params)
        m, s = _report(inner)
        return _clip(population, lower, upper), state.replace(
            inner=inner, mean=m, std=s, tell_key=jax.random.key_data(key_tell))

    @jax.jit
    def tell(state: EvosaxState, population: jax.Array, fitness: jax.Array) -> EvosaxState:
        """Passes the generation to evosax's tell; fitness ``[P]`` is a cost."""
        clean = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
        key = jax.random.wrap_key_data(state.tell_key)  # split off by this generation's ask
        inner, _ = es.tell(key, population, clean, state.inner, state.params)
        if not is_cma:
            inner = inner.replace(std=state.inner.std)  # keep the per-dimension mutation std
        inner = _keep_if_failed(jnp.any(jnp.isfinite(fitness)), inner, state.inner)
        m, s = _report(inner)
        best_solution, best_fitness = _update_best(
            state.best_solution, state.best_fitness, population, fitness
        )
        return state.replace(mean=m, std=s, inner=inner, generation=state.generation + 1,
                             best_solution=best_solution, best_fitness=best_fitness)

    return Strategy(init, ask, tell, algorithm, num_dims, population_size)


def _cma_es(num_dims: int, population_size: int, **kwargs: Any) -> Strategy[EvosaxState]:
    """evosax CMA-ES behind the common surface; see :func:`evosax_strategy`."""
    return evosax_strategy("cma_es", num_dims, population_size, **kwargs)


def _ga(num_dims: int, population_size: int, **kwargs: Any) -> Strategy[EvosaxState]:
    """evosax SimpleGA behind the common surface; see :func:`evosax_strategy`."""
    return evosax_strategy("ga", num_dims, population_size, **kwargs)
