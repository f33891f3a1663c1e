"""EMNA-global (Larranaga et al.): a full-covariance Gaussian refit to the Q best."""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.eda._base import (
    Strategy,
    _all_finite,
    _check_alpha,
    _check_constant_alpha_args,
    _clip,
    _keep_if_failed,
    _prepare_mean_std,
    _selected_moments,
    _update_best,
    rank,
)

__all__ = ["EMNAState", "emna"]


@chex.dataclass(frozen=True)
class EMNAState:
    """State of EMNA-global: a full-covariance Gaussian; a
    :class:`~edagait_jax.eda.StrategyState`."""

    mean: jax.Array  # [D] mean of the sampling distribution
    std: jax.Array  # [D] sqrt(diag(cov)), for reporting
    cov: jax.Array  # [D, D] covariance of the sampling distribution
    generation: jax.Array  # [] int32
    best_solution: jax.Array  # [D]
    best_fitness: jax.Array  # [] float32, +inf initially
    alpha: jax.Array  # [] float32, smoothing of the mean and covariance updates


def emna(
    num_dims: int,
    population_size: int,
    num_selected: int,
    learning_rate: float = 1.0,
    jitter: float = 1e-8,
    lower: Any = None,
    upper: Any = None,
    min_std: float = 0.0,
) -> Strategy[EMNAState]:
    """EMNA-global (Larranaga et al.): a full-covariance Gaussian fit to the Q best individuals.

    ``mu <- (1 - alpha) mu + alpha xbar_Q`` and ``C <- (1 - alpha) C + alpha S_Q`` with ``S_Q``
    the ddof-0 covariance of the Q best finite individuals. Samples are ``mu + L z`` with ``L``
    the Cholesky factor of ``C + (jitter + min_std^2) I``. ``state.std`` reports sqrt(diag C).
    Failures, overflow (an update with a non-finite mean or covariance is refused) and bounds as
    in :func:`pbilc`; ``jitter`` keeps the sampling std positive, so no relative floor is needed.

    Args:
      num_dims: D.
      population_size: P.
      num_selected: Q in [2, P].
      learning_rate: smoothing alpha in (0, 1]; may be overridden (traced) at ``init``.
      jitter: added to the diagonal before the Cholesky factorization, >= 0.
      lower: optional lower bound.
      upper: optional upper bound.
      min_std: floor on the sampled per-dimension std (added as a diagonal variance).

    Returns:
      A :class:`Strategy` whose state is an :class:`EMNAState`.
    """
    lower, upper = _check_constant_alpha_args("emna", num_dims, population_size,
                                              num_selected, learning_rate, lower, upper,
                                              min_std)
    if not np.isfinite(jitter) or jitter < 0:
        raise ValueError(f"jitter must be a finite number >= 0, got {jitter!r}")
    alpha0 = float(learning_rate)
    diag_add = float(jitter) + float(min_std) ** 2

    def init(key: jax.Array, mean: Any, std: Any, learning_rate: Any = None) -> EMNAState:
        """Builds the initial state with ``cov = diag(std^2)`` (``key`` unused)."""
        del key
        mean, std = _prepare_mean_std(mean, std, num_dims)
        if learning_rate is not None:
            _check_alpha(learning_rate)
        return EMNAState(
            mean=mean,
            std=std,
            cov=jnp.diag(std**2),
            generation=jnp.zeros((), jnp.int32),
            best_solution=mean,
            best_fitness=jnp.asarray(jnp.inf, jnp.float32),
            alpha=jnp.asarray(learning_rate if learning_rate is not None else alpha0,
                              jnp.float32),
        )

    @jax.jit
    def ask(key: jax.Array, state: EMNAState) -> tuple[jax.Array, EMNAState]:
        """Samples ``population [P, D]`` from N(mean, cov), clipped into the bounds."""
        chol = jnp.linalg.cholesky(state.cov + diag_add * jnp.eye(num_dims, dtype=state.cov.dtype))
        z = jax.random.normal(key, (population_size, num_dims), state.mean.dtype)
        return _clip(state.mean + z @ chol.T, lower, upper), state

    @jax.jit
    def tell(state: EMNAState, population: jax.Array, fitness: jax.Array) -> EMNAState:
        """Refits mean and covariance to the Q best; population ``[P, D]``, fitness ``[P]``."""
        order, _, n = rank(fitness)
        xbar, _, (elite, w) = _selected_moments(population, order, n, num_selected)
        dev = jnp.where(w[:, None] > 0, elite - xbar, 0.0)  # [Q, D]
        s_q = (w[:, None] * dev).T @ dev  # [D, D]
        a = state.alpha
        mean = _clip((1.0 - a) * state.mean + a * xbar, lower, upper)
        cov = (1.0 - a) * state.cov + a * s_q
        cov = 0.5 * (cov + cov.T)
        ok = (n > 0) & _all_finite(mean, cov)
        mean, cov = _keep_if_failed(ok, (mean, cov), (state.mean, state.cov))
        best_solution, best_fitness = _update_best(
            state.best_solution, state.best_fitness, population, fitness
        )
        return state.replace(mean=mean, cov=cov, std=jnp.sqrt(jnp.diag(cov)),
                             generation=state.generation + 1,
                             best_solution=best_solution, best_fitness=best_fitness)

    return Strategy(init, ask, tell, "emna", num_dims, population_size)
