"""The eager search driver: a Python loop over jitted generations, with checkpoint/resume.

:func:`optimize` runs the generation step of :mod:`edagait_jax.loop` (ask -> evaluate -> tell)
one generation at a time, with progress on stderr (:class:`~edagait_jax.progress.Progress`: a
tqdm bar on a terminal, a plain line every few seconds in a log), a metrics history, and
periodic checkpoints of the complete state through the
:class:`~edagait_jax.checkpoint.CheckpointStore` of ``run_dir``. The objective is jitted with
ask and tell when it is a JAX function, and called between them on the host when it declares so
(:class:`~edagait_jax.loop.DeclaredObjective`: a native MuJoCo problem, a confirmed
objective). Ctrl-C stops it between generations with the last one checkpointed
(:class:`Interrupted`). :func:`resume` continues a stopped run and ends bit for bit where the
straight run ends. (:func:`~edagait_jax.loop.run_scan` is the other driver: a whole run as one
``lax.scan``.)

Checkpoints (atomic saves, sha256 manifests, the choice of the checkpoint to resume from,
quarantine of corrupt ones) live in :mod:`edagait_jax.checkpoint`; this module does no file
I/O of its own.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.checkpoint import CheckpointStore, sigint_deferred
from edagait_jax.eda import Strategy, StrategyState
from edagait_jax.loop import (
    Carry,
    DeclaredObjective,
    Objective,
    auto_step,
    host_step,
    is_host_objective,
    jitted_step,
)
from edagait_jax.progress import Progress

if TYPE_CHECKING:  # annotations only: the loop itself touches no path
    from pathlib import Path

__all__ = ["Interrupted", "OptimizeResult", "optimize", "resume"]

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

    state: StrategyState
    key: jax.Array
    history: dict[str, np.ndarray]
    records: list[dict[str, Any]]
    wall_time: float
    run_dir: Path | None

    def __repr__(self) -> str:
        """A few lines: generations, evaluations, best fitness, wall time, run directory (the
        arrays are in ``state``, ``history`` and ``records``)."""
        h = self.history
        generations = int(h["generation"][-1]) if "generation" in h and len(h["generation"]) else 0
        evaluations = int(h["evaluations"][-1]) if "evaluations" in h and generations else 0
        best = _scalar(getattr(self.state, "best_fitness", float("nan")))
        if "best_so_far" in h and generations:
            best = float(h["best_so_far"][-1])
            hit = np.flatnonzero(np.asarray(h["best_so_far"]) == best)
            where = f" (found in generation {int(h['generation'][hit[0]])})" if len(hit) else ""
        else:
            where = ""
        sigma = _scalar(np.mean(np.asarray(getattr(self.state, "std", np.nan))))
        return "\n".join([
            f"OptimizeResult: {generations} generation{'s' * (generations != 1)}, "
            f"{evaluations} evaluations, "
            f"{self.wall_time:.1f} s in this call",
            f"  best fitness {best:.6g}{where}; mean sigma now {sigma:.3g}",
            f"  run_dir: {self.run_dir if self.run_dir is not None else 'none (no checkpoints)'}",
            f"  fields: state, key, history ({len(h)} metrics x {generations} generations), "
            f"records, wall_time, run_dir",
        ])

    __str__ = __repr__


def _scalar(x: Any) -> float:
    try:
        return float(np.asarray(x))
    except (TypeError, ValueError):
        return float("nan")


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT, or a KeyboardInterrupt from the objective or the callback) stopped
    :func:`optimize` between two generations.

    A ``KeyboardInterrupt``, so code that catches that still does. A generation under way when
    it came is dropped whole (resume computes it again); the last complete one is checkpointed
    first when the run has a ``run_dir``.

    Attributes:
      generation: generations complete (the restored ones included).
      num_generations: the run's planned total.
      checkpoint: generation of the run's newest checkpoint, where :func:`resume` starts (None
        without ``run_dir``, or when no generation is complete yet).
      result: the :class:`OptimizeResult` of the complete generations.
    """

    def __init__(self, generation: int, num_generations: int, checkpoint: int | None,
                 result: OptimizeResult):
        super().__init__(f"interrupted at generation {generation} of {num_generations}"
                         + (f" (checkpoint {checkpoint})" if checkpoint is not None else ""))
        self.generation = generation
        self.num_generations = num_generations
        self.checkpoint = checkpoint
        self.result = result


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


