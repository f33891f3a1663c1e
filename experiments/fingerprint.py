"""Fingerprint of a fixed-seed run on each backend: did a change alter any result bit?

    python experiments/fingerprint.py                      # prints one JSON line
    python experiments/fingerprint.py --check FILE.json    # exit 1 if anything differs

Runs ``edagait optimize`` twice through the CLI code path (seed 0): the native backend with the
paper preset for 10 generations, and MJX on this machine's default device with P = 16 for 3
generations and 1 step, then hashes (sha256) what a run leaves: ``metrics.csv`` without its
wall-clock column, ``distribution.csv``, the ``best_gait.json`` decision, metrics, long replay
and targets, and the arrays of the final checkpoint (strategy state, key, generation). A
refactoring that keeps behaviour unchanged keeps every hash.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
import tempfile
from pathlib import Path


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


def fingerprint(run: Path) -> dict[str, str]:
    with open(run / "metrics.csv", newline="") as f:
        metrics = [{k: v for k, v in r.items() if k != "elapsed_s"} for r in csv.DictReader(f)]
    dist = (run / "distribution.csv").read_text()
    gait = json.loads((run / "best_gait.json").read_text())
    steps = sorted(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())
    state = _restore_arrays(run / "checkpoints" / str(steps[-1]) / "state")
    return {
        "metrics_csv": _h(metrics),
        "distribution_csv": _h(dist),
        "best_decision": _h(gait["decision"]),
        "best_metrics": _h(gait["metrics"]),
        "long_replay": _h(gait.get("long_replay")),
        "targets": _h(gait["targets"]),
        "checkpoint_state": _h(state),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", help="a JSON file printed by an earlier run")
    ap.add_argument("--skip-mjx", action="store_true")
    a = ap.parse_args(argv)
    from edagait_jax.cli import main as edagait

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        runs = {"native": ["--preset", "paper", "--generations", "10", "--backend", "mujoco"]}
        if not a.skip_mjx:
            runs["mjx"] = ["--preset", "paper", "--generations", "3", "--population", "16",
                           "--selected", "8", "--backend", "mjx", "--set", "gait.num_steps=1",
                           "--set", "objective.replay_steps=20"]
        for name, args in runs.items():
            run = Path(tmp) / name
            rc = edagait(["optimize", *args, "--seed", "0", "--checkpoint-every", "5",
                          "--no-progress", "--no-figures", "--out", str(run)])
            if rc:
                return rc
            out[name] = fingerprint(run)
    print(json.dumps(out, sort_keys=True))
    if a.check:
        ref = json.loads(Path(a.check).read_text())
        diff = [f"{b}.{k}" for b in out for k in out[b] if ref.get(b, {}).get(k) != out[b][k]]
        print("IDENTICAL" if not diff else f"DIFFERENT: {', '.join(diff)}")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
