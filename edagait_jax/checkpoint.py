"""The checkpoint store of a run directory: save, verify, choose, restore, quarantine.

The only orbax user of the package. Layout (see docs/reliability.md)::

    RUN_DIR/checkpoints/<gen>/                  one orbax checkpoint per saved generation
        state/                                  strategy state, carried key data, generation
        history/                                every metric, ``[gen]`` each
        edagait_sha256.json                     size and sha256 of every file above
    RUN_DIR/checkpoints.corrupt/<gen>[.n]/      checkpoints that failed their checks

A save is atomic: orbax writes ``<gen>.orbax-checkpoint-tmp*`` and renames it to ``<gen>`` on
commit (saves are synchronous), and only then is the manifest written (a temporary file,
fsync, ``os.replace``). Orbax's manager lists only committed steps, so a half-written
temporary directory is never chosen. Ctrl-C (SIGINT) is held back while the store works
(:func:`sigint_deferred`): a save, once begun, completes with its manifest, and the
KeyboardInterrupt follows; a save that fails otherwise removes its temporary directory, and a
resumed run removes those a killed process left (:meth:`CheckpointStore.remove_temporaries`).

:meth:`CheckpointStore.latest_valid` is the one choice of the checkpoint a resume starts from:
the newest committed checkpoint whose files match its manifest (or that has none) and that
orbax restores, holding its own generation and a history of exactly generations ``1..gen``.
Restoring reads orbax's OCDBT/zarr arrays and JSON metadata; no pickle.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import shutil
import signal
import threading
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "CHECKPOINTS_DIR",
    "MANIFEST_FILE",
    "QUARANTINE_DIR",
    "Checkpoint",
    "CheckpointError",
    "CheckpointStore",
    "CorruptCheckpointWarning",
    "checkpoint_steps",
    "latest_valid",
    "sigint_deferred",
    "verify_checkpoint",
    "write_manifest",
]

CHECKPOINTS_DIR = "checkpoints"
QUARANTINE_DIR = "checkpoints.corrupt"
MANIFEST_FILE = "edagait_sha256.json"
MAX_TO_KEEP = 3  # orbax keeps the 3 newest, so at most 2 corrupt ones can be skipped
TMP_MARK = ".orbax-checkpoint-tmp"  # orbax's temporary directories: <gen>.orbax-checkpoint-tmp*


class CheckpointError(RuntimeError):
    """A run directory holds checkpoints but none of them can be restored."""


class CorruptCheckpointWarning(UserWarning):
    """A checkpoint failed its checks and an older one is used instead."""


class Checkpoint(NamedTuple):
    """A restored checkpoint.

    Attributes:
      state: the strategy state (the template's pytree type; nested dicts without a template).
      key: the carried PRNG key (typed).
      generation: the generation it was saved after.
      history: metric name -> ``[generation]`` numpy array, generations ``1..generation``.
    """

    state: Any
    key: jax.Array
    generation: int
    history: dict[str, np.ndarray]


# ----------------------------------------------------------------------------------------------
# Manifests.


def _sha256(path: Path) -> str:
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


# ----------------------------------------------------------------------------------------------
# Ctrl-C.


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Holds SIGINT (Ctrl-C) back until the block is done, then raises ``KeyboardInterrupt``.

    A KeyboardInterrupt raised inside an orbax save leaves its temporary directory behind, and
    one raised inside orbax's event loop can be lost altogether (the save, and the run with
    it, then go on as if nothing had been pressed). Inside the block a SIGINT is only noted;
    when the block has finished, ``KeyboardInterrupt`` is raised. If the block raises, that
    exception wins.

    Acts only where Ctrl-C raises KeyboardInterrupt by itself: in the main thread while
    Python's default SIGINT handler is installed. Elsewhere (another thread, a handler of the
    program's own, SIGINT ignored) and inside an enclosing ``sigint_deferred`` it changes
    nothing.
    """
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    caught: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if caught:
        raise KeyboardInterrupt


def _deferring_sigint(method: Callable) -> Callable:
    """``method`` run inside :func:`sigint_deferred`."""

    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with sigint_deferred():
            return method(*args, **kwargs)

    return wrapper


def _one_line(e: BaseException, limit: int = 160) -> str:
    """Why a checkpoint could not be restored, as plain words on one line: our own
    CheckpointError's message, else ``orbax cannot restore it: <its message>`` (a KeyError's
    message unquoted, not its repr; the exception's class only where it says nothing)."""
    if isinstance(e, CheckpointError):
        text = str(e)
    else:
        message = e.args[0] if isinstance(e, KeyError) and len(e.args) == 1 else e
        text = f"orbax cannot restore it: {str(message).strip() or type(e).__name__}"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ----------------------------------------------------------------------------------------------
# The store.


class CheckpointStore:
    """The checkpoints of one run directory, ``RUN_DIR/checkpoints/<generation>/``.

    Creating a store touches nothing; the orbax manager (and the ``checkpoints`` directory) is
    made on first use. Use it as a context manager, or call :meth:`close`.

    Args:
      run_dir: the run directory.
    """

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.directory = self.run_dir / CHECKPOINTS_DIR
        self.quarantine_directory = self.run_dir / QUARANTINE_DIR
        self._manager: Any = None

    def __enter__(self) -> CheckpointStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    @_deferring_sigint
    def manager(self) -> Any:
        """The orbax ``CheckpointManager`` of ``RUN_DIR/checkpoints`` (made on first use)."""
        if self._manager is None:
            import orbax.checkpoint as ocp

            # Synchronous saves: ``save`` returns once orbax has renamed its temporary directory
            # ``<gen>.orbax-checkpoint-tmp*`` to ``<gen>`` (atomic on a local file system), so
            # the sha256 manifest can be written right after, over the final files.
            options = ocp.CheckpointManagerOptions(max_to_keep=MAX_TO_KEEP, create=True,
                                                   enable_async_checkpointing=False)
            self._manager = ocp.CheckpointManager(self.directory.absolute(), options=options)
        return self._manager

    @_deferring_sigint
    def close(self) -> None:
        """Waits for orbax and closes its manager (a later call opens a new one)."""
        if self._manager is not None:
            self._manager.wait_until_finished()
            self._manager.close()
            self._manager = None

    def step_dir(self, step: int) -> Path:
        return self.directory / str(step)

    @_deferring_sigint
    def steps(self) -> list[int]:
        """Generations with a committed checkpoint, ascending.

        Asked of orbax's manager, which lists committed steps only: a half-written
        ``<gen>.orbax-checkpoint-tmp*`` directory is never among them.
        """
        if not self.directory.is_dir():
            return []
        return sorted(int(s) for s in self.manager.all_steps())

    def verify(self, step: int) -> str | None:
        """:func:`verify_checkpoint` of ``checkpoints/<step>``: None, "no manifest" or why not."""
        return verify_checkpoint(self.step_dir(step))

    def temporaries(self) -> list[Path]:
        """Orbax's temporary directories under ``checkpoints/`` (``<gen>.orbax-checkpoint-tmp*``:
        saves that never committed), by name."""
        if not self.directory.is_dir():
            return []
        return sorted(p for p in self.directory.iterdir() if TMP_MARK in p.name)

    @_deferring_sigint
    def remove_temporaries(self) -> list[Path]:
        """Removes every temporary directory of :meth:`temporaries`; returns those removed.

        Only for the process that owns the run (a resume does it): a temporary directory is a
        save in progress or one whose process died; orbax never lists it as a checkpoint.
        """
        gone = self.temporaries()
        for p in gone:
            shutil.rmtree(p, ignore_errors=True)
        return gone

    @_deferring_sigint
    def save(self, generation: int, state: Any, key: jax.Array,
             history: dict[str, np.ndarray]) -> Path:
        """Saves the complete state after ``generation`` (synchronous), then its manifest.

        Ctrl-C is held back until both are written (:func:`sigint_deferred`); a save that fails
        (orbax raising, a full disk) removes its temporary directory before the error goes on.

        Args:
          generation: the step number, ``>= 1``.
          state: the strategy state pytree.
          key: the carried typed PRNG key.
          history: metric name -> ``[generation]`` array.

        Returns:
          The checkpoint's directory.

        Raises:
          CheckpointError: when orbax declines the save (a step at or below its newest).
        """
        import orbax.checkpoint as ocp

        item = {
            "strategy_state": state,
            "key_data": jax.random.key_data(key),
            "generation": np.asarray(generation, np.int32),
        }
        manager = self.manager
        try:
            saved = manager.save(
                generation,
                args=ocp.args.Composite(
                    state=ocp.args.StandardSave(item),
                    history=ocp.args.StandardSave({k: np.asarray(v)
                                                   for k, v in history.items()}),
                ),
            )
            manager.wait_until_finished()
        except BaseException:
            for p in self.temporaries():
                if p.name.startswith(f"{generation}{TMP_MARK}"):
                    shutil.rmtree(p, ignore_errors=True)
            raise
        if not saved:
            raise CheckpointError(f"orbax did not save the checkpoint of generation "
                                  f"{generation} in {manager.directory}")
        return write_manifest(Path(manager.directory) / str(generation))

    @_deferring_sigint
    def restore(self, step: int, template_state: Any = None,
                key_template: jax.Array | None = None) -> Checkpoint:
        """Restores ``checkpoints/<step>`` and checks that it holds generations ``1..step``.

        Args:
          step: a committed step.
          template_state: a strategy state (or its ``jax.eval_shape``) giving the restored
            state's pytree type, shapes and dtypes; None restores the arrays as saved.
          key_template: a typed key giving the key's shape (needed with ``template_state``).

        Raises:
          CheckpointError: it holds another generation or a history of other rows.
          Exception: whatever orbax raises for a checkpoint it cannot read.
        """
        import orbax.checkpoint as ocp

        if template_state is None:
            state_args = ocp.args.StandardRestore()
        else:
            abstract = jax.tree.map(
                lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype),
                {"strategy_state": template_state,
                 "key_data": jax.random.key_data(key_template),
                 "generation": np.asarray(0, np.int32)},
            )
            state_args = ocp.args.StandardRestore(abstract)
        restored = self.manager.restore(
            step, args=ocp.args.Composite(state=state_args, history=ocp.args.StandardRestore()))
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
            raise CheckpointError(f"history has {sorted(lengths)} rows, not generations "
                                  f"1..{step}")
        return Checkpoint(state, key, generation, history)

    @_deferring_sigint
    def quarantine(self, step: int) -> Path:
        """Moves ``checkpoints/<step>`` to ``checkpoints.corrupt/<step>[.n]``; returns the new path.

        Out of orbax's way, so the resumed run can write that generation again.
        """
        self.close()  # the manager's list of steps goes stale
        self.quarantine_directory.mkdir(exist_ok=True)
        dest = self.quarantine_directory / str(step)
        n = 0
        while dest.exists():
            n += 1
            dest = self.quarantine_directory / f"{step}.{n}"
        os.replace(self.step_dir(step), dest)
        return dest

    def latest_valid(self, template_state: Any = None, key_template: jax.Array | None = None,
                     *, quarantine: bool = True) -> Checkpoint | None:
        """Restores the newest checkpoint that passes its checks: the checkpoint a resume uses.

        Walks the committed steps from the newest down and takes the first whose files match
        its manifest (or that has no manifest) and that :meth:`restore` reads. With
        ``quarantine``, every newer one that failed is reported in one
        :class:`CorruptCheckpointWarning` line and moved to ``checkpoints.corrupt/``; without
        it, nothing is reported or moved (a look, e.g. for the command line).

        Args:
          template_state: see :meth:`restore`.
          key_template: see :meth:`restore`.
          quarantine: report and move aside the failed newer checkpoints.

        Returns:
          The restored :class:`Checkpoint`, or None when there is no checkpoint at all.

        Raises:
          CheckpointError: checkpoints exist but none passes (nothing is moved then).
        """
        steps = self.steps()
        if not steps:
            return None
        corrupt: list[tuple[int, str]] = []
        chosen = None
        for step in reversed(steps):
            reason = self.verify(step)
            if reason not in (None, "no manifest"):
                corrupt.append((step, reason))
                continue
            try:
                chosen = self.restore(step, template_state, key_template)
                break
            except Exception as e:  # noqa: BLE001 - any failure to read a checkpoint
                why = _one_line(e)
                corrupt.append((step, why if reason is None else f"no manifest; {why}"))
        if chosen is None:
            details = "; ".join(f"{s}: {r}" for s, r in corrupt)
            raise CheckpointError(f"no checkpoint under {self.directory} can be restored "
                                  f"({details})")
        if quarantine:
            for step, reason in corrupt:
                moved = self.quarantine(step)
                # stacklevel 3: the caller of optimize/resume when called from there
                warnings.warn(f"checkpoint {step} is corrupt ({reason}), moved to {moved}; "
                              f"resuming from {chosen.generation}", CorruptCheckpointWarning,
                              stacklevel=3)
        return chosen


def checkpoint_steps(run_dir: str | Path) -> list[int]:
    """Generations with a committed checkpoint ``RUN_DIR/checkpoints/<gen>/``, ascending."""
    with CheckpointStore(run_dir) as store:
        return store.steps()


def latest_valid(run_dir: str | Path, template_state: Any = None,
                 key_template: jax.Array | None = None, *,
                 quarantine: bool = True) -> Checkpoint | None:
    """:meth:`CheckpointStore.latest_valid` of ``run_dir`` (the store closed afterwards)."""
    with CheckpointStore(run_dir) as store:
        return store.latest_valid(template_state, key_template, quarantine=quarantine)
