"""The optimization loop over any batched objective ``[P, D] -> [P]``, with checkpoint/resume.

Two drivers share one generation step (ask -> evaluate -> tell):

* :func:`run_scan` runs a whole run as one ``lax.scan`` for a JAX objective; it is pure, so it
  can be vmapped over keys and learning rates.
* :func:`optimize` is the eager driver: a Python loop over jitted steps, with a tqdm progress
  bar, a metrics history, and periodic checkpoints of the complete state through the
  :class:`~edagait_jax.checkpoint.CheckpointStore` of ``run_dir``. With
  ``jit_objective=False`` the objective is a host function (numpy ``[P, D]`` -> numpy
  ``[P]``), e.g. a native MuJoCo backend. :func:`resume` continues a stopped run and ends bit
  for bit where the straight run ends.

Keys: the carry holds one key; each generation splits it as
``key, key_ask = jax.random.split(key)``, so a resumed run continues the same stream.

Checkpoints (atomic saves, sha256 manifests, the choice of the checkpoint to resume from,
quarantine of corrupt ones) live in :mod:`edagait_jax.checkpoint`; this module does no file
I/O of its own. Its checkpoint names are re-exported here for older imports.

An objective returns ``fitness [P]`` (a cost) or ``(fitness [P], aux)`` with ``aux`` a dict of
``[P]`` arrays; the history records the aux values of the generation's best individual.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.checkpoint import (  # re-exported: older imports name them here
    CHECKPOINTS_DIR,
    MANIFEST_FILE,
    QUARANTINE_DIR,
    CheckpointError,
    CheckpointStore,
    CorruptCheckpointWarning,
    checkpoint_steps,
    verify_checkpoint,
    write_manifest,
)
from edagait_jax.eda import Strategy
from edagait_jax.objective.cost import INFEASIBLE

if TYPE_CHECKING:  # annotations only: the loop itself touches no path
    from pathlib import Path

__all__ = [
    "CHECKPOINTS_DIR",
    "MANIFEST_FILE",
    "QUARANTINE_DIR",
    "CheckpointError",
    "CorruptCheckpointWarning",
    "OptimizeResult",
    "checkpoint_steps",
    "generation_metrics",
    "make_step",
    "optimize",
    "resume",
    "run_scan",
    "verify_checkpoint",
    "write_manifest",
]

Objective = Callable[[Any], Any]


@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """What :func:`optimize` returns.

    Attributes:
      state: final strategy state.
      key: final carried PRNG key (typed key).
      history: dict of numpy arrays ``[G]``, one entry per metric (generations 1..G).
      records: the same history as a list of per-generation dicts of Python scalars.
      wall_time: seconds spent in this call (excluding time before a resume).
      run_dir: the run directory, or None.
    """

    state: Any
    key: jax.Array
    history: dict[str, np.ndarray]
    records: list[dict[str, Any]]
    wall_time: float
    run_dir: Path | None


def _split_output(out: Any) -> tuple[Any, dict[str, Any]]:
    if isinstance(out, tuple):
        fitness, aux = out
        return fitness, dict(aux)
    return out, {}


def generation_metrics(
    state: Any, population: jax.Array, fitness: jax.Array, aux: dict[str, jax.Array]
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
    def step(carry: tuple[Any, jax.Array]) -> tuple[tuple[Any, jax.Array], dict[str, jax.Array]]:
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


def _jitted_step(strategy: Strategy, objective: Objective) -> Callable:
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
) -> tuple[Any, dict[str, jax.Array]]:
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


# ----------------------------------------------------------------------------------------------
# Eager driver with checkpoints.


def _as_typed_key(key: Any) -> jax.Array:
    if jnp.issubdtype(jnp.asarray(key).dtype if not _is_typed(key) else key.dtype,
                      jax.dtypes.prng_key):
        return key
    return jax.random.wrap_key_data(jnp.asarray(key, jnp.uint32))


def _is_typed(key: Any) -> bool:
    return isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key)


def _records_to_history(records: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Records as arrays; a metric missing from some records (restored from a checkpoint
    written before the metric existed) is NaN there."""
    if not records:
        return {}
    keys = list(dict.fromkeys(k for r in records for k in r))
    return {k: np.asarray([r.get(k, np.nan) for r in records]) for k in keys}