# ----------------------------------------------------------------------------------------------
# The eager driver: its setup, its checkpoints and its result, then the loop itself.


def _check_arguments(checkpoint_every: int, jit_objective: bool | str) -> None:
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    if jit_objective not in (True, False, "auto"):
        raise ValueError(f"jit_objective must be True, False or 'auto', got {jit_objective!r}")


def _state_template(strategy: Strategy, key_init: jax.Array, kwargs: dict[str, Any]) -> Any:
    """The shapes and dtypes of the strategy's state: what a checkpoint is restored into."""
    return jax.eval_shape(
        lambda: strategy.init(key_init, jnp.zeros(strategy.num_dims),
                              jnp.ones(strategy.num_dims), **kwargs)
    )


def _refuse_used_run_dir(store: CheckpointStore) -> None:
    """Refuses (the store closed) a fresh run into a run directory that holds checkpoints."""
    if existing := store.steps():
        store.close()
        raise ValueError(
            f"{store.directory} already holds checkpoints (generations {existing}); pass "
            f"resume=True to continue that run, or use a new run_dir"
        )


def _starting_point(restored: Any, strategy: Strategy, key_init: jax.Array, key: jax.Array,
                    mean: Any, std: Any, kwargs: dict[str, Any]
                    ) -> tuple[Carry, int, list[dict[str, Any]], int | None]:
    """``(carry, generations done, records, newest checkpoint)`` to start the loop from: those
    of the ``restored`` checkpoint, or a fresh state of ``strategy.init`` with no checkpoint."""
    if restored is not None:
        state, key, start, history = restored
        return (state, key), start, _history_to_records(history), start
    state = strategy.init(key_init, mean, std, **kwargs)
    return (state, key), 0, _history_to_records({}), None


def _generation_step(strategy: Strategy, objective: Objective,
                     jit_objective: bool | str) -> Callable:
    """The generation step ``carry -> (carry, metrics)`` for ``objective``: the host step, the
    jitted one, or (``"auto"``, traced) the jitted one falling back to the host."""
    if isinstance(objective, DeclaredObjective):  # its one-time setup, before any trace
        objective.prepare(strategy.population_size)
    host = is_host_objective(objective) if jit_objective == "auto" else not jit_objective
    if host:
        return host_step(strategy, objective)
    if jit_objective == "auto":  # traced, unless tracing fails
        return auto_step(strategy, objective)
    return jitted_step(strategy, objective)


def _record(metrics: dict[str, jax.Array], t0: float) -> dict[str, Any]:
    """A generation's metrics as host scalars, with ``elapsed`` (seconds since ``t0``)."""
    metrics = jax.device_get(metrics)
    record = {k: np.asarray(v).item() for k, v in metrics.items()}
    record["elapsed"] = time.perf_counter() - t0
    return record


def _save(store: CheckpointStore, generation: int, carry: Carry,
          records: list[dict[str, Any]]) -> None:
    store.save(generation, carry[0], carry[1], _records_to_history(records))


def _save_interrupted(store: CheckpointStore | None, carry: Carry,
                      records: list[dict[str, Any]], checkpoint: int | None) -> int | None:
    """After a Ctrl-C: checkpoints the last complete generation unless it is already; returns
    the generation of the run's newest checkpoint (None: none)."""
    done = len(records)
    if store is not None and done > 0 and checkpoint != done:
        try:
            _save(store, done, carry, records)
        except KeyboardInterrupt:  # pressed again: noted during the save, raised after it
            pass
        checkpoint = done if done in store.steps() else checkpoint
    return checkpoint


