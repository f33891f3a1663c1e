"""The generation step of every search loop: ask -> evaluate -> tell, and the objective contract.

* :func:`make_step` jits one generation for a JAX objective; :func:`run_scan` runs a whole run
  as one ``lax.scan`` (pure, so it vmaps over keys and learning rates);
* the objective contract: a plain function is a JAX objective ``[P, D] -> [P]`` (or ``([P],
  aux)`` with ``aux`` a dict of ``[P]`` arrays); an objective that declares otherwise
  (:class:`DeclaredObjective`: a problem, a confirmed objective, a :class:`HostObjective`)
  says whether it runs on the host between the jitted ask and tell, whether it takes the run's
  best so far, and is prepared once before the first generation;
* :func:`generation_metrics`, the per-generation record both drivers keep
  (:func:`edagait_jax.optimize.optimize`, :mod:`edagait_jax.sweep`).

Keys: the carry holds one key; each generation splits it as
``key, key_ask = jax.random.split(key)``, so a resumed run continues the same stream.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.eda import Strategy, StrategyState
from edagait_jax.objective.bands import INFEASIBLE

__all__ = ["Carry", "DeclaredObjective", "HostObjective", "HostObjectiveWarning", "Objective",
           "auto_step", "generation_metrics", "host_step", "is_host_objective", "jitted_step",
           "make_step", "run_scan", "takes_best_so_far"]

Objective = Callable[[Any], Any]
#: What the loop carries from one generation to the next: the strategy state and the key.
Carry = tuple[StrategyState, jax.Array]


@runtime_checkable
class DeclaredObjective(Protocol):
    """An objective that says how it is to be called (the contract :func:`optimize` and
    :func:`~edagait_jax.sweep.vmapped_runs` rely on; a plain function declares nothing and is
    traced, falling back to the host once if it cannot be).

    Attributes:
      host: True: called on the host between the jitted ask and tell (numpy ``[P, D]`` in,
        ``[P]`` or ``([P], aux)`` out: native MuJoCo, the long replay); False: a JAX function,
        traced into the jitted generation.
      takes_best_so_far: called as ``objective(x, best_so_far=b)`` (``b`` the run's best
        fitness, a scalar, or ``[R]`` for R stacked runs).
    """

    host: bool
    takes_best_so_far: bool

    def prepare(self, population_size: int) -> None:
        """One-time setup before the first generation (e.g. the normalization reference of
        eq. 12, which needs a concrete simulation)."""

    def __call__(self, x, *args, **kwargs) -> Any: ...


@dataclasses.dataclass(frozen=True)
class HostObjective:
    """A host function ``fn(x [P, D] numpy) -> [P] | ([P], aux)`` declared as such: wrap a
    numpy objective in it to run it between the jitted ask and tell without a trace attempt.
    ``takes_best_so_far``: ``fn(x, best_so_far=b)``."""

    fn: Callable[..., Any]
    takes_best_so_far: bool = False
    host: bool = dataclasses.field(default=True, init=False)

    def prepare(self, population_size: int) -> None:
        del population_size

    def __call__(self, x, **kwargs):
        return self.fn(x, **kwargs)


class HostObjectiveWarning(UserWarning):
    """``jit_objective="auto"`` found an objective it could not trace and calls it on the host."""


def _split_output(out: Any) -> tuple[Any, dict[str, Any]]:
    if isinstance(out, tuple):
        fitness, aux = out
        return fitness, dict(aux)
    return out, {}


def generation_metrics(
    state: StrategyState, population: jax.Array, fitness: jax.Array, aux: dict[str, jax.Array]
) -> dict[str, jax.Array]:
    """Per-generation metrics, computed after ``tell``.

    Args:
      state: the state after ``tell``.
      population: ``[P, D]`` this generation's individuals.
      fitness: ``[P]`` their costs.
      aux: dict of ``[P]`` auxiliary values.

    Returns:
      Dict of scalars: ``generation``, ``evaluations`` (cumulative), ``best_cost`` (this
      generation, +inf if none finite), ``best_so_far``, ``mean_cost`` (over finite costs, NaN if
      none), ``mean_sigma``, ``num_failed`` (non-finite costs), ``num_feasible`` and
      ``num_infeasible`` (costs below and not below ``INFEASIBLE``, the feasibility-first rule
      of :mod:`edagait_jax.objective.cost`; a non-finite cost counts as infeasible, so the two
      add up to P) and ``aux_<name>`` of the generation's best.
    """
    finite = jnp.isfinite(fitness)
    num_feasible = jnp.sum(fitness < INFEASIBLE)
    ranked = jnp.where(finite, fitness, jnp.inf)
    i = jnp.argmin(ranked)
    n = jnp.sum(finite)
    mean_cost = jnp.where(n > 0, jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(n, 1),
                          jnp.nan)
    metrics = {
        "generation": state.generation,
        "evaluations": state.generation * population.shape[0],
        "best_cost": ranked[i],
        "best_so_far": state.best_fitness,
        "mean_cost": mean_cost,
        "mean_sigma": jnp.mean(state.std),
        "num_failed": population.shape[0] - n,
        "num_feasible": num_feasible,
        "num_infeasible": population.shape[0] - num_feasible,
    }
    for name, value in aux.items():
        metrics[f"aux_{name}"] = jnp.asarray(value)[i]
    return metrics


def _step_fn(strategy: Strategy, objective: Objective) -> Callable:
    def step(carry: Carry) -> tuple[Carry, dict[str, jax.Array]]:
        state, key = carry
        key, key_ask = jax.random.split(key)
        population, state = strategy.ask(key_ask, state)
        fitness, aux = _split_output(objective(population))
        state = strategy.tell(state, population, fitness)
        return (state, key), generation_metrics(state, population, fitness, aux)

    return step


def make_step(strategy: Strategy, objective: Objective) -> Callable:
    """Builds the jitted generation step for a JAX objective.

    Args:
      strategy: an EDA from :mod:`edagait_jax.eda`.
      objective: JAX function ``[P, D] -> [P]`` or ``-> ([P], aux)``.

    Returns:
      ``step(carry) -> (carry, metrics)`` with ``carry = (state, key)``.
    """
    return jax.jit(_step_fn(strategy, objective))


@functools.lru_cache(maxsize=16)
def _cached_step(strategy: Strategy, objective: Objective) -> Callable:
    return make_step(strategy, objective)


def jitted_step(strategy: Strategy, objective: Objective) -> Callable:
    """:func:`make_step`, reused across calls with the same strategy and objective (a resume in
    the same process then compiles nothing new)."""
    try:
        return _cached_step(strategy, objective)
    except TypeError:  # unhashable strategy or objective
        return make_step(strategy, objective)


def run_scan(
    strategy: Strategy,
    objective: Objective,
    key: jax.Array,
    mean: Any,
    std: Any,
    num_generations: int,
    learning_rate: Any = None,
) -> tuple[StrategyState, dict[str, jax.Array]]:
    """Runs ``num_generations`` generations as one ``lax.scan``; pure and vmappable.

    ``jax.vmap(lambda k, a: run_scan(s, f, k, m, sd, G, learning_rate=a))(keys, alphas)`` runs
    a grid of seeds and learning rates in one call.

    Args:
      strategy: an EDA.
      objective: JAX objective ``[P, D] -> [P]`` (or with aux).
      key: PRNG key; split into an init key and the carried key.
      mean: ``[D]`` initial mean.
      std: ``[D]`` or scalar initial std.
      num_generations: static number of generations.
      learning_rate: optional (traced) alpha overriding the strategy's constant.

    Returns:
      ``(final_state, metrics)`` with each metric stacked to ``[G]``.
    """
    key_init, key_run = jax.random.split(key)
    kwargs = {} if learning_rate is None else {"learning_rate": learning_rate}
    state = strategy.init(key_init, mean, std, **kwargs)
    step = _step_fn(strategy, objective)
    (state, _), metrics = jax.lax.scan(lambda c, _: step(c), (state, key_run), None,
                                       length=num_generations)
    return state, metrics


_UNTRACEABLE = (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError,
                jax.errors.TracerIntegerConversionError)


def is_host_objective(objective: Objective) -> bool | None:
    """Whether ``objective`` is a host function (numpy in, numpy out), as it declares
    (:class:`DeclaredObjective`: a :class:`~edagait_jax.problem.BipedProblem` on native MuJoCo,
    a :class:`~edagait_jax.confirm.ConfirmedObjective`, a :class:`HostObjective`); None for a
    plain function, which declares nothing."""
    if isinstance(objective, DeclaredObjective):
        return bool(objective.host)
    return None


def takes_best_so_far(objective: Objective) -> bool:
    """Whether ``objective`` declares that it takes the run's ``best_so_far``."""
    return isinstance(objective, DeclaredObjective) and bool(objective.takes_best_so_far)


