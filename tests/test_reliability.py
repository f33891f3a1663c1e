"""Reliability of the optimize loop: crash/resume, corrupt checkpoints, SIGKILL, Ctrl-C,
determinism.

Counts (kept in docs/reliability.md): 5 corruption modes of the newest checkpoint plus a
two-deep and an all-corrupt case, a stale half-written orbax directory, 1 trial of 3 SIGKILLs
(more with EDAGAIT_KILL_TRIALS=N) on a host-objective run at random times (many inside a
checkpoint write), 1 SIGKILL through the CLI (``edagait optimize`` killed, then resumed), a
SIGINT at 3 places of the loop (inside the objective, while a generation is recorded, inside a
checkpoint save) and 1 SIGINT through the CLI (``edagait optimize`` interrupted, then resumed).
"""

from __future__ import annotations

import json
import os
import pickle
import random
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from interrupt import sigint_when
from xla_level import xla_flags

from edagait_jax import eda, runs
from edagait_jax.checkpoint import (
    MANIFEST_FILE,
    CheckpointError,
    CheckpointStore,
    CorruptCheckpointWarning,
    checkpoint_steps,
    latest_valid,
    verify_checkpoint,
)
from edagait_jax.optimize import Interrupted, optimize, resume

REPO = Path(__file__).resolve().parents[1]
D, P, Q = 4, 8, 4
MEAN0 = np.full(D, 2.0, np.float32)
G = 8


def sphere_aux(x):
    return jnp.sum((x - 0.5) ** 2, axis=-1), {"l1": jnp.sum(jnp.abs(x), axis=-1)}


STRATEGY = eda.pbilc(D, P, Q, learning_rate=0.2)


def _strategy():
    return STRATEGY  # one object, so the jitted step is compiled once for the whole module


