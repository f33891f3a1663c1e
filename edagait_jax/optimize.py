"""The optimization loop over any batched objective ``[P, D] -> [P]``, with checkpoint/resume.

Two drivers share one generation step (ask -> evaluate -> tell):

* :func:`run_scan` runs a whole run as one ``lax.scan`` for a JAX objective; it is pure, so it
  can be vmapped over keys and learning rates.
* :func:`optimize` is the eager driver: a Python loop over jitted steps, with progress on
  stderr (:class:`~edagait_jax.progress.Progress`: a tqdm bar on a terminal, a plain line
  every few seconds in a log), a metrics history, and periodic checkpoints of the complete
  state through the :class:`~edagait_jax.checkpoint.CheckpointStore` of ``run_dir``. The
  objective is jitted with ask and tell when it is a JAX function, and called between them on
  the host when it is not (numpy ``[P, D]`` -> numpy ``[P]``, e.g. a native MuJoCo backend's
  ``problem.evaluate``): ``jit_objective="auto"`` tells which. Ctrl-C stops it between
  generations with the last one checkpointed (:class:`Interrupted`). :func:`resume` continues
  a stopped run and ends bit for bit where the straight run ends.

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
import warnings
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
    sigint_deferred,
    verify_checkpoint,
    write_manifest,
)
from edagait_jax.eda import Strategy, StrategyState
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.progress import Progress  # re-exported: it used to live here

if TYPE_CHECKING:  # annotations only: the loop itself touches no path
    from pathlib import Path

__all__ = [
    "CHECKPOINTS_DIR",
    "MANIFEST_FILE",
    "QUARANTINE_DIR",
    "CheckpointError",
    "CorruptCheckpointWarning",
    "HostObjectiveWarning",
    "Interrupted",
    "OptimizeResult",
    "Progress",
    "checkpoint_steps",
    "generation_metrics",
    "is_host_objective",
    "make_step",
    "optimize",
    "resume",
    "run_scan",
    "verify_checkpoint",
    "write_manifest",
]

Objective = Callable[[Any], Any]
#: What the loop carries from one generation to the next: the strategy state and the key.
Carry = tuple[StrategyState, jax.Array]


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
# Host or JAX objective.

_UNTRACEABLE = (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError,
                jax.errors.TracerIntegerConversionError)


def _unwrap(objective: Objective) -> Any:
    while isinstance(objective, functools.partial):
        objective = objective.func
    return objective


def _problem_of(objective: Objective) -> Any:
    """The object ``objective`` is a method of (through ``functools.partial``s) when it names a
    simulator ``backend``, e.g. a :class:`~edagait_jax.problem.BipedProblem`; else None."""
    owner = getattr(_unwrap(objective), "__self__", None)
    return owner if isinstance(getattr(owner, "backend", None), str) else None


def is_host_objective(objective: Objective) -> bool | None:
    """Whether ``objective`` is a host function (numpy in, numpy out), as far as it says.

    True for an objective that takes ``best_so_far`` (a
    :class:`~edagait_jax.confirm.ConfirmedObjective`, whose long replay is native MuJoCo) and
    for a method (or a ``functools.partial`` of one) of a problem whose ``backend`` is
    ``"mujoco"``, e.g. ``BipedProblem(backend="mujoco").evaluate``; False for a method of a
    problem on another backend (MJX, traced); None when it does not say.
    """
    if getattr(objective, "takes_best_so_far", False):
        return True
    problem = _problem_of(objective)
    return None if problem is None else problem.backend == "mujoco"


def _host_step(strategy: Strategy, objective: Objective) -> Callable:
    """The generation step with the objective called on the host between jitted ask and tell."""
    metrics_fn = jax.jit(generation_metrics)
    split = jax.jit(jax.random.split)

    def step(carry):
        state, key = carry
        key, key_ask = split(key)
        population, state = strategy.ask(key_ask, state)
        if getattr(objective, "takes_best_so_far", False):  # e.g. ConfirmedObjective
            out = objective(np.asarray(population), best_so_far=np.asarray(state.best_fitness))
        else:
            out = objective(np.asarray(population))
        fitness, aux = _split_output(out)
        fitness = jnp.asarray(fitness, jnp.float32)
        aux = {k: jnp.asarray(v) for k, v in aux.items()}
        state = strategy.tell(state, population, fitness)
        return (state, key), metrics_fn(state, population, fitness, aux)

    return step


def _auto_step(strategy: Strategy, objective: Objective) -> Callable:
    """The jitted step, falling back once to :func:`_host_step` (with a one-line warning) when
    the objective cannot be traced; the failed trace consumed nothing of the carry."""
    current = [_jitted_step(strategy, objective)]
    tried = [False]

    def step(carry):
        if tried[0]:
            return current[0](carry)
        try:
            out = current[0](carry)
        except _UNTRACEABLE as e:
            name = getattr(_unwrap(objective), "__qualname__", type(objective).__name__)
            warnings.warn(f"the objective {name} cannot be traced by JAX "
                          f"({type(e).__name__}); it is called on the host between the jitted "
                          f"ask and tell instead (pass jit_objective=False to say so)",
                          HostObjectiveWarning, stacklevel=3)
            current[0] = _host_step(strategy, objective)
            out = current[0](carry)
        tried[0] = True
        return out

    return step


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
    host = is_host_objective(objective) if jit_objective == "auto" else not jit_objective
    if host:
        return _host_step(strategy, objective)
    problem = _problem_of(objective)
    if problem is not None and getattr(problem, "reference", ()) is None:
        # A problem normalizes by its nominal gait on first use, a concrete evaluation that
        # cannot happen inside the trace: done here, as its first call would.
        problem.ensure_reference(strategy.population_size)
    if jit_objective == "auto":  # traced, unless tracing fails
        return _auto_step(strategy, objective)
    return _jitted_step(strategy, objective)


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
      objective: JAX objective ``[P, D] -> [P]`` (or ``-> ([P], aux)``), or a host function
        taking numpy ``[P, D]`` and returning numpy ``[P]`` (or ``([P], aux)``), e.g.
        ``BipedProblem(backend="mujoco").evaluate``.
      strategy: an EDA.
      key: PRNG key (typed or raw uint32). Split once into an init key and the carried key.
      mean: ``[D]`` initial mean (ignored when resuming from a checkpoint).
      std: ``[D]`` or scalar initial std (ignored when resuming).
      num_generations: total number of generations of the run (not "more generations").
      run_dir: directory for checkpoints (``RUN_DIR/checkpoints/<generation>/``); None for none.
      checkpoint_every: save every this many generations (and always at the end).
      progress: report progress on stderr (:class:`Progress`: a tqdm bar on a terminal, a
        plain line every few seconds elsewhere; best cost, mean sigma, recent evaluations/s).
      jit_objective: True: a JAX function, jitted with ask and tell; False: a host function,
        called between them; ``"auto"`` (default): a host function where
        :func:`is_host_objective` says so (a native-backend problem's ``evaluate``), else
        jitted (an MJX problem's ``evaluate``, a JAX function), falling back to the host once,
        with a one-line :class:`HostObjectiveWarning`, if JAX cannot trace it.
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

    bar = Progress(num_generations, start, strategy.population_size) if progress else None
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
