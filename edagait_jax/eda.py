"""Estimation of Distribution Algorithms: PBILc (eqs. 13-14) and relatives.

Every strategy here follows one surface, in the manner of optax and evosax: a factory closes over
the static sizes (``num_dims`` D, ``population_size`` P, ``num_selected`` Q) and returns a
:class:`Strategy` of pure functions::

    eda = pbilc(num_dims=D, population_size=40, num_selected=20, learning_rate=0.01)
    state = eda.init(key_init, mean, std)              # mean [D], std [D] or scalar
    population, state = eda.ask(key_ask, state)        # population [P, D]
    state = eda.tell(state, population, fitness)       # fitness [P], a cost to minimize

Fitness is a cost: lower is better. A NaN or +-inf cost marks a failed individual: it ranks after
every finite one and never enters the update of the mean or the standard deviation. A generation
with no finite cost leaves the distribution unchanged; only ``generation`` advances.

PBILc (Sebag & Ducoulombier, 1998), as used by Hu, Zhou & Sun, "Biped Gait Optimization Using
Estimation of Distribution Algorithm":

* eq. 13: ``mu_i <- (1 - alpha) mu_i + alpha (x_best,i + x_2ndbest,i - x_worst,i)``
* eq. 14: ``sigma_i <- (1 - alpha) sigma_i + alpha sqrt((1/Q) sum_{j<=Q} (x^j_i - xbar_i)^2)``

Relatives behind the same surface: :func:`umda` (UMDA-c), :func:`emna` (EMNA-global) and
:func:`evosax_strategy` (an adapter for evosax's CMA-ES and SimpleGA), listed in
:data:`STRATEGIES` and built by name with :func:`make_strategy`.

No I/O happens here; the loop, progress bars and checkpoints live in :mod:`edagait_jax.optimize`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax

__all__ = [
    "STRATEGIES",
    "EDAState",
    "EMNAState",
    "EvosaxState",
    "REL_MIN_STD",
    "Strategy",
    "emna",
    "evosax_strategy",
    "make_strategy",
    "pbilc",
    "umda",
]

ScalarOrSchedule = float | Callable[[jax.Array], jax.Array]


class Strategy(NamedTuple):
    """An EDA as a tuple of pure functions plus static facts.

    Attributes:
      init: ``init(key, mean [D], std [D] or scalar, learning_rate=None) -> state``.
      ask: ``ask(key, state) -> (population [P, D], state)``.
      tell: ``tell(state, population [P, D], fitness [P]) -> state``; fitness is a cost.
      name: registry name of the strategy.
      num_dims: D, the length of a decision vector.
      population_size: P, the number of individuals sampled per generation.
    """

    init: Callable[..., Any]
    ask: Callable[..., Any]
    tell: Callable[..., Any]
    name: str
    num_dims: int
    population_size: int


@chex.dataclass(frozen=True)
class EDAState:
    """State of a diagonal-Gaussian EDA (PBILc, UMDA-c)."""

    mean: jax.Array  # [D] mu, the mean of the sampling distribution
    std: jax.Array  # [D] sigma, the per-dimension standard deviation
    generation: jax.Array  # [] int32, number of tell() calls so far
    best_solution: jax.Array  # [D] best finite individual seen so far (mean at init)
    best_fitness: jax.Array  # [] float32, its cost; +inf until a finite cost is seen
    alpha: jax.Array  # [] float32, learning rate used at the last tell (or the constant one)
    opt_state: Any  # optax state of the mean optimizer (eq. 13); EmptyState for UMDA-c


@chex.dataclass(frozen=True)
class EMNAState:
    """State of EMNA-global: a full-covariance Gaussian."""

    mean: jax.Array  # [D] mean of the sampling distribution
    std: jax.Array  # [D] sqrt(diag(cov)), for reporting
    cov: jax.Array  # [D, D] covariance of the sampling distribution
    generation: jax.Array  # [] int32
    best_solution: jax.Array  # [D]
    best_fitness: jax.Array  # [] float32, +inf initially
    alpha: jax.Array  # [] float32, smoothing of the mean and covariance updates


@chex.dataclass(frozen=True)
class EvosaxState:
    """State of an evosax strategy seen through the common surface."""

    mean: jax.Array  # [D] distribution mean (CMA-ES) or mean of the GA's elite archive
    std: jax.Array  # [D] per-dimension std: sigma * sqrt(diag C) for CMA-ES, mutation std for GA
    generation: jax.Array  # [] int32
    best_solution: jax.Array  # [D]
    best_fitness: jax.Array  # [] float32, +inf initially
    inner: Any  # the evosax state (flax struct dataclass)
    params: Any  # the evosax params (traced, so they may be vmapped)


# ----------------------------------------------------------------------------------------------
# Validation and shared helpers.


def _check_sizes(num_dims: int, population_size: int, num_selected: int) -> None:
    if not isinstance(num_dims, int | np.integer) or num_dims < 1:
        raise ValueError(f"num_dims must be an integer >= 1, got {num_dims!r}")
    if not isinstance(population_size, int | np.integer) or population_size < 2:
        raise ValueError(f"population_size must be an integer >= 2, got {population_size!r}")
    if not isinstance(num_selected, int | np.integer) or num_selected < 2:
        raise ValueError(
            f"num_selected (Q) must be an integer in [2, population_size={population_size}], "
            f"got {num_selected!r}"
        )
    if num_selected > population_size:
        raise ValueError(
            f"num_selected (Q) must be in [2, population_size={population_size}], got "
            f"{num_selected}; the paper's 'Q=40, P=20' reads as: sample 40, keep the 20 best"
        )


def _check_alpha(value: Any, name: str = "learning_rate") -> None:
    if callable(value) or isinstance(value, jax.core.Tracer):
        return
    arr = np.asarray(value)
    if arr.shape != () or not np.isfinite(arr) or not 0.0 < float(arr) <= 1.0:
        raise ValueError(f"{name} (alpha) must be a scalar in (0, 1], got {value!r}")


def _check_bounds(lower: Any, upper: Any, num_dims: int) -> tuple[Any, Any]:
    def one(b: Any, name: str) -> Any:
        if b is None:
            return None
        arr = np.broadcast_to(np.asarray(b, np.float32), (num_dims,)) if np.ndim(b) == 0 else (
            np.asarray(b, np.float32)
        )
        if arr.shape != (num_dims,):
            raise ValueError(f"{name} must be a scalar or have shape [{num_dims}], got {arr.shape}")
        return arr

    lo, hi = one(lower, "lower"), one(upper, "upper")
    if lo is not None and hi is not None and not np.all(lo < hi):
        raise ValueError("lower must be strictly below upper in every dimension")
    return lo, hi


def _check_min_std(min_std: float) -> None:
    if not np.isfinite(min_std) or min_std < 0:
        raise ValueError(f"min_std must be a finite number >= 0, got {min_std!r}")


def _prepare_mean_std(mean: Any, std: Any, num_dims: int) -> tuple[jax.Array, jax.Array]:
    """Validates ``mean [D]`` and ``std [D] or []`` and returns float32 arrays of shape [D]."""
    mean = jnp.asarray(mean, jnp.float32)
    if mean.shape != (num_dims,):
        raise ValueError(f"mean must have shape [{num_dims}] (num_dims), got {mean.shape}")
    std = jnp.asarray(std, jnp.float32)
    if std.shape not in ((), (num_dims,)):
        raise ValueError(f"std must be a scalar or have shape [{num_dims}], got {std.shape}")
    if not isinstance(std, jax.core.Tracer):
        s = np.asarray(std)
        if not np.all(np.isfinite(s)) or not np.all(s > 0):
            raise ValueError(f"std must be finite and > 0 in every dimension, got {s}")
    if not isinstance(mean, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(mean))):
        raise ValueError("mean must be finite")
    return mean, jnp.broadcast_to(std, (num_dims,))


def _clip(x: jax.Array, lower: Any, upper: Any) -> jax.Array:
    if lower is None and upper is None:
        return x
    return jnp.clip(x, lower, upper)


def _rank(fitness: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Ranks a generation, failed individuals last.

    Args:
      fitness: ``[P]`` costs; NaN and +-inf mark failures.

    Returns:
      ``order [P]`` int32 indices from best to worst (stable: ties keep the lower index first),
      ``finite [P]`` bool, and ``num_finite []`` int32.
    """
    finite = jnp.isfinite(fitness)
    key = jnp.where(finite, fitness, jnp.inf)
    order = jnp.argsort(key, stable=True)
    return order, finite, jnp.sum(finite).astype(jnp.int32)