def _result(carry: Carry, records: list[dict[str, Any]], t0: float,
            store: CheckpointStore | None) -> OptimizeResult:
    return OptimizeResult(state=carry[0], key=carry[1], history=_records_to_history(records),
                          records=records, wall_time=time.perf_counter() - t0,
                          run_dir=store.run_dir if store is not None else None)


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
    jit_objective: bool | str = "auto",
    callback: Callable[[dict[str, Any]], Any] | None = None,
    resume: bool = False,
    learning_rate: Any = None,
) -> OptimizeResult:
    """Runs the EDA eagerly, one jitted generation at a time.

    Args:
      objective: JAX objective ``[P, D] -> [P]`` (or ``-> ([P], aux)``), a host function
        taking numpy ``[P, D]`` and returning numpy ``[P]`` (or ``([P], aux)``), or a
        :class:`DeclaredObjective` that says which it is and is prepared before the first
        generation, e.g. a :class:`~edagait_jax.problem.BipedProblem` itself (``optimize(
        problem, ...)``) or its ranked objective
        (:func:`edagait_jax.search.search_objective`).
      strategy: an EDA.
      key: PRNG key (typed or raw uint32). Split once into an init key and the carried key.
      mean: ``[D]`` initial mean (ignored when resuming from a checkpoint).
      std: ``[D]`` or scalar initial std (ignored when resuming).
      num_generations: total number of generations of the run (not "more generations").
      run_dir: directory for checkpoints (``RUN_DIR/checkpoints/<generation>/``); None for none.
      checkpoint_every: save every this many generations (and always at the end).
      progress: report progress on stderr (:class:`Progress`: a tqdm bar on a terminal, a
        plain line every few seconds elsewhere; best cost, mean sigma, recent evaluations/s;
        with its heartbeat, a line at least every 5 s, also in a generation that compiles).
      jit_objective: True: a JAX function, jitted with ask and tell; False: a host function,
        called between them; ``"auto"`` (default): as the objective declares
        (:class:`DeclaredObjective`'s ``host``: a native-backend problem, a confirmed
        objective, a :class:`HostObjective`), else jitted (a JAX function), falling back to the
        host once, with a one-line :class:`HostObjectiveWarning`, if JAX cannot trace it.
      callback: called with each generation's metrics dict (host scalars).
      resume: restore the newest valid checkpoint in ``run_dir`` first, if any (a corrupt newer
        one is reported, moved aside to ``RUN_DIR/checkpoints.corrupt/`` and recomputed).
        Without ``resume``, a ``run_dir`` that already holds checkpoints is refused.
      learning_rate: optional alpha overriding the strategy's constant (passed to ``init``).

    Returns:
      An :class:`OptimizeResult` (printed, a few lines). History metrics: generation,
      evaluations, best_cost, best_so_far, mean_cost, mean_sigma, num_failed, num_feasible,
      num_infeasible, aux_<name> of the best, elapsed (seconds since this call started, so
      not reproducible across resumes).

    Raises:
      Interrupted: Ctrl-C (a KeyboardInterrupt) stopped the loop. The generation under way is
        dropped; with ``run_dir`` the last complete one is checkpointed first, so that
        ``resume`` continues from it. A SIGINT that comes while a generation is being
        recorded or checkpointed waits until that is done.
    """
    _check_arguments(checkpoint_every, jit_objective)
    t0 = time.perf_counter()
    key = _as_typed_key(key)
    key_init, key = jax.random.split(key)
    kwargs = {} if learning_rate is None else {"learning_rate": learning_rate}
    store = CheckpointStore(run_dir) if run_dir is not None else None
    restored = None
    if store is not None and resume:
        template = _state_template(strategy, key_init, kwargs)
        try:
            # Here, not in a helper: its CorruptCheckpointWarning (stacklevel) names our caller.
            restored = store.latest_valid(template, key)
            store.remove_temporaries()  # saves a killed process left half-written
        except BaseException:
            store.close()
            raise
    elif store is not None:
        _refuse_used_run_dir(store)
    carry, start, records, checkpoint = _starting_point(restored, strategy, key_init, key, mean,
                                                        std, kwargs)
    step = _generation_step(strategy, objective, jit_objective)

    bar = (Progress(num_generations, start, strategy.population_size, heartbeat=True)
           if progress else None)
    try:
        for g in range(start, num_generations):
            # A Ctrl-C inside the step drops this generation whole: carry and records are
            # only replaced below, where SIGINT waits until the generation is recorded and
            # checkpointed. (The step is called here, not in a helper: a HostObjectiveWarning
            # of jit_objective="auto" names our caller.)
            new_carry, metrics = step(carry)
            with sigint_deferred():
                record = _record(metrics, t0)
                carry = new_carry
                records.append(record)
                if callback is not None:
                    callback(record)
                if bar is not None:
                    bar.update(record)
                generation = g + 1
                if store is not None and (generation % checkpoint_every == 0
                                          or generation == num_generations):
                    _save(store, generation, carry, records)
                    checkpoint = generation
    except KeyboardInterrupt:
        checkpoint = _save_interrupted(store, carry, records, checkpoint)
        raise Interrupted(len(records), num_generations, checkpoint,
                          _result(carry, records, t0, store)) from None
    finally:
        if bar is not None:
            bar.close()
        if store is not None:
            store.close()
    return _result(carry, records, t0, store)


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