def _history_to_records(history: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    if not history:
        return []
    n = len(next(iter(history.values())))
    return [{k: v[i].item() for k, v in history.items()} for i in range(n)]


def optimize(
    objective: Objective,
    strategy: Strategy,
    key: jax.Array,
    mean: Any,
    std: Any,
    num_generations: int,
    *,
    run_dir: str | Path | None = None,
    checkpoint_every: int = 10,
    progress: bool = True,
    jit_objective: bool = True,
    callback: Callable[[dict[str, Any]], Any] | None = None,
    resume: bool = False,
    learning_rate: Any = None,
) -> OptimizeResult:
    """Runs the EDA eagerly, one jitted generation at a time.

    Args:
      objective: JAX objective ``[P, D] -> [P]`` (or ``-> ([P], aux)``) when
        ``jit_objective=True``; otherwise a host function taking numpy ``[P, D]`` and returning
        numpy ``[P]`` (or ``([P], aux)``).
      strategy: an EDA.
      key: PRNG key (typed or raw uint32). Split once into an init key and the carried key.
      mean: ``[D]`` initial mean (ignored when resuming from a checkpoint).
      std: ``[D]`` or scalar initial std (ignored when resuming).
      num_generations: total number of generations of the run (not "more generations").
      run_dir: directory for checkpoints (``RUN_DIR/checkpoints/<generation>/``); None for none.
      checkpoint_every: save every this many generations (and always at the end).
      progress: show a tqdm bar (generation, best cost, mean sigma, evaluations/s).
      jit_objective: whether the objective is a JAX function to jit with ask/tell.
      callback: called with each generation's metrics dict (host scalars).
      resume: restore the newest valid checkpoint in ``run_dir`` first, if any (a corrupt newer
        one is reported, moved aside to ``RUN_DIR/checkpoints.corrupt/`` and recomputed).
        Without ``resume``, a ``run_dir`` that already holds checkpoints is refused.
      learning_rate: optional alpha overriding the strategy's constant (passed to ``init``).

    Returns:
      An :class:`OptimizeResult`. History metrics: generation, evaluations, best_cost,
      best_so_far, mean_cost, mean_sigma, num_failed, num_feasible, num_infeasible,
      aux_<name> of the best, elapsed (seconds since this call started, so not reproducible
      across resumes).
    """
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    t0 = time.perf_counter()
    key = _as_typed_key(key)
    key_init, key = jax.random.split(key)
    kwargs = {} if learning_rate is None else {"learning_rate": learning_rate}
    store = CheckpointStore(run_dir) if run_dir is not None else None
    restored = None
    if store is not None and resume:
        template = jax.eval_shape(
            lambda: strategy.init(key_init, jnp.zeros(strategy.num_dims),
                                  jnp.ones(strategy.num_dims), **kwargs)
        )
        try:
            restored = store.latest_valid(template, key)  # warns (stacklevel) at our caller
        except BaseException:
            store.close()
            raise
    elif store is not None and (existing := store.steps()):
        store.close()
        raise ValueError(
            f"{store.directory} already holds checkpoints (generations {existing}); pass "
            f"resume=True to continue that run, or use a new run_dir"
        )
    if restored is not None:
        state, key, start, history = restored
    else:
        state = strategy.init(key_init, mean, std, **kwargs)
        start, history = 0, {}
    records = _history_to_records(history)

    if jit_objective:
        step = _jitted_step(strategy, objective)
    else:
        metrics_fn = jax.jit(generation_metrics)
        split = jax.jit(jax.random.split)

        def step(carry):  # host objective between jitted ask and tell
            state, key = carry
            key, key_ask = split(key)
            population, state = strategy.ask(key_ask, state)
            if getattr(objective, "takes_best_so_far", False):  # e.g. ConfirmedObjective
                out = objective(np.asarray(population),
                                best_so_far=np.asarray(state.best_fitness))
            else:
                out = objective(np.asarray(population))
            fitness, aux = _split_output(out)
            fitness = jnp.asarray(fitness, jnp.float32)
            aux = {k: jnp.asarray(v) for k, v in aux.items()}
            state = strategy.tell(state, population, fitness)
            return (state, key), metrics_fn(state, population, fitness, aux)

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=num_generations, initial=start, desc="EDA", unit="gen")
    try:
        carry = (state, key)
        for g in range(start, num_generations):
            carry, metrics = step(carry)
            metrics = jax.device_get(metrics)
            record = {k: np.asarray(v).item() for k, v in metrics.items()}
            record["elapsed"] = time.perf_counter() - t0
            records.append(record)
            if callback is not None:
                callback(record)
            if bar is not None:
                evals_done = (g + 1 - start) * strategy.population_size
                bar.set_postfix(best=f"{record['best_so_far']:.4g}",
                                sigma=f"{record['mean_sigma']:.3g}",
                                evals_s=f"{evals_done / max(record['elapsed'], 1e-9):.3g}")
                bar.update(1)
            generation = g + 1
            if store is not None and (generation % checkpoint_every == 0
                                      or generation == num_generations):
                store.save(generation, carry[0], carry[1], _records_to_history(records))
        state, key = carry
    finally:
        if bar is not None:
            bar.close()
        if store is not None:
            store.close()
    return OptimizeResult(state=state, key=key, history=_records_to_history(records),
                          records=records, wall_time=time.perf_counter() - t0,
                          run_dir=store.run_dir if store is not None else None)


def resume(
    run_dir: str | Path,
    objective: Objective,
    strategy: Strategy,
    num_generations: int,
    **kwargs: Any,
) -> OptimizeResult:
    """Continues a run from its newest complete checkpoint up to ``num_generations`` in total.

    The key and initial distribution come from the checkpoint; ``kwargs`` go to
    :func:`optimize` (``checkpoint_every``, ``progress``, ``jit_objective``, ``callback``,
    ``learning_rate`` to rebuild the state layout when the run overrode it).

    A newest checkpoint that fails its sha256 manifest (or cannot be restored) is reported in
    one :class:`CorruptCheckpointWarning` line, moved to ``RUN_DIR/checkpoints.corrupt/``, and
    the previous one is used; the resumed run recomputes the lost generations bit for bit.

    Raises:
      FileNotFoundError: when ``run_dir`` holds no committed checkpoint.
      CheckpointError: when it holds checkpoints but none can be restored.
    """
    with CheckpointStore(run_dir) as store:
        if not store.steps():
            raise FileNotFoundError(f"no checkpoint under {store.directory}")
    zeros = np.zeros(strategy.num_dims, np.float32)
    return optimize(objective, strategy, jax.random.key(0), zeros, 1.0, num_generations,
                    run_dir=run_dir, resume=True, **kwargs)
