"""Many EDA runs at once: ``vmap`` over runs (seeds x learning rates), one batched evaluation.

Each generation, the R runs' populations ``[R, P, D]`` are flattened into one ``[R * P, D]``
batch for the objective (so a native backend gets one large, well-threaded batch and MJX one large
vmap), and ``ask`` / ``tell`` are vmapped over the runs with the learning rate a traced value in
each run's state: no recompile per learning rate. Which strategies qualify is the registry's word
(:data:`edagait_jax.eda.STRATEGY_INFO`: ``vmappable``, ``traced_alpha``).

Keys follow :func:`edagait_jax.optimize.optimize` exactly (``key_init, key = split(key)``, then
``key, key_ask = split(key)`` each generation), so run r of a sweep samples the same populations
as the same seed run alone; their fitness agrees up to the float32 noise of evaluating a gait in a
different batch (the native physics itself is per gait and identical).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.eda import STRATEGY_INFO, Strategy, StrategyState
from edagait_jax.loop import DeclaredObjective, generation_metrics, takes_best_so_far


class RunGroup:
    """The R runs of one strategy, vmapped: ``ask`` gives their ``[R * P, D]`` populations as one
    numpy batch, ``tell`` takes its ``[R * P]`` fitness. :func:`vmapped_runs` drives one group,
    :func:`vmapped_groups` several (different strategies) with one objective call a generation.

    Args are those of :func:`vmapped_runs`. Raises ValueError as it does.
    """

    def __init__(self, strategy: Strategy, seeds: Sequence[int], learning_rates: Sequence[float],
                 mean: Any, std: Any, stds: Sequence[float] | None = None):
        if len(seeds) != len(learning_rates) or not seeds:
            raise ValueError("seeds and learning_rates must be non-empty and of equal length")
        info = STRATEGY_INFO.get(strategy.name)
        if info is None or not info.vmappable:
            vmappable = sorted(n for n, i in STRATEGY_INFO.items() if i.vmappable)
            raise ValueError(f"strategy {strategy.name!r} does not vmap; use one of {vmappable}")
        self.strategy = strategy
        self.runs, self.population = len(seeds), strategy.population_size
        self.num_dims = strategy.num_dims
        keys = jnp.stack([jax.random.key(int(s)) for s in seeds])
        self._split = jax.jit(jax.vmap(jax.random.split))
        both = self._split(keys)
        key_init, self._keys = both[:, 0], both[:, 1]
        alphas = jnp.asarray(learning_rates, jnp.float32)
        if stds is not None:
            if len(stds) != len(seeds):
                raise ValueError("stds must have one entry per run")
            run_std = jnp.asarray(stds, jnp.float32)
        else:
            run_std = jnp.broadcast_to(jnp.asarray(std, jnp.float32),
                                       (len(seeds),) + jnp.shape(std))
        self.states: StrategyState  # every run's, with a leading run axis [R, ...]
        if info.traced_alpha:
            self.states = jax.vmap(lambda k, a, s: strategy.init(k, mean, s, learning_rate=a))(
                key_init, alphas, run_std)
        else:
            self.states = jax.vmap(lambda k, s: strategy.init(k, mean, s))(key_init, run_std)
        self._ask = jax.jit(jax.vmap(strategy.ask))
        self._tell = jax.jit(jax.vmap(strategy.tell))
        self.population_batch = None  # the last ``ask``'s ``[R, P, D]`` (a jax array)

    @property
    def best_fitness(self) -> np.ndarray:
        """Every run's best-so-far fitness ``[R]``."""
        return np.asarray(self.states.best_fitness)

    @property
    def best_solution(self) -> np.ndarray:
        """Every run's best-so-far gait ``[R, D]``."""
        return np.asarray(self.states.best_solution)

    def ask(self) -> np.ndarray:
        both = self._split(self._keys)
        self._keys, key_ask = both[:, 0], both[:, 1]
        self.population_batch, self.states = self._ask(key_ask, self.states)
        return np.asarray(self.population_batch).reshape(self.runs * self.population,
                                                          self.num_dims)

    def tell(self, fitness: np.ndarray) -> jax.Array:
        """Hand the fitness ``[R * P]`` of the last ``ask``; returns it as ``[R, P]``."""
        f = jnp.asarray(np.asarray(fitness, np.float32).reshape(self.runs, self.population))
        self.states = self._tell(self.states, self.population_batch, f)
        return f


def _prepare(objective, population_size: int) -> None:
    if isinstance(objective, DeclaredObjective):
        objective.prepare(population_size)


def _evaluate(objective, x, best_so_far):
    if takes_best_so_far(objective):  # long-replay confirmation per run
        out = objective(x, best_so_far=best_so_far)
    else:
        out = objective(x)
    return (out[0], dict(out[1])) if isinstance(out, tuple) else (out, {})