def _update_best(
    best_solution: jax.Array, best_fitness: jax.Array, population: jax.Array, fitness: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Keeps the best finite individual seen so far."""
    key = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
    i = jnp.argmin(key)
    better = key[i] < best_fitness
    return (
        jnp.where(better, population[i], best_solution),
        jnp.where(better, key[i], best_fitness).astype(jnp.float32),
    )


def _selected_moments(
    population: jax.Array, order: jax.Array, num_finite: jax.Array, num_selected: int
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Mean and population std (ddof 0) of the Q best finite individuals.

    When fewer than Q individuals are finite, the moments are taken over the finite ones only.

    Returns:
      ``xbar [D]``, ``sd [D]``, and ``(elite [Q, D], weight [Q])`` packed as the third item
      where ``weight`` is 1/n for the n used individuals and 0 for the rest.
    """
    elite = population[order[:num_selected]]  # [Q, D]
    n = jnp.maximum(jnp.minimum(num_finite, num_selected), 1)
    used = (jnp.arange(num_selected) < n).astype(population.dtype)  # [Q]
    w = used / n.astype(population.dtype)
    xbar = jnp.sum(w[:, None] * elite, axis=0)  # [D]
    dev = jnp.where(used[:, None] > 0, elite - xbar, 0.0)  # keeps NaN rows out
    sd = jnp.sqrt(jnp.sum(w[:, None] * dev**2, axis=0))  # [D]
    return xbar, sd, (jnp.where(used[:, None] > 0, elite, 0.0), w)


def _set_lr(opt_state: Any, alpha: jax.Array) -> Any:
    """Returns an ``inject_hyperparams`` state with its learning rate set to ``alpha``."""
    return opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": alpha})


def _keep_if_failed(ok: jax.Array, new: Any, old: Any) -> Any:
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)