def _assert_same_tree(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _assert_same_run(a, b):
    """Same final state, carried key and history (every metric except 'elapsed'), bit for bit."""
    _assert_same_tree(a.state, b.state)
    np.testing.assert_array_equal(jax.random.key_data(a.key), jax.random.key_data(b.key))
    ka = sorted(k for k in a.history if k != "elapsed")
    kb = sorted(k for k in b.history if k != "elapsed")
    assert ka == kb
    for k in ka:
        np.testing.assert_array_equal(a.history[k], b.history[k], err_msg=k)
    gens = a.history["generation"]
    np.testing.assert_array_equal(gens, np.arange(1, len(gens) + 1))  # none lost or doubled


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """An uninterrupted G-generation run with a checkpoint every generation (keeps 6, 7, 8)."""
    run = tmp_path_factory.mktemp("straight")
    res = optimize(sphere_aux, _strategy(), jax.random.key(5), MEAN0, 1.0, G, run_dir=run,
                   checkpoint_every=1, progress=False)
    return run, res


def _copy(run: Path, dest: Path) -> Path:
    shutil.copytree(run, dest)
    return dest


def _data_files(step_dir: Path) -> list[Path]:
    """The array chunks of a checkpoint's state item, largest first."""
    files = [p for p in (step_dir / "state").rglob("*") if p.is_file() and "/d/" in p.as_posix()]
    return sorted(files, key=lambda p: -p.stat().st_size)


def _truncate(step_dir: Path) -> None:
    f = _data_files(step_dir)[0]
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


def _flip(step_dir: Path) -> None:
    f = _data_files(step_dir)[0]
    b = bytearray(f.read_bytes())
    for i in (len(b) // 3, len(b) // 2, len(b) - 1):
        b[i] ^= 0xFF
    f.write_bytes(bytes(b))


def _delete(step_dir: Path) -> None:
    (step_dir / "state" / "_METADATA").unlink()


def _garble_manifest(step_dir: Path) -> None:
    (step_dir / MANIFEST_FILE).write_text("{not json")


def _no_manifest_and_delete(step_dir: Path) -> None:
    (step_dir / MANIFEST_FILE).unlink()
    shutil.rmtree(step_dir / "state")


CORRUPTIONS = {
    "truncate": (_truncate, "size mismatch"),
    "flip_bytes": (_flip, "sha256 mismatch"),
    "delete_file": (_delete, "missing file state/_METADATA"),
    "garbled_manifest": (_garble_manifest, "unreadable manifest"),
    "no_manifest_missing_item": (_no_manifest_and_delete, "no manifest; "),
}


def test_manifest_written_and_verified(straight):
    """Every committed checkpoint has a manifest that matches its files; no orbax tmp dir left."""
    run, _ = straight
    assert checkpoint_steps(run) == [6, 7, 8]
    for step in (6, 7, 8):
        assert verify_checkpoint(run / "checkpoints" / str(step)) is None
    leftovers = [p.name for p in (run / "checkpoints").iterdir() if not p.name.isdigit()]
    assert leftovers == []


@pytest.mark.parametrize("mode", sorted(CORRUPTIONS))
def test_corrupt_newest_checkpoint_falls_back(straight, tmp_path, mode):
    """A corrupt newest checkpoint is reported in one warning, moved aside, and the previous one
    is used; the resumed run ends bit for bit where the straight run ends."""
    run, ref = straight
    work = _copy(run, tmp_path / "run")
    corrupt, expect = CORRUPTIONS[mode]
    corrupt(work / "checkpoints" / "8")
    with pytest.warns(CorruptCheckpointWarning) as rec:
        res = resume(work, sphere_aux, _strategy(), G, checkpoint_every=1, progress=False)
    msgs = [str(w.message) for w in rec if issubclass(w.category, CorruptCheckpointWarning)]
    assert len(msgs) == 1 and "\n" not in msgs[0], msgs
    assert msgs[0].startswith("checkpoint 8 is corrupt (") and expect in msgs[0], msgs[0]
    assert msgs[0].endswith(f", moved to {work / 'checkpoints.corrupt' / '8'}; resuming from 7")
    _assert_same_run(ref, res)
    assert (work / "checkpoints.corrupt" / "8").is_dir()
    assert checkpoint_steps(work)[-1] == 8 and verify_checkpoint(work / "checkpoints/8") is None


@pytest.mark.parametrize("mode", sorted(CORRUPTIONS))
def test_looking_at_the_choice_moves_and_reports_nothing(straight, tmp_path, mode):
    """``latest_valid(quarantine=False)`` and ``runs.latest_checkpoint`` name the checkpoint that
    resume then restores (7 for a corrupt 8, even one orbax alone finds unreadable), without a
    warning and without moving anything."""
    run, _ = straight
    work = _copy(run, tmp_path / "run")
    CORRUPTIONS[mode][0](work / "checkpoints" / "8")
    with warnings.catch_warnings():
        warnings.simplefilter("error", CorruptCheckpointWarning)
        chosen = latest_valid(work, quarantine=False)
        assert runs.latest_checkpoint(work) == 7
    assert chosen.generation == 7
    np.testing.assert_array_equal(chosen.history["generation"], np.arange(1, 8))
    assert checkpoint_steps(work) == [6, 7, 8] and not (work / "checkpoints.corrupt").exists()
    with pytest.warns(CorruptCheckpointWarning):
        res = resume(work, sphere_aux, _strategy(), 7, progress=False)
    assert res.history["generation"][-1] == 7  # restored 7, nothing left to run


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """A 3-generation ``edagait optimize`` with a checkpoint every generation (1, 2, 3)."""
    from edagait_jax.cli import main

    run = tmp_path_factory.mktemp("cli_corrupt") / "run"
    assert main(["optimize", "--generations", "3", "--population", "8", "--selected", "4",
                 "--backend", "mujoco", "--checkpoint-every", "1", "--no-figures",
                 "--no-progress", "--check", "0", "--set", "gait.num_steps=1", "--out",
                 str(run)]) == 0
    return run


@pytest.mark.parametrize("mode", ["flip_bytes", "no_manifest_missing_item"])
def test_cli_reports_a_corrupt_checkpoint_in_one_plain_line(cli_run, tmp_path, capsys, mode):
    """``edagait resume`` over a corrupt newest checkpoint: one line ``edagait: warning:
    checkpoint 3 is corrupt (...), moved to ...; resuming from 2`` on stderr, plain words (no
    FILE:LINE, no warning class, no source line, no exception class or repr, also where orbax
    itself cannot read it), and the run finishes."""
    from edagait_jax.cli import main

    work = _copy(cli_run, tmp_path / "run")
    CORRUPTIONS[mode][0](work / "checkpoints" / "3")
    capsys.readouterr()
    assert main(["resume", str(work), "--generations", "4", "--no-figures",
                 "--no-progress"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "corrupt" in ln]
    assert len(lines) == 1, lines
    (line,) = lines
    assert line.startswith("edagait: warning: checkpoint 3 is corrupt (") and line.endswith(
        f"), moved to {work / 'checkpoints.corrupt' / '3'}; resuming from 2"), line
    for bad in (".py:", "Warning", "Error", "\\'", "{", "<"):
        assert bad not in line, (bad, line)
    assert (work / "checkpoints.corrupt" / "3").is_dir() and checkpoint_steps(work)[-1] == 4


def test_store_restores_what_it_saved(tmp_path):
    """save -> steps -> verify -> latest_valid round trip, bit for bit, on a fresh store; the
    store creates nothing until its first save."""
    state = _strategy().init(jax.random.key(1), MEAN0, 1.0)
    key = jax.random.key(2)
    history = {"generation": np.arange(1, 4), "best_cost": np.array([3.0, 2.0, 1.5])}
    with CheckpointStore(tmp_path / "run") as store:
        assert store.steps() == [] and store.latest_valid(state, key) is None
        assert not (tmp_path / "run").exists()
        store.save(3, state, key, history)
        assert store.steps() == [3] and store.verify(3) is None
        got = store.latest_valid(state, key)
    assert got.generation == 3
    _assert_same_tree(got.state, state)
    assert type(got.state) is type(state)
    np.testing.assert_array_equal(jax.random.key_data(got.key), jax.random.key_data(key))
    for k, v in history.items():
        np.testing.assert_array_equal(got.history[k], v)


def test_quarantine_never_overwrites(straight, tmp_path):
    """A second corrupt checkpoint of the same generation goes to ``checkpoints.corrupt/8.1``."""
    run, _ = straight
    work = _copy(run, tmp_path / "run")
    store = CheckpointStore(work)
    first = store.quarantine(8)
    shutil.copytree(run / "checkpoints" / "8", work / "checkpoints" / "8")
    second = store.quarantine(8)
    store.close()
    assert (first.name, second.name) == ("8", "8.1") and first.parent == second.parent
    assert first.parent == work / "checkpoints.corrupt" and checkpoint_steps(work) == [6, 7]


def test_two_corrupt_checkpoints_fall_back_twice(straight, tmp_path):
    run, ref = straight
    work = _copy(run, tmp_path / "run")
    _flip(work / "checkpoints" / "8")
    _delete(work / "checkpoints" / "7")
    with pytest.warns(CorruptCheckpointWarning) as rec:
        res = resume(work, sphere_aux, _strategy(), G, checkpoint_every=1, progress=False)
    msgs = sorted(str(w.message) for w in rec)
    assert [m.split(" is corrupt")[0] for m in msgs] == ["checkpoint 7", "checkpoint 8"]
    assert all(m.endswith("resuming from 6") for m in msgs)
    _assert_same_run(ref, res)


def test_all_checkpoints_corrupt_raises(straight, tmp_path):
    """With no valid checkpoint, resume raises (nothing silently restarts from a bogus mean)."""
    run, _ = straight
    work = _copy(run, tmp_path / "run")
    for step in (6, 7, 8):
        _truncate(work / "checkpoints" / str(step))
    with pytest.raises(CheckpointError, match="no checkpoint .* can be restored"):
        resume(work, sphere_aux, _strategy(), G, progress=False)
    assert checkpoint_steps(work) == [6, 7, 8]  # nothing moved when nothing is usable
    assert runs.latest_checkpoint(work) is None
    assert not (work / "checkpoints.corrupt").exists()


def test_half_written_checkpoint_is_never_newest(straight, tmp_path):
    """A stale orbax temporary directory (a save killed before its rename) is ignored."""
    run, ref = straight
    work = _copy(run, tmp_path / "run")
    shutil.rmtree(work / "checkpoints" / "8")
    half = work / "checkpoints" / "8.orbax-checkpoint-tmp"
    shutil.copytree(run / "checkpoints" / "8", half)
    _truncate(half)
    assert checkpoint_steps(work) == [6, 7]
    assert runs.latest_checkpoint(work) == 7
    with warnings.catch_warnings():
        warnings.simplefilter("error", CorruptCheckpointWarning)
        res = resume(work, sphere_aux, _strategy(), G, checkpoint_every=1, progress=False)
    _assert_same_run(ref, res)
    assert not half.exists() or checkpoint_steps(work)[-1] == 8


def test_checkpoint_without_manifest_is_still_restored(straight, tmp_path):
    """A complete checkpoint lacking only the manifest (killed between orbax's commit and the
    manifest, or written by an older version) is restored without a warning."""
    run, ref = straight
    work = _copy(run, tmp_path / "run")
    (work / "checkpoints" / "8" / MANIFEST_FILE).unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("error", CorruptCheckpointWarning)
        res = resume(work, sphere_aux, _strategy(), G, checkpoint_every=1, progress=False)
    _assert_same_run(ref, res)


def test_fresh_run_into_a_run_dir_with_checkpoints_is_refused(straight, tmp_path):
    """Without resume=True, optimize refuses a run_dir that already holds checkpoints (orbax
    would silently skip every save below the existing newest step)."""
    run, _ = straight
    work = _copy(run, tmp_path / "run")
    with pytest.raises(ValueError, match="already holds checkpoints"):
        optimize(sphere_aux, _strategy(), jax.random.key(5), MEAN0, 1.0, G, run_dir=work,
                 progress=False)


def test_restore_uses_no_pickle(straight, tmp_path, monkeypatch):
    """Restoring a checkpoint never unpickles: pickle's loaders are made to raise, and no file
    of a checkpoint starts with a pickle protocol header."""
    run, ref = straight
    work = _copy(run, tmp_path / "run")

    def refuse(*a, **k):
        raise AssertionError("pickle used while restoring a checkpoint")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    orig_np_load = np.load
    monkeypatch.setattr(np, "load", lambda *a, **k: orig_np_load(*a, **{**k,
                                                                        "allow_pickle": False}))
    res = resume(work, sphere_aux, _strategy(), G, progress=False)
    _assert_same_run(ref, res)
    for p in (work / "checkpoints").rglob("*"):
        if p.is_file():
            head = p.read_bytes()[:2]
            assert not (len(head) == 2 and head[0] == 0x80 and head[1] <= 5), p
    manifest = json.loads((work / "checkpoints" / "8" / MANIFEST_FILE).read_text())
    assert manifest["algorithm"] == "sha256" and manifest["files"]


def test_same_seed_same_run_bit_for_bit():
    """Two runs with one seed on one backend and device agree bit for bit (except elapsed)."""
    a = optimize(sphere_aux, _strategy(), jax.random.key(9), MEAN0, 1.0, 6, progress=False)
    b = optimize(sphere_aux, _strategy(), jax.random.key(9), MEAN0, 1.0, 6, progress=False)
    _assert_same_run(a, b)
    s = eda.umda(D, P, Q, learning_rate=0.5)
    a = optimize(host_objective, s, jax.random.key(9), MEAN0, 1.0, 4, progress=False,
                 jit_objective=False)
    b = optimize(host_objective, s, jax.random.key(9), MEAN0, 1.0, 4, progress=False,
                 jit_objective=False)
    _assert_same_run(a, b)


# ----------------------------------------------------------------------------------------------
# SIGKILL: a real process killed at random times, then resumed.

KILL_G = 10
KILL_SCRIPT = textwrap.dedent(
    """
    import sys
    import jax, numpy as np
    from edagait_jax import eda
    from edagait_jax.optimize import optimize

    def objective(x):
        return np.sum((x - 0.5) ** 2, -1), {"l1": np.sum(np.abs(x), -1)}

    optimize(objective, eda.pbilc(4, 8, 4, learning_rate=0.2), jax.random.key(11),
             np.full(4, 2.0, np.float32), 1.0, int(sys.argv[2]), run_dir=sys.argv[1],
             checkpoint_every=1, progress=False, jit_objective=False, resume=True,
             callback=lambda r: print(r["generation"], flush=True))
    print("done", flush=True)
    """
)


def host_objective(x):
    return np.sum((x - 0.5) ** 2, -1), {"l1": np.sum(np.abs(x), -1)}


def _env():
    # No persistent compilation cache: every process starts as a fresh machine's would.
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu", EDAGAIT_COMPILE_CACHE="0")
    env["XLA_FLAGS"] = xla_flags()  # the session's level only
    return env


def _kill_after(cmd: list[str], lines: int, delay: float, timeout: float = 120) -> tuple[bool,
                                                                                        int]:
    """Runs ``cmd``; SIGKILLs it ``delay`` s after it printed ``lines`` generation lines.

    Returns ``(killed, generations printed)``; not killed when it finished first.
    """
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=_env(), cwd=REPO)
    seen = 0
    t0 = time.monotonic()
    try:
        for line in proc.stdout:
            if line.strip() == "done":
                break
            seen += 1
            if seen >= lines:
                time.sleep(delay)
                if proc.poll() is None:
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=30)
                    return True, seen
                break
            assert time.monotonic() - t0 < timeout
        proc.wait(timeout=timeout)
        assert proc.returncode == 0, proc.returncode
        return False, seen
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _kill_state(run: Path) -> str:
    """What a kill left behind: an orbax tmp dir (mid-write), a step without manifest
    (between commit and manifest), or only complete checkpoints."""
    ckpt = run / "checkpoints"
    if not ckpt.is_dir():
        return "no-checkpoint-yet"
    if any("orbax-checkpoint-tmp" in p.name for p in ckpt.iterdir()):
        return "mid-orbax-write"
    if any(not (ckpt / str(s) / MANIFEST_FILE).is_file() for s in checkpoint_steps(run)):
        return "before-manifest"
    return "between-checkpoints"


@pytest.fixture(scope="module")
def kill_reference():
    return optimize(host_objective, _strategy(), jax.random.key(11), MEAN0, 1.0, KILL_G,
                    progress=False, jit_objective=False)


KILL_TRIALS = int(os.environ.get("EDAGAIT_KILL_TRIALS", "1"))  # more: EDAGAIT_KILL_TRIALS=10
KILLS_PER_TRIAL = 3


@pytest.mark.parametrize("trial", range(KILL_TRIALS))
def test_sigkill_and_resume_loses_and_duplicates_nothing(tmp_path, trial, kill_reference):
    """Kill a run 3 times at random moments (many inside a checkpoint write), resuming each
    time, then let it finish: final state and history equal the uninterrupted run."""
    rng = random.Random(1000 + trial)
    run = tmp_path / "run"
    cmd = [sys.executable, "-c", KILL_SCRIPT, str(run), str(KILL_G)]
    states = []
    for _ in range(KILLS_PER_TRIAL):
        done = checkpoint_steps(run)[-1] if checkpoint_steps(run) else 0
        killed, _ = _kill_after(cmd, rng.randint(1, max(1, (KILL_G - done) // 3)),
                                rng.uniform(0.0, 0.3))
        if not killed:
            break
        states.append(_kill_state(run))
    killed, _ = _kill_after(cmd, KILL_G + 1, 0.0)  # runs to the end
    assert not killed
    with warnings.catch_warnings():
        warnings.simplefilter("error", CorruptCheckpointWarning)  # kills never corrupt
        res = optimize(host_objective, _strategy(), jax.random.key(11), MEAN0, 1.0, KILL_G,
                       run_dir=run, progress=False, jit_objective=False, resume=True)
    print(f"trial {trial}: kill states {states}", file=sys.stderr)
    assert states, "no kill happened"
    _assert_same_run(kill_reference, res)
    assert not (run / "checkpoints.corrupt").exists()


# ----------------------------------------------------------------------------------------------
# SIGKILL through the CLI.

CLI_G = 5
CLI_ARGS = ["--generations", str(CLI_G), "--population", "8", "--selected", "4", "--backend",
            "mujoco", "--checkpoint-every", "1", "--no-progress", "--no-figures", "--set",
            "gait.num_steps=1"]


def _metrics_rows(run: Path) -> list[dict[str, str]]:
    import csv

    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


def test_cli_sigkill_then_resume(tmp_path, monkeypatch):
    """``edagait optimize`` SIGKILLed after its first checkpoint, then ``edagait resume``:
    metrics.csv has exactly CLI_G rows, no duplicates, equal to an uninterrupted run's."""
    cli = pytest.importorskip("edagait_jax.cli")
    monkeypatch.setenv("EDAGAIT_COMPILE_CACHE", "0")  # main() here: leave this process's JAX be
    killed_dir, straight_dir = tmp_path / "killed", tmp_path / "straight"
    proc = subprocess.Popen(
        [sys.executable, "-m", "edagait_jax.cli", "optimize", "--out", str(killed_dir),
         *CLI_ARGS], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env(), cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if checkpoint_steps(killed_dir):
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the CLI run ended before it could be killed"
        time.sleep(random.Random(7).uniform(0.0, 0.2))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = checkpoint_steps(killed_dir)[-1]
    assert done < CLI_G
    assert cli.main(["resume", str(killed_dir), "--no-progress", "--no-figures"]) == 0
    assert cli.main(["optimize", "--out", str(straight_dir), *CLI_ARGS]) == 0
    a, b = _metrics_rows(killed_dir), _metrics_rows(straight_dir)
    assert [int(r["generation"]) for r in a] == list(range(1, CLI_G + 1))
    assert len(a) == len(b) == CLI_G
    for ra, rb in zip(a, b, strict=True):
        assert {k: v for k, v in ra.items() if k != "elapsed_s"} == {
            k: v for k, v in rb.items() if k != "elapsed_s"}
    ga = json.loads((killed_dir / "best_gait.json").read_text())
    gb = json.loads((straight_dir / "best_gait.json").read_text())
    assert ga["decision"] == gb["decision"]


# ----------------------------------------------------------------------------------------------
# Ctrl-C (SIGINT): the loop stops between generations with the last one checkpointed.

INT_AT = 6  # the SIGINT comes during generation 6 (checkpoints every 4: at 4, then 8)


class _SigintAt:
    """A host objective that sends this process a SIGINT during its ``at``-th call."""

    def __init__(self, at: int):
        self.at, self.calls = at, 0

    def __call__(self, x):
        self.calls += 1
        if self.calls == self.at:
            os.kill(os.getpid(), signal.SIGINT)  # the default handler raises right here
        return host_objective(x)


def _no_temporaries(run: Path) -> list[str]:
    return [p.name for p in (run / "checkpoints").iterdir() if "orbax-checkpoint-tmp" in p.name]


@pytest.mark.parametrize("where", ["objective", "callback", "manifest"])
def test_sigint_checkpoints_the_last_generation_and_resume_is_exact(tmp_path, monkeypatch,
                                                                    kill_reference, where):
    """A SIGINT inside the objective drops the generation under way and checkpoints the one
    before (5); one that comes while generation 6 is recorded (the callback), or inside the
    checkpoint save of generation 4 (between orbax's commit and the manifest), waits until that
    is done. Each raises Interrupted naming the generations done and the checkpoint, leaves no
    orbax temporary folder and no checkpoint without its manifest, and the resumed run ends bit
    for bit where the uninterrupted one ends."""
    import edagait_jax.checkpoint as checkpoint

    run = tmp_path / "run"
    objective, callback = host_objective, None
    if where == "objective":
        objective, done = _SigintAt(INT_AT), INT_AT - 1
    elif where == "callback":
        done = INT_AT

        def callback(record):
            if record["generation"] == INT_AT:
                os.kill(os.getpid(), signal.SIGINT)
    else:
        done = 4
        real = checkpoint.write_manifest

        def write_manifest(step_dir):
            if Path(step_dir).name == "4":
                os.kill(os.getpid(), signal.SIGINT)  # orbax has committed; no manifest yet
            return real(step_dir)

        monkeypatch.setattr(checkpoint, "write_manifest", write_manifest)
    with pytest.raises(Interrupted) as info:
        optimize(objective, _strategy(), jax.random.key(11), MEAN0, 1.0, KILL_G, run_dir=run,
                 checkpoint_every=4, progress=False, jit_objective=False, callback=callback)
    e = info.value
    assert (e.generation, e.checkpoint, e.num_generations) == (done, done, KILL_G)
    assert str(e) == f"interrupted at generation {done} of {KILL_G} (checkpoint {done})"
    assert len(e.result.records) == done
    assert checkpoint_steps(run)[-1] == done and _no_temporaries(run) == []
    for step in checkpoint_steps(run):
        assert verify_checkpoint(run / "checkpoints" / str(step)) is None, step
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error", CorruptCheckpointWarning)
        res = resume(run, host_objective, _strategy(), KILL_G, checkpoint_every=4,
                     progress=False, jit_objective=False)
    _assert_same_run(kill_reference, res)


SIGINT_G = 20
SIGINT_ARGS = ["--generations", str(SIGINT_G), "--population", "8", "--selected", "4",
               "--backend", "mujoco", "--checkpoint-every", "1", "--no-figures", "--set",
               "gait.num_steps=1"]


def test_cli_ctrl_c_then_resume(tmp_path, capsys):
    """Ctrl-C on a real ``edagait optimize`` (SIGINT once metrics.csv has 2 rows; a checkpoint
    every generation, so it often lands inside a save): exit status 130, on stderr only the
    plain progress lines of a log (no tqdm updates, no carriage returns) and one last line
    naming the generation and the resume command, no traceback; no orbax temporary folder;
    config.json records the interruption and the generations done, those of the newest
    checkpoint and of metrics.csv; then ``edagait resume`` finishes the run to SIGINT_G
    generations, each once, its stderr the log's progress lines and one line for the replay
    after the loop. The process runs with EDAGAIT_COMPILE_CACHE=0: no compilation cache is
    written, not even in the JAX_COMPILATION_CACHE_DIR it is given."""
    from edagait_jax import cli

    run = tmp_path / "run"
    # EDAGAIT_COMPILE_CACHE=0 (in _env) turns the compilation cache off altogether, also the one
    # a user's JAX_COMPILATION_CACHE_DIR (with a threshold JAX would write every program at)
    # would turn on: neither directory gets anything.
    caches = tmp_path / "xdg", tmp_path / "jax_cache"
    env = dict(_env(), XDG_CACHE_HOME=str(caches[0]), JAX_COMPILATION_CACHE_DIR=str(caches[1]),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    proc = subprocess.Popen(
        [sys.executable, "-m", "edagait_jax.cli", "optimize", "--out", str(run), *SIGINT_ARGS],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    err = sigint_when(proc, lambda: (run / "metrics.csv").is_file()
                      and len(_metrics_rows(run)) >= 2)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "\r" not in err, err
    *progress, last = err.strip().splitlines()
    m = re.fullmatch(rf"edagait: interrupted at generation (\d+) of {SIGINT_G}; the best gait "
                     rf"so far is in {re.escape(str(run / 'best_gait.json'))}; continue with: "
                     rf"edagait resume {re.escape(str(run))}", last)
    assert m, last
    assert all(line.startswith("EDA: generation ") for line in progress), progress
    done = int(m.group(1))
    assert 2 <= done < SIGINT_G
    assert _no_temporaries(run) == [] and checkpoint_steps(run)[-1] == done
    doc = json.loads((run / "config.json").read_text())
    assert doc["status"] == "interrupted" and doc["generations_done"] == done
    assert doc["generations_planned"] == SIGINT_G and doc["interrupted_during"] == "generations"
    assert [int(r["generation"]) for r in _metrics_rows(run)] == list(range(1, done + 1))
    assert json.loads((run / "best_gait.json").read_text())["status"] == "interrupted"
    assert not any(c.exists() for c in caches)

    capsys.readouterr()
    assert cli.main(["resume", str(run), "--no-figures", "--no-compile-cache"]) == 0
    err = capsys.readouterr().err.strip().splitlines()  # stderr: not a terminal
    progress = [line for line in err if line.startswith("EDA: generation ")]
    after = err[len(progress):]
    assert progress and err[:len(progress)] == progress, err
    assert progress[-1].startswith(f"EDA: generation {SIGINT_G}/{SIGINT_G}, ")
    # The steps after the loop say so, one line each: the replay, then the robustness check.
    assert after[0] == ("edagait: replaying the best and the nominal gait for 100 steps in "
                        "plain MuJoCo; writing best_gait.json")
    assert [line.split(":")[1].strip() for line in after[1:]] == ["robustness check",
                                                                  "robustness"], after
    assert [int(r["generation"]) for r in _metrics_rows(run)] == list(range(1, SIGINT_G + 1))
    doc = json.loads((run / "config.json").read_text())
    assert doc["status"] == "done" and doc["generations_done"] == SIGINT_G
    assert "interrupted_during" not in doc
    assert json.loads((run / "best_gait.json").read_text())["status"] == "complete"


# ----------------------------------------------------------------------------------------------
# Resource limits: chunked MJX evaluation (opt-in: the MJX CPU compile costs ~20-30 s a shape).


def test_chunked_mjx_equals_unchunked():
    """P = 5 evaluated in chunks of 2 (three lax.map steps, one padded) equals one vmap up to
    float32 rounding: XLA vectorizes a batch of 2 and one of 5 differently (1 ulp of one
    fitness measured on the 2-core CPU), which a falling gait's rollout amplifies in its
    metrics (70 % in one ZMP deviation), not in its rank; so the same feasibility, fitness to
    1e-6, the absurd gait's fitness exactly, and the metrics of the feasible gaits to 1e-5."""
    from edagait_jax.biped.gait import GaitConfig
    from edagait_jax.problem import BipedProblem

    gait = GaitConfig(num_steps=1)
    whole = BipedProblem(backend="mjx", gait=gait, chunk_size=None, reference=(1.0, 1.0))
    chunked = BipedProblem(backend="mjx", gait=gait, chunk_size=2, reference=(1.0, 1.0))
    rng = np.random.default_rng(0)
    x = (whole.nominal() + rng.normal(0, 0.01, (5, 18))).astype(np.float32)
    x[3] = np.nan  # an absurd gait in the middle of a chunk
    fa, ma = whole.evaluate(x)
    fb, mb = chunked.evaluate(x)
    np.testing.assert_allclose(np.asarray(fa), np.asarray(fb), rtol=1e-6)
    assert np.asarray(fa)[3] == np.asarray(fb)[3]
    np.testing.assert_array_equal(np.asarray(ma["violation"]) > 0,
                                  np.asarray(mb["violation"]) > 0)
    ok = np.asarray(ma["violation"]) == 0
    assert ok.sum() >= 2, ok
    for k in ma:
        np.testing.assert_allclose(np.asarray(ma[k])[ok], np.asarray(mb[k])[ok], rtol=1e-5,
                                   atol=1e-7, err_msg=k)
