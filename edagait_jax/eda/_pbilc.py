"""PBILc (Sebag & Ducoulombier, 1998) as in Hu, Zhou & Sun: eqs. 13-14, one function each.

* :func:`pbilc_target` -- eq. 13's target ``t = x_best + x_2ndbest - x_worst`` ``[D]``;
* :func:`pbilc_update_mean` -- eq. 13, ``mu <- (1 - alpha) mu + alpha t``, as one optax step;
* :func:`pbilc_update_std` -- eq. 14, ``sigma <- (1 - alpha) sigma + alpha sd_Q``;
* :func:`pbilc` -- the strategy, whose ``tell`` composes the three and adds what the paper leaves
  out: the bounds (clip), a floor on sigma, and refusing updates that a failed or overflowing
  generation would make.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax

from edagait_jax.eda._base import (
    REL_MIN_STD,
    EDAState,
    ScalarOrSchedule,
    Strategy,
    _all_finite,
    _check_alpha,
    _check_bounds,
    _check_min_std,
    _check_rel_min_std,
    _check_sizes,
    _clip,
    _gaussian_ask,
    _initial_state,
    _keep_if_failed,
    _prepare_mean_std,
    _selected_moments,
    _set_lr,
    _sigma_floor,
    _update_best,
    rank,
)

__all__ = ["pbilc", "pbilc_target", "pbilc_update_mean", "pbilc_update_std"]


def pbilc_target(population: jax.Array, order: jax.Array, num_finite: jax.Array) -> jax.Array:
    """Eq. 13's target, ``t_i = x_best,i + x_2ndbest,i - x_worst,i``.

    Best, second best and worst are ranked over the whole sampled population of the generation
    (not an archive, and not only the Q selected): with ``n = num_finite`` finite individuals,
    best = rank 0, second = rank ``min(1, n - 1)`` and worst = rank ``n - 1``, the worst *finite*
    individual (failures rank after it and never enter). So n = 1 or 2 gives ``t = x_best``.
    With n = 0 the result is meaningless; :func:`pbilc`'s ``tell`` then refuses the update.

    Args:
      population: ``[P, D]`` the generation's individuals.
      order: ``[P]`` int indices from best to worst, failures last (from :func:`rank`).
      num_finite: ``[]`` int, n, the number of finite costs.

    Returns:
      ``t [D]``, computed as ``(x_best + x_2ndbest) - x_worst``.
    """
    last = jnp.maximum(num_finite - 1, 0)
    x_best = population[order[0]]
    x_second = population[order[jnp.minimum(1, last)]]
    x_worst = population[order[last]]
    return x_best + x_second - x_worst


def pbilc_update_mean(
    mean: jax.Array,
    target: jax.Array,
    opt_state: optax.OptState,
    optimizer: optax.GradientTransformation,
) -> tuple[jax.Array, optax.OptState]:
    """Eq. 13, ``mu_i <- (1 - alpha) mu_i + alpha t_i``, as one optax step.

    The step is on the pseudo-gradient ``g = mu - t``: with ``optimizer = optax.sgd(alpha)``,
    ``mu - alpha g`` is eq. 13, computed bit for bit as ``mu - alpha (mu - t)`` (tested). That
    equals ``(1 - alpha) mu + alpha t`` in exact arithmetic; in float32 the two forms may differ
    by about one ulp. Another optax transformation (momentum, Adam) gives a relative of eq. 13
    with its own learning rate.

    Args:
      mean: ``[D]`` mu, the mean the generation was sampled from.
      target: ``[D]`` t, from :func:`pbilc_target`.
      opt_state: the optimizer's state (its learning rate set to alpha for the default sgd).
      optimizer: the optax transformation.

    Returns:
      ``(mean [D], opt_state)``, the new mean (not yet clipped into any bounds) and state.
    """
    grad = mean - target
    updates, opt_state = optimizer.update(grad, opt_state, mean)
    return optax.apply_updates(mean, updates), opt_state


def pbilc_update_std(
    std: jax.Array,
    population: jax.Array,
    order: jax.Array,
    num_finite: jax.Array,
    num_selected: int,
    alpha: jax.Array,
) -> jax.Array:
    """Eq. 14, ``sigma_i <- (1 - alpha) sigma_i + alpha sqrt((1/Q) sum_{j<=Q} (x^j_i - xbar_i)^2)``.

    The std is the population std (ddof 0) of the Q best individuals around their own mean
    ``xbar`` (not around mu). With fewer than Q finite individuals it is taken over the
    ``min(n, Q)`` finite ones; failures never enter.

    Args:
      std: ``[D]`` sigma, the std the generation was sampled with.
      population: ``[P, D]`` the generation's individuals.
      order: ``[P]`` int indices from best to worst, failures last (from :func:`rank`).
      num_finite: ``[]`` int, n, the number of finite costs.
      num_selected: Q, static.
      alpha: ``[]`` the learning rate.

    Returns:
      ``sigma [D]``, before any floor.
    """
    _, sd_q, _ = _selected_moments(population, order, num_finite, num_selected)
    return (1.0 - alpha) * std + alpha * sd_q


def pbilc(
    num_dims: int,
    population_size: int,
    num_selected: int,
    learning_rate: ScalarOrSchedule = 0.01,
    mean_optimizer: optax.GradientTransformation | None = None,
    lower: Any = None,
    upper: Any = None,
    min_std: float = 0.0,
    rel_min_std: float = REL_MIN_STD,
) -> Strategy[EDAState]:
    """PBILc, the continuous PBIL of Sebag & Ducoulombier (1998), as in Hu, Zhou & Sun.

    Each generation samples P individuals from N(mu, diag(sigma^2)) and then

    * eq. 13: ``mu_i <- (1 - alpha) mu_i + alpha (x_best,i + x_2ndbest,i - x_worst,i)``, where
      best, second best and worst are ranked over the whole sampled population of that
      generation, and "worst" is the worst *finite* individual;
    * eq. 14: ``sigma_i <- (1 - alpha) sigma_i + alpha sqrt((1/Q) sum_j (x^j_i - xbar_i)^2)``
      over the Q best individuals and their own mean ``xbar`` (population std, ddof 0).

    Reading of the paper: it states "Q=40, P=20", which cannot hold with Q selected out of P; we
    read it as *sample 40, keep the 20 best*, i.e. ``population_size=40, num_selected=20``.

    ``tell`` composes :func:`pbilc_target` and :func:`pbilc_update_mean` (eq. 13) and
    :func:`pbilc_update_std` (eq. 14), then applies the bounds, the sigma floor and the guards.

    Eq. 13 through optax: it is one ``optax.sgd(alpha)`` step on the pseudo-gradient
    ``g = mu - (x_best + x_2ndbest - x_worst)``, since ``mu - alpha g`` equals eq. 13. By default
    the mean optimizer is ``optax.inject_hyperparams(optax.sgd)`` whose learning rate is set to
    this generation's alpha. ``mu - alpha (mu - t)`` and ``(1 - alpha) mu + alpha t`` are equal in
    exact arithmetic but may round differently in float32: they agree to about one ulp
    (tested at rtol 1e-6), not always bit for bit. Any other optax transformation (momentum, Adam)
    may be passed as ``mean_optimizer``; it then carries its own learning rate for the mean, and
    alpha is used for eq. 14 only.

    Failures: NaN/+-inf costs rank last and never enter eqs. 13-14. With n finite individuals,
    eq. 13 uses best = rank 0, second = rank min(1, n-1), worst = rank n-1 (so n = 1 or 2 moves
    mu toward x_best), and eq. 14 uses the min(n, Q) best finite ones. With n = 0 the mean, std
    and optimizer state stay as they were; ``generation`` still advances. The same holds for a
    generation whose update overflows float32 (finite individuals with |x| above ~1e19 square or
    add to inf in eqs. 13-14): an update with any non-finite mean or sigma is refused.

    Bounds: samples are clipped into ``[lower, upper]`` (per dimension), and so is the mean after
    eq. 13. After eq. 14, sigma is floored at ``max(min_std, rel_min_std |mu|, tiny)``, with mu
    the mean this generation was sampled from and tiny the smallest normal float32: the default
    ``rel_min_std`` (2**-23, one float32 ulp of mu) only binds where sigma is already below the
    float32 resolution of the mean, so eq. 14 is exact otherwise, and sigma can never reach
    exactly 0 (which would freeze a dimension forever). ``rel_min_std=0, min_std=0`` gives the
    unfloored eq. 14.

    Args:
      num_dims: D, length of a decision vector.
      population_size: P, individuals sampled per generation (>= 2).
      num_selected: Q, best individuals used by eq. 14, in [2, P].
      learning_rate: alpha in (0, 1], or an optax schedule of the generation count. A constant
        may be overridden per run by ``init(..., learning_rate=alpha)`` with a traced value, so
        runs can be vmapped over learning rates.
      mean_optimizer: optional optax transformation applied to the pseudo-gradient of eq. 13.
      lower: optional lower bound, scalar or ``[D]``.
      upper: optional upper bound, scalar or ``[D]``.
      min_std: absolute floor on sigma, >= 0.
      rel_min_std: floor on sigma relative to ``|mu|``, in [0, 1); see Bounds above.

    Returns:
      A :class:`Strategy` whose state is an :class:`EDAState`.

    Raises:
      ValueError: on sizes, learning rate, bounds or ``min_std`` outside their ranges.
    """
    _check_sizes(num_dims, population_size, num_selected)
    _check_alpha(learning_rate)
    lower, upper = _check_bounds(lower, upper, num_dims)
    _check_min_std(min_std)
    _check_rel_min_std(rel_min_std)
    schedule = learning_rate if callable(learning_rate) else None
    alpha0 = float(schedule(0)) if schedule is not None else float(learning_rate)
    custom_opt = mean_optimizer is not None
    opt = (mean_optimizer if custom_opt
           else optax.inject_hyperparams(optax.sgd)(learning_rate=alpha0))

    def init(
        key: jax.Array, mean: Any, std: Any, learning_rate: Any = None
    ) -> EDAState:
        """Builds the initial state.

        Args:
          key: unused (kept for a uniform surface).
          mean: ``[D]`` initial mean.
          std: ``[D]`` or scalar initial std, > 0.
          learning_rate: optional alpha overriding the factory's constant; may be traced.

        Returns:
          The initial :class:`EDAState`.
        """
        del key
        mean, std = _prepare_mean_std(mean, std, num_dims)
        if learning_rate is not None:
            if schedule is not None:
                raise ValueError(
                    "learning_rate override at init requires a constant factory learning_rate, "
                    "not a schedule"
                )
            _check_alpha(learning_rate)
            alpha = jnp.asarray(learning_rate, jnp.float32)
        else:
            alpha = jnp.asarray(alpha0, jnp.float32)
        return _pbilc_init(mean, std, alpha)

    @jax.jit
    def _pbilc_init(mean: jax.Array, std: jax.Array, alpha: jax.Array) -> EDAState:
        opt_state = opt.init(mean)
        if not custom_opt:
            opt_state = _set_lr(opt_state, alpha)
        return _initial_state(mean, std, alpha, opt_state)

    @jax.jit
    def tell(state: EDAState, population: jax.Array, fitness: jax.Array) -> EDAState:
        """Applies eqs. 13-14 to one evaluated generation.

        Args:
          state: current state.
          population: ``[P, D]`` the individuals returned by ``ask``.
          fitness: ``[P]`` their costs (lower is better; NaN/inf are failures).

        Returns:
          The updated state.
        """
        chex.assert_shape(population, (population_size, num_dims))
        chex.assert_shape(fitness, (population_size,))
        order, _, n = rank(fitness)
        alpha = (
            jnp.asarray(schedule(state.generation), jnp.float32) if schedule is not None
            else state.alpha
        )
        target = pbilc_target(population, order, n)  # eq. 13
        opt_state = _set_lr(state.opt_state, alpha) if not custom_opt else state.opt_state
        mean, opt_state = pbilc_update_mean(state.mean, target, opt_state, opt)  # eq. 13
        mean = _clip(mean, lower, upper)
        std = pbilc_update_std(state.std, population, order, n, num_selected, alpha)  # eq. 14
        std = _sigma_floor(std, state.mean, min_std, rel_min_std)
        ok = (n > 0) & _all_finite(mean, std, *jax.tree.leaves(opt_state))
        mean, std, opt_state = _keep_if_failed(ok, (mean, std, opt_state),
                                               (state.mean, state.std, state.opt_state))
        best_solution, best_fitness = _update_best(
            state.best_solution, state.best_fitness, population, fitness
        )
        return state.replace(
            mean=mean,
            std=std,
            opt_state=opt_state,
            alpha=alpha,
            generation=state.generation + 1,
            best_solution=best_solution,
            best_fitness=best_fitness,
        )

    return Strategy(
        init=init,
        ask=_gaussian_ask(num_dims, population_size, lower, upper),
        tell=tell,
        name="pbilc",
        num_dims=num_dims,
        population_size=population_size,
    )