def _all_finite(*arrays: jax.Array) -> jax.Array:
    """True when every element of every array is finite (an overflowed update is refused)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays]))


#: Default relative floor on sigma: one float32 ulp of |mu| (2**-23). Below it, float32 samples
#: ``mu + sigma z`` round to ``mu`` itself, so a smaller sigma carries no information; at exactly
#: 0 (alpha = 1 with coinciding selected individuals) a dimension would be frozen forever.
REL_MIN_STD = float(np.finfo(np.float32).eps)
_TINY = float(np.finfo(np.float32).tiny)  # absolute part of the floor, for mu = 0


def _check_rel_min_std(rel_min_std: float) -> None:
    if not np.isfinite(rel_min_std) or not 0 <= rel_min_std < 1:
        raise ValueError(f"rel_min_std must be a finite number in [0, 1), got {rel_min_std!r}")


def _sigma_floor(std: jax.Array, mean: jax.Array, min_std: float, rel_min_std: float
                 ) -> jax.Array:
    """``max(sigma, min_std, rel_min_std |mu|, tiny)``; tiny only when ``rel_min_std > 0``.

    ``mean`` is the mean the generation was sampled from (not the updated one: keeping the new
    mean out of the sigma update leaves XLA's fusion, hence rounding, as without the floor).

    The relative floor binds only where sigma is already below float32 resolution of the mean,
    so eqs. 14 and UMDA's sigma update are exact wherever sigma is not degenerate.
    """
    std = jnp.maximum(std, min_std)
    if rel_min_std > 0:
        std = jnp.maximum(std, jnp.maximum(rel_min_std * jnp.abs(mean), _TINY))
    return std


def _initial_state(mean: jax.Array, std: jax.Array, alpha: jax.Array, opt_state: Any) -> EDAState:
    """Generation 0 of a diagonal-Gaussian EDA: no best seen yet (+inf)."""
    return EDAState(
        mean=mean,
        std=std,
        generation=jnp.zeros((), jnp.int32),
        best_solution=mean,
        best_fitness=jnp.asarray(jnp.inf, jnp.float32),
        alpha=alpha,
        opt_state=opt_state,
    )


def _gaussian_ask(num_dims: int, population_size: int, lower: Any, upper: Any) -> Callable:
    def ask(key: jax.Array, state: Any) -> tuple[jax.Array, Any]:
        """Samples ``population [P, D]`` from N(mean, diag(std^2)), clipped into the bounds."""
        z = jax.random.normal(key, (population_size, num_dims), state.mean.dtype)
        return _clip(state.mean + state.std * z, lower, upper), state

    return jax.jit(ask)


# ----------------------------------------------------------------------------------------------
# PBILc.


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
) -> Strategy:
    """PBILc, the continuous PBIL of Sebag & Ducoulombier (1998), as in Hu, Zhou & Sun.

    Each generation samples P individuals from N(mu, diag(sigma^2)) and then

    * eq. 13: ``mu_i <- (1 - alpha) mu_i + alpha (x_best,i + x_2ndbest,i - x_worst,i)``, where
      best, second best and worst are ranked over the whole sampled population of that
      generation, and "worst" is the worst *finite* individual;
    * eq. 14: ``sigma_i <- (1 - alpha) sigma_i + alpha sqrt((1/Q) sum_j (x^j_i - xbar_i)^2)``
      over the Q best individuals and their own mean ``xbar`` (population std, ddof 0).

    Reading of the paper: it states "Q=40, P=20", which cannot hold with Q selected out of P; we
    read it as *sample 40, keep the 20 best*, i.e. ``population_size=40, num_selected=20``.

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
        order, _, n = _rank(fitness)
        alpha = (
            jnp.asarray(schedule(state.generation), jnp.float32) if schedule is not None
            else state.alpha
        )
        # Eq. 13 as an optax step on g = mu - (x_best + x_2ndbest - x_worst).
        x_best = population[order[0]]
        x_second = population[order[jnp.minimum(1, jnp.maximum(n - 1, 0))]]
        x_worst = population[order[jnp.maximum(n - 1, 0)]]
        target = x_best + x_second - x_worst
        grad = state.mean - target
        opt_state = _set_lr(state.opt_state, alpha) if not custom_opt else state.opt_state
        updates, opt_state = opt.update(grad, opt_state, state.mean)
        mean = _clip(optax.apply_updates(state.mean, updates), lower, upper)
        # Eq. 14 over the Q best (finite) individuals, population std.
        _, sd_q, _ = _selected_moments(population, order, n, num_selected)
        std = _sigma_floor((1.0 - alpha) * state.std + alpha * sd_q, state.mean, min_std,
                           rel_min_std)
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


# ----------------------------------------------------------------------------------------------
# UMDA-c and EMNA-global.


def umda(
    num_dims: int,
    population_size: int,
    num_selected: int,
    learning_rate: float = 1.0,
    lower: Any = None,
    upper: Any = None,
    min_std: float = 0.0,
    rel_min_std: float = REL_MIN_STD,
) -> Strategy:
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
    _check_sizes(num_dims, population_size, num_selected)
    if callable(learning_rate):
        raise ValueError("learning_rate of umda must be a constant in (0, 1]")
    _check_alpha(learning_rate)
    lower, upper = _check_bounds(lower, upper, num_dims)
    _check_min_std(min_std)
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
        order, _, n = _rank(fitness)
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


def emna(
    num_dims: int,
    population_size: int,
    num_selected: int,
    learning_rate: float = 1.0,
    jitter: float = 1e-8,
    lower: Any = None,
    upper: Any = None,
    min_std: float = 0.0,
) -> Strategy:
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
    _check_sizes(num_dims, population_size, num_selected)
    if callable(learning_rate):
        raise ValueError("learning_rate of emna must be a constant in (0, 1]")
    _check_alpha(learning_rate)
    lower, upper = _check_bounds(lower, upper, num_dims)
    _check_min_std(min_std)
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
        order, _, n = _rank(fitness)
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


# ----------------------------------------------------------------------------------------------
# evosax adapter.


def evosax_strategy(
    algorithm: str,
    num_dims: int,
    population_size: int,
    lower: Any = None,
    upper: Any = None,
    **algorithm_kwargs: Any,
) -> Strategy:
    """Wraps an evosax 0.3 strategy behind the common init/ask/tell surface.

    Supported ``algorithm`` names: ``"cma_es"`` (evosax ``CMA_ES``) and ``"ga"`` (evosax
    ``SimpleGA``). NaN/+-inf costs are mapped to +inf before evosax sees them (evosax minimizes),
    and a generation with no finite cost leaves the evosax state unchanged. Samples are clipped
    into the bounds and the clipped population is what evosax is told about.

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
        if is_cma:
            s0 = jnp.mean(std)
            params = es.default_params.replace(std_init=s0)
            inner = es.init(key, mean, params)
            inner = inner.replace(C=jnp.diag((std / s0) ** 2))
        else:
            params = es.default_params
            pop0 = mean + std * jax.random.normal(key, (population_size, num_dims))
            inner = es.init(key, _clip(pop0, lower, upper), jnp.full((population_size,), jnp.inf),
                            params)
            inner = inner.replace(std=std, best_solution=mean)
        m, s = _report(inner)
        return EvosaxState(mean=m, std=s, generation=jnp.zeros((), jnp.int32),
                           best_solution=mean, best_fitness=jnp.asarray(jnp.inf, jnp.float32),
                           inner=inner, params=params)

    @jax.jit
    def ask(key: jax.Array, state: EvosaxState) -> tuple[jax.Array, EvosaxState]:
        """Returns ``population [P, D]`` from evosax's ask, clipped into the bounds."""
        population, inner = es.ask(key, state.inner, state.params)
        # The evosax key is derived from ``key`` and the population so tell needs no key.
        m, s = _report(inner)
        return _clip(population, lower, upper), state.replace(inner=inner, mean=m, std=s)

    @jax.jit
    def tell(state: EvosaxState, population: jax.Array, fitness: jax.Array) -> EvosaxState:
        """Passes the generation to evosax's tell; fitness ``[P]`` is a cost."""
        clean = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
        key = jax.random.fold_in(jax.random.key(0), state.generation)  # unused by CMA-ES/GA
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


def _cma_es(num_dims: int, population_size: int, **kwargs: Any) -> Strategy:
    """evosax CMA-ES behind the common surface; see :func:`evosax_strategy`."""
    return evosax_strategy("cma_es", num_dims, population_size, **kwargs)


def _ga(num_dims: int, population_size: int, **kwargs: Any) -> Strategy:
    """evosax SimpleGA behind the common surface; see :func:`evosax_strategy`."""
    return evosax_strategy("ga", num_dims, population_size, **kwargs)


STRATEGIES: dict[str, Callable[..., Strategy]] = {
    "pbilc": pbilc,
    "umda": umda,
    "emna": emna,
    "cma_es": _cma_es,
    "ga": _ga,
}


def make_strategy(name: str, **kwargs: Any) -> Strategy:
    """Builds a registered strategy by name.

    Args:
      name: a key of :data:`STRATEGIES` (``pbilc``, ``umda``, ``emna``, ``cma_es``, ``ga``).
      **kwargs: passed to the factory (``num_dims``, ``population_size``, ...). The evosax
        strategies take no ``num_selected``; it is dropped for them when given.

    Returns:
      The :class:`Strategy`.
    """
    if name not in STRATEGIES:
        raise ValueError(f"name must be one of {sorted(STRATEGIES)}, got {name!r}")
    if name in ("cma_es", "ga"):
        kwargs.pop("num_selected", None)
        kwargs.pop("learning_rate", None)
        kwargs.pop("min_std", None)
    if name not in ("pbilc", "umda"):
        kwargs.pop("rel_min_std", None)
    return STRATEGIES[name](**kwargs)
