"""The optimization loop over any batched objective ``[P, D] -> [P]``, with checkpoint/resume.

Two drivers share one generation step (ask -> evaluate -> tell):

* :func:`run_scan` runs a whole run as one ``lax.scan`` for a JAX objective; it is pure, so it
  can be vmapped over keys and learning rates.
* :func:`optimize` is the eager driver: a Python loop over jitted steps, with a tqdm progress
  bar, a metrics history, and orbax checkpoints of the complete state in
  ``RUN_DIR/checkpoints/<generation>/``. With ``jit_objective=False`` the objective is a host
  function (numpy ``[P, D]`` -> numpy ``[P]``), e.g. a native MuJoCo backend. :func:`resume`
  continues a stopped run and ends bit for bit where the straight run ends.

Keys: the carry holds one key; each generation splits it as
``key, key_ask = jax.random.split(key)``, so a resumed run continues the same stream.

Checkpoints (see docs/reliability.md): orbax writes ``<gen>.orbax-checkpoint-tmp*`` and renames
it to ``<gen>`` on commit (saves here are synchronous), then :func:`write_manifest` adds
``<gen>/edagait_sha256.json`` (size and sha256 of every file). On resume, a checkpoint whose
files do not match its manifest, or that orbax cannot restore, is reported in one
:class:`CorruptCheckpointWarning` line and moved to ``RUN_DIR/checkpoints.corrupt/``, and the
previous one is used. Restoring reads orbax's OCDBT/zarr arrays and JSON metadata; no pickle.

An objective returns ``fitness [P]`` (a cost) or ``(fitness [P], aux)`` with ``aux`` a dict of
``[P]`` arrays; the history records the aux values of the generation's best individual.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.eda import Strategy

__all__ = [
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
      none), ``mean_sigma``, ``num_failed`` and ``aux_<name>`` of the generation's best.
    """
    finite = jnp.isfinite(fitness)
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


CHECKPOINTS_DIR = "checkpoints"
QUARANTINE_DIR = "checkpoints.corrupt"
MANIFEST_FILE = "edagait_sha256.json"


class CheckpointError(RuntimeError):
    """A run directory holds checkpoints but none of them can be restored."""


class CorruptCheckpointWarning(UserWarning):
    """A checkpoint failed its checks and an older one is used instead."""


def _manager(run_dir: Path) -> Any:
    import orbax.checkpoint as ocp

    # Synchronous saves: ``save`` returns once orbax has renamed its temporary directory
    # ``<gen>.orbax-checkpoint-tmp*`` to ``<gen>`` (atomic on a local file system), so the
    # sha256 manifest can be written right after, over the final files.
    options = ocp.CheckpointManagerOptions(max_to_keep=3, create=True,
                                           enable_async_checkpointing=False)
    return ocp.CheckpointManager((run_dir / CHECKPOINTS_DIR).absolute(), options=options)


def checkpoint_steps(run_dir: str | Path) -> list[int]:
    """Generations with a committed checkpoint directory ``RUN_DIR/checkpoints/<gen>/``, ascending.

    Orbax writes into ``<gen>.orbax-checkpoint-tmp*`` and renames on commit, so a half-written
    checkpoint never has a plain numeric name and is never listed here.
    """
    ckpt = Path(run_dir) / CHECKPOINTS_DIR
    if not ckpt.is_dir():
        return []
    return sorted(int(p.name) for p in ckpt.iterdir() if p.is_dir() and p.name.isdigit())


def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _checkpoint_files(step_dir: Path) -> list[Path]:
    return sorted(p for p in step_dir.rglob("*")
                  if p.is_file() and p.name != MANIFEST_FILE
                  and not p.name.startswith(f".{MANIFEST_FILE}"))


def write_manifest(step_dir: str | Path) -> Path:
    """Writes ``<step_dir>/edagait_sha256.json``: size and sha256 of every file of a checkpoint.

    Written atomically (a temporary file, fsync, ``os.replace``) after orbax has committed the
    checkpoint, so a manifest exists only beside a complete checkpoint.
    """
    import json
    import os

    step_dir = Path(step_dir)
    files = {p.relative_to(step_dir).as_posix(): {"size": p.stat().st_size, "sha256": _sha256(p)}
             for p in _checkpoint_files(step_dir)}
    doc = {"format": 1, "algorithm": "sha256", "files": files}
    final = step_dir / MANIFEST_FILE
    tmp = step_dir / f".{MANIFEST_FILE}.tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, final)
    return final


