"""The optimization loop over any batched objective ``[P, D] -> [P]``, with checkpoint/resume.

Two drivers share one generation step (ask -> evaluate -> tell):

* :func:`run_scan` runs a whole run as one ``lax.scan`` for a JAX objective; it is pure, so it
  can be vmapped over keys and learning rates.
* :func:`optimize` is the eager driver: a Python loop over jitted steps, with progress on
  stderr (a tqdm bar on a terminal, a plain line every few seconds in a log), a metrics
  history, and periodic checkpoints of the complete state through the
  :class:`~edagait_jax.checkpoint.CheckpointStore` of ``run_dir``. The objective is jitted
  with ask and tell when it is a JAX function, and called between them on the host when it
  is not (numpy ``[P, D]`` -> numpy ``[P]``, e.g. a native MuJoCo backend's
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

import collections
import dataclasses
import functools
import math
import sys
import time
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TextIO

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


# ----------------------------------------------------------------------------------------------
# Progress.


def _shows_bar(stream: TextIO) -> bool:
    """Whether ``stream`` shows a progress bar: a terminal, or a Jupyter kernel's stream (where
    tqdm draws a widget); a file, a pipe or a CI log does not."""
    try:
        if stream.isatty():
            return True
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False
    return type(stream).__module__.startswith("ipykernel")


def _duration(seconds: float) -> str:
    """``"42 s"``, ``"3 min 05 s"``, ``"2 h 07 min"``."""
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _rate_text(rate: float) -> str:
    """``"455"``, ``"26900"``, ``"3.25"``: a rate without an exponent."""
    if not math.isfinite(rate):
        return "?"
    return f"{rate:.0f}" if rate >= 100 else f"{rate:.3g}"


class Progress:
    """Progress of the eager loop on a stream (stderr by default).

    On a terminal (or in a notebook) a tqdm bar; elsewhere (a file, a pipe, a CI log, ``nohup``)
    one plain line at most every ``interval_s`` seconds and every ``every`` generations,
    whichever is rarer, and one for the last generation::

        EDA: generation 37/200, best 0.4561, sigma 0.0185, 455 evals/s, 12 s, about 15 s left

    The rate shown is the recent one: over the last 10 generations on the bar, over the
    generations since the previous line in a log; the first generation of the call, whose time
    includes compilation, is left out as soon as a later one exists.

    Args:
      total: the planned number of generations.
      initial: generations already done (a resume).
      population_size: evaluations per generation.
      stream: where to write (default ``sys.stderr`` at construction).
      interval_s: least seconds between two plain lines.
      every: least generations between two plain lines (default ``ceil(total / 50)``).
      clock: seconds, monotonic (for tests).
      desc: the label of the bar and of each line.
    """

    WINDOW = 10  # generations over which the bar's rate is measured

    def __init__(self, total: int, initial: int, population_size: int, *,
                 stream: TextIO | None = None, interval_s: float = 5.0, every: int | None = None,
                 clock: Callable[[], float] = time.monotonic, desc: str = "EDA"):
        self.total, self.initial, self.population_size = total, initial, population_size
        self.stream = sys.stderr if stream is None else stream
        self.interval_s = interval_s
        self.every = max(1, math.ceil(total / 50)) if every is None else max(1, every)
        self.clock, self.desc = clock, desc
        self.lines = 0  # plain lines written
        start = (clock(), initial)  # (time, generations done)
        self._start = start
        self._recent: collections.deque = collections.deque(maxlen=self.WINDOW + 1)
        self._first: tuple[float, int] | None = None  # the end of the call's first generation
        self._line = start  # the mark of the previous plain line
        self._bar = None
        if _shows_bar(self.stream):
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=desc, unit="gen",
                             file=self.stream)

    def _rate(self, since: tuple[float, int], now: tuple[float, int]) -> float:
        """Generations per second between two marks, leaving out the call's first generation
        once a later one exists."""
        if self._first is not None and since[1] < self._first[1] < now[1]:
            since = self._first
        dt, dg = now[0] - since[0], now[1] - since[1]
        return dg / dt if dt > 0 and dg > 0 else float("nan")

    def summary(self, record: dict[str, Any]) -> tuple[dict[str, str], str]:
        """What the bar's postfix and a plain line say of ``record`` besides the generation,
        the rate and the time: ``({"best": ..., "sigma": ...}, "best 0.4561, sigma 0.0185")``.
        A subclass reporting other fields overrides this (the sweep's programs)."""
        best, sigma = record["best_so_far"], record["mean_sigma"]
        return ({"best": f"{best:.4g}", "sigma": f"{sigma:.3g}"},
                f"best {best:.4g}, sigma {sigma:.3g}")

    def update(self, record: dict[str, Any]) -> None:
        """Reports one finished generation (its metrics record: ``generation`` and what
        :meth:`summary` reads)."""
        now = (self.clock(), int(record["generation"]))
        if self._first is None:
            self._first = now
        self._recent.append(now)
        if self._bar is not None:
            rate = self._rate(self._recent[0] if len(self._recent) > 1 else self._start, now)
            self._bar.set_postfix(**self.summary(record)[0],
                                  evals_s=_rate_text(rate * self.population_size),
                                  refresh=False)
            self._bar.update(now[1] - self._bar.n)
            return
        last = now[1] >= self.total
        if not last and (now[0] - self._line[0] < self.interval_s
                         or now[1] - self._line[1] < self.every):
            return
        rate = self._rate(self._line, now)
        left = (self.total - now[1]) / rate if rate > 0 else float("nan")
        eta = "" if last else f", about {_duration(left)} left"
        self.stream.write(f"{self.desc}: generation {now[1]}/{self.total}, "
                          f"{self.summary(record)[1]}, "
                          f"{_rate_text(rate * self.population_size)} evals/s, "
                          f"{_duration(now[0] - self._start[0])}{eta}\n")
        self.stream.flush()
        self._line = now
        self.lines += 1

    def close(self) -> None:
        """Closes the bar (its last state stays on screen, the cursor on a new line)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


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
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    if jit_objective not in (True, False, "auto"):
        raise ValueError(f"jit_objective must be True, False or 'auto', got {jit_objective!r}")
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
            store.remove_temporaries()  # saves a killed process left half-written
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

    host = is_host_objective(objective) if jit_objective == "auto" else not jit_objective
    if host:
        step = _host_step(strategy, objective)
    else:
        problem = _problem_of(objective)
        if problem is not None and getattr(problem, "reference", ()) is None:
            # A problem normalizes by its nominal gait on first use, a concrete evaluation that
            # cannot happen inside the trace: done here, as its first call would.
            problem.ensure_reference(strategy.population_size)
        if jit_objective == "auto":  # traced, unless tracing fails
            step = _auto_step(strategy, objective)
        else:
            step = _jitted_step(strategy, objective)

    def result() -> OptimizeResult:
        return OptimizeResult(state=carry[0], key=carry[1], history=_records_to_history(records),
                              records=records, wall_time=time.perf_counter() - t0,
                              run_dir=store.run_dir if store is not None else None)

    bar = Progress(num_generations, start, strategy.population_size) if progress else None
    carry = (state, key)
    checkpoint = start if restored is not None else None  # the run's newest checkpoint
    try:
        for g in range(start, num_generations):
            # A Ctrl-C inside the step drops this generation whole: carry and records are
            # only replaced below, where SIGINT waits until the generation is recorded and
            # checkpointed.
            new_carry, metrics = step(carry)
            with sigint_deferred():
                metrics = jax.device_get(metrics)
                record = {k: np.asarray(v).item() for k, v in metrics.items()}
                record["elapsed"] = time.perf_counter() - t0
                carry = new_carry
                records.append(record)
                if callback is not None:
                    callback(record)
                if bar is not None:
                    bar.update(record)
                generation = g + 1
                if store is not None and (generation % checkpoint_every == 0
                                          or generation == num_generations):
                    store.save(generation, carry[0], carry[1], _records_to_history(records))
                    checkpoint = generation
    except KeyboardInterrupt:
        done = len(records)
        if store is not None and done > 0 and checkpoint != done:
            try:
                store.save(done, carry[0], carry[1], _records_to_history(records))
            except KeyboardInterrupt:  # pressed again: noted during the save, raised after it
                pass
            checkpoint = done if done in store.steps() else checkpoint
        raise Interrupted(done, num_generations, checkpoint, result()) from None
    finally:
        if bar is not None:
            bar.close()
        if store is not None:
            store.close()
    return result()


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
