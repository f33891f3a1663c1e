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

from edagait_jax.eda import STRATEGY_INFO, Strategy
from edagait_jax.optimize import generation_metrics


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
):
    """Run ``len(seeds)`` independent EDA runs, run r with ``seeds[r]`` and ``learning_rates[r]``.

    Args:
      objective: host function ``x [N, D]`` (numpy) -> ``fitness [N]`` or ``(fitness, aux)``.
      strategy: a registered EDA whose runs vmap (``STRATEGY_INFO[name].vmappable``).
      seeds, learning_rates: one entry per run (equal lengths). The learning rates reach
        ``init`` where alpha is traced (``STRATEGY_INFO[name].traced_alpha``: pbilc, umda,
        emna); a strategy without one (cma_es, ga) ignores them, as its lone runs do.
      mean, std: the shared initial distribution.
      num_generations: generations of every run.
      callback: called as ``callback(generation, best_so_far [R])`` after each generation.
      on_records: called after each generation with one record per run, the dict of host
        scalars :func:`edagait_jax.optimize.optimize` hands its callback
        (:func:`~edagait_jax.optimize.generation_metrics` of that run, ``aux_<name>`` of its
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
    if len(seeds) != len(learning_rates) or not seeds:
        raise ValueError("seeds and learning_rates must be non-empty and of equal length")
    info = STRATEGY_INFO.get(strategy.name)
    if info is None or not info.vmappable:
        vmappable = sorted(n for n, i in STRATEGY_INFO.items() if i.vmappable)
        raise ValueError(f"strategy {strategy.name!r} does not vmap; use one of {vmappable}")
    t0 = time.perf_counter()
    r, p, d = len(seeds), strategy.population_size, strategy.num_dims
    keys = jnp.stack([jax.random.key(int(s)) for s in seeds])
    split = jax.jit(jax.vmap(jax.random.split))
    both = split(keys)
    key_init, keys = both[:, 0], both[:, 1]
    alphas = jnp.asarray(learning_rates, jnp.float32)
    if stds is not None:
        if len(stds) != len(seeds):
            raise ValueError("stds must have one entry per run")
        run_std = jnp.asarray(stds, jnp.float32)
    else:
        run_std = jnp.broadcast_to(jnp.asarray(std, jnp.float32),
                                   (len(seeds),) + jnp.shape(std))
    if info.traced_alpha:
        states = jax.vmap(lambda k, a, s: strategy.init(k, mean, s, learning_rate=a))(
            key_init, alphas, run_std)
    else:
        states = jax.vmap(lambda k, s: strategy.init(k, mean, s))(key_init, run_std)
    ask = jax.jit(jax.vmap(strategy.ask))
    tell = jax.jit(jax.vmap(strategy.tell))
    metrics_fn = jax.jit(jax.vmap(generation_metrics))
    history = []
    for g in range(num_generations):
        both = split(keys)
        keys, key_ask = both[:, 0], both[:, 1]
        population, states = ask(key_ask, states)
        x = np.asarray(population).reshape(r * p, d)
        if getattr(objective, "takes_best_so_far", False):  # long-replay confirmation per run
            out = objective(x, best_so_far=np.asarray(states.best_fitness))
        else:
            out = objective(x)
        fitness, aux = (out[0], dict(out[1])) if isinstance(out, tuple) else (out, {})
        fitness = jnp.asarray(np.asarray(fitness, np.float32).reshape(r, p))
        states = tell(states, population, fitness)
        best = np.asarray(states.best_fitness)
        history.append(best)
        if callback is not None:
            callback(g + 1, best)
        if on_records is not None:
            aux = {k: jnp.asarray(np.asarray(v).reshape(r, p)) for k, v in aux.items()}
            metrics = jax.device_get(metrics_fn(states, population, fitness, aux))
            elapsed = time.perf_counter() - t0
            on_records([{**{k: np.asarray(v)[i].item() for k, v in metrics.items()},
                         "elapsed": elapsed} for i in range(r)])
    return states, np.asarray(history)