def verify_checkpoint(step_dir: str | Path) -> str | None:
    """Checks a checkpoint against its sha256 manifest.

    Returns:
      None when every file listed in the manifest is present with its size and sha256;
      ``"no manifest"`` when there is none (a checkpoint of an older version, or a run killed
      between orbax's commit and the manifest); otherwise a one-line reason (missing file,
      size or sha256 mismatch, unreadable manifest).
    """
    import json

    step_dir = Path(step_dir)
    path = step_dir / MANIFEST_FILE
    if not path.is_file():
        return "no manifest"
    try:
        files = json.loads(path.read_text())["files"]
        if not isinstance(files, dict) or not files:
            return "empty manifest"
    except (OSError, ValueError, KeyError, TypeError) as e:
        return f"unreadable manifest: {type(e).__name__}"
    for rel, entry in sorted(files.items()):
        p = step_dir / rel
        try:
            if not p.is_file():
                return f"missing file {rel}"
            if p.stat().st_size != entry["size"]:
                return f"size mismatch in {rel} ({p.stat().st_size} != {entry['size']} bytes)"
            if _sha256(p) != entry["sha256"]:
                return f"sha256 mismatch in {rel}"
        except (OSError, KeyError, TypeError) as e:
            return f"unreadable {rel}: {type(e).__name__}"
    return None


def _save(manager: Any, generation: int, state: Any, key: jax.Array,
          history: dict[str, np.ndarray]) -> None:
    import orbax.checkpoint as ocp

    item = {
        "strategy_state": state,
        "key_data": jax.random.key_data(key),
        "generation": np.asarray(generation, np.int32),
    }
    saved = manager.save(
        generation,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(item),
            history=ocp.args.StandardSave({k: np.asarray(v) for k, v in history.items()}),
        ),
    )
    manager.wait_until_finished()
    if not saved:
        raise CheckpointError(f"orbax did not save the checkpoint of generation {generation} "
                              f"in {manager.directory}")
    write_manifest(Path(manager.directory) / str(generation))


def _restore_step(manager: Any, step: int, template_state: Any,
                  key_template: jax.Array) -> tuple[Any, ...]:
    import orbax.checkpoint as ocp

    abstract = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype),
        {"strategy_state": template_state, "key_data": jax.random.key_data(key_template),
         "generation": np.asarray(0, np.int32)},
    )
    restored = manager.restore(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract),
            history=ocp.args.StandardRestore(),
        ),
    )
    item = restored["state"]
    history = {k: np.asarray(v) for k, v in restored["history"].items()}
    key = jax.random.wrap_key_data(jnp.asarray(item["key_data"]))
    state = jax.tree.map(jnp.asarray, item["strategy_state"])
    generation = int(item["generation"])
    if generation != step:
        raise CheckpointError(f"holds generation {generation}")
    lengths = {len(v) for v in history.values()}
    if lengths != {step} or list(np.asarray(history.get("generation", []))) != list(
            range(1, step + 1)):
        raise CheckpointError(f"history has {sorted(lengths)} rows, not generations 1..{step}")
    return state, key, generation, history