def host_step(strategy: Strategy, objective: Objective) -> Callable:
    """The generation step with the objective called on the host between jitted ask and tell."""
    metrics_fn = jax.jit(generation_metrics)
    split = jax.jit(jax.random.split)

    def step(carry):
        state, key = carry
        key, key_ask = split(key)
        population, state = strategy.ask(key_ask, state)
        if takes_best_so_far(objective):  # e.g. ConfirmedObjective
            out = objective(np.asarray(population), best_so_far=np.asarray(state.best_fitness))
        else:
            out = objective(np.asarray(population))
        fitness, aux = _split_output(out)
        fitness = jnp.asarray(fitness, jnp.float32)
        aux = {k: jnp.asarray(v) for k, v in aux.items()}
        state = strategy.tell(state, population, fitness)
        return (state, key), metrics_fn(state, population, fitness, aux)

    return step


def auto_step(strategy: Strategy, objective: Objective) -> Callable:
    """The jitted step, falling back once to :func:`host_step` (with a one-line warning) when
    the objective cannot be traced; the failed trace consumed nothing of the carry."""
    current = [jitted_step(strategy, objective)]
    tried = [False]

    def step(carry):
        if tried[0]:
            return current[0](carry)
        try:
            out = current[0](carry)
        except _UNTRACEABLE as e:
            name = getattr(objective, "__qualname__", type(objective).__name__)
            warnings.warn(f"the objective {name} cannot be traced by JAX "
                          f"({type(e).__name__}); it is called on the host between the jitted "
                          f"ask and tell instead (pass jit_objective=False to say so)",
                          HostObjectiveWarning, stacklevel=3)
            current[0] = host_step(strategy, objective)
            out = current[0](carry)
        tried[0] = True
        return out

    return step
