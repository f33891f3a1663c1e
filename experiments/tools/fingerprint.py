"""Fingerprint of fixed-seed runs on each backend: did a change alter any result bit?

    python experiments/tools/fingerprint.py                      # prints one JSON line
    python experiments/tools/fingerprint.py --check FILE.json    # exit 1 if anything differs
    python experiments/tools/fingerprint.py --against HEAD       # this tree against a commit's code
    python experiments/tools/fingerprint.py --only native,native_robust_preset   # a subset
    python experiments/tools/fingerprint.py --skip-mjx           # the native runs only

Runs ``edagait optimize`` through the CLI code path (seed 0, a checkpoint every 5 generations),
one run per key of :data:`RUNS`, and hashes (sha256) what each run leaves: ``metrics.csv``
without its wall-clock column, ``distribution.csv``, the ``best_gait.json`` decision, metrics,
long replay and targets, the arrays of the final checkpoint (strategy state, key, generation),
and, where the run ends with a robustness check, the check's result as ``best_gait.json``
(``robustness``) and ``config.json`` (``summary.robustness``) record it, without its seconds
(``wall_s``, a wall-clock time) and its ``note`` (a sentence for the reader). A file a run does
not write leaves its keys out (``--check`` then reports them). A refactoring that keeps
behaviour unchanged keeps every hash. The hashes are those of one machine and one set of
package versions: floating-point results move with the CPU's instruction set and the MuJoCo,
JAX and numpy builds, so a reference is made, and checked against, on the same machine:
``--against REV`` does both in one command, on any machine: it runs these runs first with the
package of commit ``REV`` (its ``edagait_jax`` and ``edagait`` modules exported by ``git
archive`` to a temporary folder put first on ``PYTHONPATH``; this script, the runs and the
installed dependencies are today's), then with the working tree's, and compares (``--against
HEAD`` before committing a refactoring: exit 1 if it moved a result bit).

The runs (the three ``mjx*`` ones on this machine's default device; ``--skip-mjx`` skips them):

* ``native``: the paper preset (PBILc, P = 40) for 10 generations, native MuJoCo.
* ``mjx``: the paper preset on MJX with P = 16 for 3 generations, 1 step and a 20-step replay.
  Both end with the default robustness check (200 robots).
* ``native_robust_preset``: ``--preset robust`` (CMA-ES, P = 40, over 8 robots redrawn every
  generation, the robust long-replay confirmation) for 3 generations, with 4 confirmation
  robots instead of 32 and a 4-robot check.
* ``native_robust_fixed_push``: the paper preset with ``--robust 3`` (3 robots drawn once from
  ``robust_seed`` 6, the same every generation) and pushes of up to 3 N
  (``robust.ranges.push``), 2 confirmation robots (pushed too: the confirmation's
  whole-replay path) and a 4-robot check, 3 generations.
* ``mjx_robust_preset``, ``mjx_robust_fixed_push``: the same two on MJX with 2 robots
  (``--robust 2``), P = 8, 2 generations, 1 step, 20-step replays, 2 confirmation robots and a
  4-robot check (the check and the confirmation replay in native MuJoCo on either backend).

The two native robust runs set ``objective.zc_margin`` to 2 cm: with the default 0 the nominal
gait and its neighbours are infeasible on almost every perturbed robot (the ZMP leaves the
support by a few millimetres), so a few generations would never reach a candidate and the
confirmation would go untested; at 2 cm both confirm gaits from the first generation on. The
MJX robust runs keep the objective of the ``mjx`` run (their 1-step objective reaches candidates
without it), so they reuse its compiled 16-row program and add three programs of their own: an
MJX compilation takes about 35 s of CPU here, most of a cold run's time. The check's size comes
from the arguments, never from ``$EDAGAIT_CHECK_ROBOTS`` (cleared here).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_PACKAGE_ENV = "EDAGAIT_FINGERPRINT_PACKAGE"  # --against's child: where its package must be

_NATIVE_ROBUST = ["--backend", "mujoco", "--generations", "3", "--check", "4",
                  "--set", "objective.zc_margin=0.02"]
_MJX_ROBUST = ["--backend", "mjx", "--generations", "2", "--population", "8", "--check", "4",
               "--set", "gait.num_steps=1", "--set", "objective.replay_steps=20"]
# The keys as every revision reads them (config.RENAMED_KEYS: robust.seed, robust.ranges.push,
# confirm.robots today), so that --against an older commit runs the same runs.
_FIXED_PUSH = ["--set", "objective.robust_seed=6", "--set", "objective.robust_push=3",
               "--set", "objective.confirm_robots=2"]

#: The runs, by name (the module docstring says what each covers): the arguments of ``edagait
#: optimize`` before the common ones (seed 0, ``--checkpoint-every 5``, no progress, no figures,
#: ``--out``). A name starting with ``mjx`` is an MJX run.
RUNS: dict[str, list[str]] = {
    "native": ["--preset", "paper", "--generations", "10", "--backend", "mujoco"],
    "mjx": ["--preset", "paper", "--generations", "3", "--population", "16", "--selected", "8",
            "--backend", "mjx", "--set", "gait.num_steps=1", "--set", "objective.replay_steps=20"],
    "native_robust_preset": ["--preset", "robust", *_NATIVE_ROBUST,
                             "--set", "objective.confirm_robots=4"],
    "native_robust_fixed_push": ["--preset", "paper", "--robust", "3", *_NATIVE_ROBUST,
                                 *_FIXED_PUSH],
    "mjx_robust_preset": ["--preset", "robust", "--robust", "2", *_MJX_ROBUST,
                          "--set", "objective.confirm_robots=2"],
    "mjx_robust_fixed_push": ["--preset", "paper", "--robust", "2", *_MJX_ROBUST, *_FIXED_PUSH],
}


def _h(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def _restore_arrays(path: Path) -> dict[str, str]:
    """sha256 of every array of an orbax checkpoint item (its files carry timestamps)."""
    import jax
    import numpy as np
    import orbax.checkpoint as ocp

    tree = ocp.StandardCheckpointer().restore(path.absolute())
    leaves = jax.tree_util.tree_leaves_with_path(tree)
    return {jax.tree_util.keystr(k): hashlib.sha256(np.asarray(v).tobytes()).hexdigest()
            for k, v in leaves}


def _json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _without_wall(check: dict | None) -> dict | None:
    """The check's results: without its wall time and its ``note`` (a sentence for the reader,
    which names modules and may be reworded without any result moving)."""
    return None if check is None else {k: v for k, v in check.items()
                                       if k not in ("wall_s", "note")}


def fingerprint(run: Path) -> dict[str, str]:
    out = {}
    if (run / "metrics.csv").is_file():
        with open(run / "metrics.csv", newline="") as f:
            metrics = [{k: v for k, v in r.items() if k != "elapsed_s"}
                       for r in csv.DictReader(f)]
        out["metrics_csv"] = _h(metrics)
    if (run / "distribution.csv").is_file():
        out["distribution_csv"] = _h((run / "distribution.csv").read_text())
    gait = _json(run / "best_gait.json")
    if gait is not None:
        out.update(best_decision=_h(gait["decision"]), best_metrics=_h(gait["metrics"]),
                   long_replay=_h(gait.get("long_replay")), targets=_h(gait["targets"]))
    ckpt = run / "checkpoints"
    steps = sorted(int(p.name) for p in ckpt.iterdir() if p.name.isdigit()) \
        if ckpt.is_dir() else []
    if steps:
        out["checkpoint_state"] = _h(_restore_arrays(ckpt / str(steps[-1]) / "state"))
    config = _json(run / "config.json") or {}
    checks = {"best_gait": _without_wall((gait or {}).get("robustness")),
              "config": _without_wall((config.get("summary") or {}).get("robustness"))}
    if any(v is not None for v in checks.values()):
        out["check"] = _h(checks)
    return out


def _last_json_line(text: str, where: str) -> dict:
    """The fingerprint in ``text``: its last JSON line (a file made by ``fingerprint.py >
    ref.json`` also holds the runs' own lines, the command line printing to stdout)."""
    lines = [ln for ln in text.splitlines() if ln.startswith("{")]
    if not lines:
        raise SystemExit(f"{where}: no fingerprint (a JSON line) in it")
    return json.loads(lines[-1])


def differences(out: dict, ref: dict) -> list[str]:
    """``run.key`` of every hash of ``out``'s runs that ``ref`` lacks or holds otherwise."""
    return [f"{b}.{k}" for b in out for k in sorted(set(out[b]) | set(ref.get(b, {})))
            if ref.get(b, {}).get(k) != out[b].get(k)]


def fingerprint_of_revision(rev: str, args: list[str]) -> dict:
    """The fingerprint of commit ``rev``'s package, on this machine: its ``edagait_jax`` and
    top-level modules exported to a temporary folder, first on ``PYTHONPATH`` of a child
    running this script (with ``args``: the same runs)."""
    res = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet",
                          f"{rev}^{{commit}}"], capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"--against {rev}: not a commit of {ROOT}")
    commit = res.stdout.strip()
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", commit],
                         capture_output=True, check=True).stdout
    with tempfile.TemporaryDirectory(prefix="fingerprint-") as tmp:
        with tarfile.open(fileobj=io.BytesIO(tar)) as t:
            t.extractall(tmp, members=[m for m in t.getmembers()
                                       if m.name.startswith("edagait_jax/")
                                       or (m.name.endswith(".py") and "/" not in m.name)],
                         filter="data")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in (tmp, os.environ.get("PYTHONPATH", "")) if p), **{_PACKAGE_ENV: tmp})
        print(f"fingerprint: the runs with the package of {commit[:12]} ({rev})",
              file=sys.stderr, flush=True)
        child = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args],
                               env=env, cwd=tmp, stdout=subprocess.PIPE, text=True)
        if child.returncode:
            raise SystemExit(f"--against {rev}: the runs with {commit[:12]}'s package ended "
                             f"with status {child.returncode}")
    return _last_json_line(child.stdout, f"--against {rev}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", help="a JSON file printed by an earlier run")
    ap.add_argument("--against", metavar="REV",
                    help="run the runs with commit REV's package first, then with this "
                         "tree's, and compare (exit 1 if anything differs)")
    ap.add_argument("--skip-mjx", action="store_true", help="skip every MJX run")
    ap.add_argument("--only", metavar="NAME[,NAME]",
                    help=f"run only these (of {', '.join(RUNS)})")
    a = ap.parse_args(argv)
    names = list(RUNS)
    if a.only:
        names = [n.strip() for n in a.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in RUNS]
        if unknown:
            ap.error(f"--only: unknown run(s) {', '.join(unknown)}; runs: {', '.join(RUNS)}")
    if a.skip_mjx:
        names = [n for n in names if not n.startswith("mjx")]
    if a.check and a.against:
        ap.error("--check and --against: one reference at a time")
    os.environ.pop("EDAGAIT_CHECK_ROBOTS", None)  # the check's size is the runs' own
    ref = fingerprint_of_revision(a.against, ["--only", ",".join(names)]) if a.against else None
    import edagait_jax
    from edagait_jax.cli import main as edagait

    want = os.environ.get(_PACKAGE_ENV)
    if want and not Path(edagait_jax.__file__).resolve().is_relative_to(Path(want).resolve()):
        raise SystemExit(f"--against: imported {edagait_jax.__file__}, not the revision's "
                         f"package in {want}")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            run, t0 = Path(tmp) / name, time.perf_counter()
            rc = edagait(["optimize", *RUNS[name], "--seed", "0", "--checkpoint-every", "5",
                          "--no-progress", "--no-figures", "--out", str(run)])
            if rc:
                return rc
            out[name] = fingerprint(run)
            print(f"fingerprint: {name} took {time.perf_counter() - t0:.0f} s", file=sys.stderr,
                  flush=True)
    print(json.dumps(out, sort_keys=True))
    if a.check:
        ref = _last_json_line(Path(a.check).read_text(), f"--check {a.check}")
    if ref is not None:
        diff = differences(out, ref)
        print("IDENTICAL" if not diff else f"DIFFERENT: {', '.join(diff)}")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