def _one_line(e: BaseException, limit: int = 160) -> str:
    text = " ".join(f"{type(e).__name__}: {e}".split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _quarantine(run_path: Path, step: int) -> Path:
    """Moves a corrupt ``checkpoints/<step>`` to ``checkpoints.corrupt/<step>[.n]``."""
    import os

    dest_root = run_path / QUARANTINE_DIR
    dest_root.mkdir(exist_ok=True)
    dest = dest_root / str(step)
    n = 0
    while dest.exists():
        n += 1
        dest = dest_root / f"{step}.{n}"
    os.replace(run_path / CHECKPOINTS_DIR / str(step), dest)
    return dest


def _restore_newest_valid(run_path: Path, template_state: Any,
                          key_template: jax.Array) -> tuple[Any, tuple[Any, ...] | None]:
    """Restores the newest checkpoint that passes its checks; returns ``(manager, restored)``.

    A checkpoint is used when its sha256 manifest matches (or, lacking a manifest, when orbax
    restores it) and it holds its own generation with a history of exactly that many rows.
    Every newer checkpoint that failed is reported in one warning line and moved aside to
    ``RUN_DIR/checkpoints.corrupt/`` so the resumed run can write that generation again.

    Raises:
      CheckpointError: checkpoints exist but none passes (nothing is moved then).
    """
    import warnings

    steps = checkpoint_steps(run_path)
    manager = _manager(run_path)
    if not steps:
        return manager, None
    corrupt: list[tuple[int, str]] = []
    restored = None
    for step in reversed(steps):
        reason = verify_checkpoint(run_path / CHECKPOINTS_DIR / str(step))
        if reason not in (None, "no manifest"):
            corrupt.append((step, reason))
            continue
        try:
            restored = _restore_step(manager, step, template_state, key_template)
            break
        except Exception as e:  # noqa: BLE001 - any failure to read a checkpoint
            why = _one_line(e)
            corrupt.append((step, why if reason is None else f"no manifest; {why}"))
    if restored is None:
        manager.close()
        details = "; ".join(f"{s}: {r}" for s, r in corrupt)
        raise CheckpointError(f"no checkpoint under {run_path / CHECKPOINTS_DIR} can be "
                              f"restored ({details})")
    if corrupt:
        manager.close()
        for step, reason in corrupt:
            warnings.warn(f"checkpoint {step} is corrupt ({reason}); resuming from "
                          f"{restored[2]}", CorruptCheckpointWarning, stacklevel=3)
            _quarantine(run_path, step)
        manager = _manager(run_path)
    return manager, restored


def _records_to_history(records: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    if not records:
        return {}
    return {k: np.asarray([r[k] for r in records]) for k in records[0]}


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
      best_so_far, mean_cost, mean_sigma, num_failed, aux_<name> of the best, elapsed (seconds
      since this call started, so not reproducible across resumes).
    """
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    t0 = time.perf_counter()
    key = _as_typed_key(key)
    key_init, key = jax.random.split(key)
    kwargs = {} if learning_rate is None else {"learning_rate": learning_rate}
    run_path = Path(run_dir) if run_dir is not None else None
    history: dict[str, np.ndarray] = {}
    start = 0
    restored = None
    manager = None
    if run_path is not None:
        if resume:
            template = jax.eval_shape(
                lambda: strategy.init(key_init, jnp.zeros(strategy.num_dims),
                                      jnp.ones(strategy.num_dims), **kwargs)
            )
            manager, restored = _restore_newest_valid(run_path, template, key)
        else:
            existing = checkpoint_steps(run_path)
            if existing:
                raise ValueError(
                    f"{run_path / CHECKPOINTS_DIR} already holds checkpoints (generations "
                    f"{existing}); pass resume=True to continue that run, or use a new run_dir"
                )
            manager = _manager(run_path)
    if restored is not None:
        state, key, start, history = restored
    else:
        state = strategy.init(key_init, mean, std, **kwargs)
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
            if manager is not None and (generation % checkpoint_every == 0
                                        or generation == num_generations):
                _save(manager, generation, carry[0], carry[1], _records_to_history(records))
        state, key = carry
    finally:
        if bar is not None:
            bar.close()
        if manager is not None:
            manager.wait_until_finished()
            manager.close()
    return OptimizeResult(state=state, key=key, history=_records_to_history(records),
                          records=records, wall_time=time.perf_counter() - t0, run_dir=run_path)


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
    if not checkpoint_steps(run_dir):
        raise FileNotFoundError(f"no checkpoint under {Path(run_dir) / CHECKPOINTS_DIR}")
    zeros = np.zeros(strategy.num_dims, np.float32)
    return optimize(objective, strategy, jax.random.key(0), zeros, 1.0, num_generations,
                    run_dir=run_dir, resume=True, **kwargs)