def vmapped_runs(
    objective: Callable[[np.ndarray], Any],
    strategy: Strategy,
    seeds: Sequence[int],
    learning_rates: Sequence[float],
    mean: Any,
    std: Any,
    num_generations: int,
    callback: Callable[[int, np.ndarray], Any] | None = None,
    *,
    on_records: Callable[[list[dict[str, Any]]], Any] | None = None,
    stds: Sequence[float] | None = None,
) -> tuple[StrategyState, np.ndarray]:
    """Run ``len(seeds)`` independent EDA runs, run r with ``seeds[r]`` and ``learning_rates[r]``.

    Args:
      objective: host function ``x [N, D]`` (numpy) -> ``fitness [N]`` or ``(fitness, aux)``.
      strategy: a registered EDA whose runs vmap (``STRATEGY_INFO[name].vmappable``).
      seeds: one seed per run.
      learning_rates: one learning rate per run (as many as ``seeds``). They reach ``init``
        where alpha is traced (``STRATEGY_INFO[name].traced_alpha``: pbilc, umda, emna); a
        strategy without one (cma_es, ga) ignores them, as its lone runs do.
      mean: the shared initial mean.
      std: the shared initial std.
      num_generations: generations of every run.
      callback: called as ``callback(generation, best_so_far [R])`` after each generation.
      on_records: called after each generation with one record per run, the dict of host
        scalars :func:`edagait_jax.optimize.optimize` hands its callback
        (:func:`~edagait_jax.loop.generation_metrics` of that run, ``aux_<name>`` of its
        generation's best gait, and ``elapsed``: seconds since this call started, the time of
        the whole vmapped program and so the same for every run).
      stds: optional initial std of each run (one scalar per run, replacing ``std``), so
        runs of different sigma0 share one program.

    Returns:
      ``(states, best_history [G, R])``: the final states (a pytree with a leading run axis) and
      every run's best-so-far cost per generation.

    Raises:
      ValueError: on unequal or empty ``seeds`` / ``learning_rates``, or a strategy that is not
        registered as vmappable.
    """
    t0 = time.perf_counter()
    group = RunGroup(strategy, seeds, learning_rates, mean, std, stds)
    r, p = group.runs, group.population
    _prepare(objective, r * p)
    metrics_fn = jax.jit(jax.vmap(generation_metrics))
    history = []
    for g in range(num_generations):
        x = group.ask()
        fitness, aux = _evaluate(objective, x, group.best_fitness)
        fitness = group.tell(fitness)
        best = group.best_fitness
        history.append(best)
        if callback is not None:
            callback(g + 1, best)
        if on_records is not None:
            aux = {k: jnp.asarray(np.asarray(v).reshape(r, p)) for k, v in aux.items()}
            metrics = jax.device_get(metrics_fn(group.states, group.population_batch, fitness,
                                                aux))
            elapsed = time.perf_counter() - t0
            on_records([{**{k: np.asarray(v)[i].item() for k, v in metrics.items()},
                         "elapsed": elapsed} for i in range(r)])
    return group.states, np.asarray(history)


def vmapped_groups(
    objective: Callable[..., Any],
    groups: Sequence[Any],
    num_generations: int,
    callback: Callable[[int, list[np.ndarray]], Any] | None = None,
) -> list[np.ndarray]:
    """Run several groups of runs (e.g. one :class:`RunGroup` per strategy) side by side: each
    generation every group asks, the populations of all runs of all groups are evaluated as one
    batch (one objective call: one MJX program, or one threaded native batch), and each group is
    told its share. A group needs ``runs``, ``population``, ``best_fitness`` ``[runs]``, ``ask()
    -> [runs * population, D]`` and ``tell(fitness [runs * population])`` (a :class:`RunGroup`,
    or a host-side method such as a random search with the same four).

    Every group must have the same population P (the objective's long-replay confirmation splits
    the batch into runs of P rows). A group's runs sample and are told exactly as they would be
    in their own :func:`vmapped_runs`; only the batch their gaits are evaluated in differs.

    Returns:
      Every group's best-so-far history ``[G, R_group]``, in the order of ``groups``.

    Raises:
      ValueError: on no groups or unequal populations.
    """
    if not groups:
        raise ValueError("vmapped_groups needs at least one group")
    pops = {int(grp.population) for grp in groups}
    if len(pops) != 1:
        raise ValueError(f"every group must have the same population; got {sorted(pops)}")
    sizes = [grp.runs * grp.population for grp in groups]
    _prepare(objective, sum(sizes))
    cuts = np.cumsum(sizes)[:-1]
    histories: list[list[np.ndarray]] = [[] for _ in groups]
    for g in range(num_generations):
        x = np.concatenate([grp.ask() for grp in groups])
        best = np.concatenate([np.asarray(grp.best_fitness, np.float64) for grp in groups])
        fitness, _ = _evaluate(objective, x, best)
        for grp, f, h in zip(groups, np.split(np.asarray(fitness), cuts), histories, strict=True):
            grp.tell(f)
            h.append(np.asarray(grp.best_fitness))
        if callback is not None:
            callback(g + 1, [h[-1] for h in histories])
    return [np.asarray(h) for h in histories]
