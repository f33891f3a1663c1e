"""The surface every strategy shares: :class:`Strategy` and its typed parts (:class:`InitFn`,
:class:`AskFn`, :class:`TellFn`, :class:`StrategyState`), the diagonal-Gaussian state, ranking
with failures last, the moments of the Q best, validation and the sigma floor.

Nothing here is specific to one algorithm; each algorithm's module builds on these helpers.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, NamedTuple, Protocol, TypeVar, runtime_checkable

import chex
import jax
import jax.numpy as jnp
import numpy as np

ScalarOrSchedule = float | Callable[[jax.Array], jax.Array]


@runtime_checkable
class StrategyState(Protocol):
    """What every strategy's state holds, whatever else it carries (:class:`EDAState`,
    :class:`~edagait_jax.eda.EMNAState`, :class:`~edagait_jax.eda.EvosaxState`).

    A structural type: the states are frozen pytrees of their own (their fields and field order
    are what checkpoints store), and this protocol names the fields the loop, the sweeps, the
    confirmation and the run files read. Under ``vmap`` each field gains a leading run axis.
    """

    @property
    def mean(self) -> jax.Array:  # [D] mean of the sampling distribution
        ...

    @property
    def std(self) -> jax.Array:  # [D] per-dimension standard deviation of the sampling
        ...

    @property
    def generation(self) -> jax.Array:  # [] int32, number of tell() calls so far
        ...

    @property
    def best_solution(self) -> jax.Array:  # [D] best finite individual seen (mean at init)
        ...

    @property
    def best_fitness(self) -> jax.Array:  # [] float32, its cost; +inf until a finite one
        ...


S = TypeVar("S", bound=StrategyState)
S_co = TypeVar("S_co", bound=StrategyState, covariant=True)


class InitFn(Protocol[S_co]):
    """``init(key, mean [D], std [D] or scalar, learning_rate=None) -> state``.

    ``learning_rate`` overrides the factory's alpha (traced, so runs vmap over it) where the
    registry says ``traced_alpha``; the other strategies refuse it.
    """

    def __call__(self, key: jax.Array, mean: Any, std: Any,
                 learning_rate: Any = None) -> S_co: ...


class AskFn(Protocol[S]):
    """``ask(key, state) -> (population [P, D], state)``."""

    def __call__(self, key: jax.Array, state: S) -> tuple[jax.Array, S]: ...


class TellFn(Protocol[S]):
    """``tell(state, population [P, D], fitness [P]) -> state``; fitness is a cost (lower is
    better; NaN and +-inf are failures)."""

    def __call__(self, state: S, population: jax.Array, fitness: jax.Array) -> S: ...


class Strategy(NamedTuple, Generic[S]):
    """An EDA as a tuple of pure functions plus static facts; ``Strategy[EDAState]`` names the
    state type of its functions.

    Attributes:
      init: ``init(key, mean [D], std [D] or scalar, learning_rate=None) -> state``.
      ask: ``ask(key, state) -> (population [P, D], state)``.
      tell: ``tell(state, population [P, D], fitness [P]) -> state``; fitness is a cost.
      name: registry name of the strategy.
      num_dims: D, the length of a decision vector.
      population_size: P, the number of individuals sampled per generation.
    """

    init: InitFn[S]
    ask: AskFn[S]
    tell: TellFn[S]
    name: str
    num_dims: int
    population_size: int


@chex.dataclass(frozen=True)
class EDAState:
    """State of a diagonal-Gaussian EDA (PBILc, UMDA-c); a :class:`StrategyState`."""

    mean: jax.Array  # [D] mu, the mean of the sampling distribution
    std: jax.Array  # [D] sigma, the per-dimension standard deviation
    generation: jax.Array  # [] int32, number of tell() calls so far
    best_solution: jax.Array  # [D] best finite individual seen so far (mean at init)
    best_fitness: jax.Array  # [] float32, its cost; +inf until a finite cost is seen
    alpha: jax.Array  # [] float32, learning rate used at the last tell (or the constant one)
    opt_state: Any  # optax state of the mean optimizer (eq. 13); EmptyState for UMDA-c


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


def rank(fitness: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Ranks a generation, failed individuals last (NaN and +-inf rank after every finite cost).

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



def _check_constant_alpha_args(name: str, num_dims: int, population_size: int,
                               num_selected: int, learning_rate: Any, lower: Any, upper: Any,
                               min_std: float) -> tuple[Any, Any]:
    """The argument checks of a strategy whose alpha is a constant; returns checked bounds."""
    _check_sizes(num_dims, population_size, num_selected)
    if callable(learning_rate):
        raise ValueError(f"learning_rate of {name} must be a constant in (0, 1]")
    _check_alpha(learning_rate)
    lower, upper = _check_bounds(lower, upper, num_dims)
    _check_min_std(min_std)
    return lower, upper
