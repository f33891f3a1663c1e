"""Do the gaits the optimizer hands over keep walking? A long plain-MuJoCo replay of each seed's
``best_gait.json``.

    python experiments/studies/emitted_gaits.py --seeds 20 --generations 200 --out runs/emitted-200
    python experiments/studies/emitted_gaits.py --seeds 20 --generations 20 --out runs/emitted-20

For each seed, ``edagait optimize`` (the paper preset unless ``--preset``) writes a run; then
``best_gait.json`` is replayed on its ``model.xml`` with nothing but ``mujoco`` (no edagait
code): at control step k, ``ctrl = targets[k % num_targets]``. A replay *walks* while the hip
stays above 70 % of its starting height, the torso pitch within 45 degrees and the state finite.
Prints one line per seed and the share of seeds whose emitted gait walks ``--replay-steps``
steps; writes ``emitted.csv`` and ``emitted.json`` under ``--out``.

Only the command line and plain MuJoCo are used, so the same script measures any version of the
package (``PYTHONPATH=/path/to/old/checkout python experiments/studies/emitted_gaits.py ...``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np


def plain_replay(run_dir: Path, num_steps: int, height_ratio: float = 0.7,
                 max_pitch: float = math.pi / 4) -> tuple[int, float]:
    """``(steps walked, distance in m)`` of ``run_dir/best_gait.json`` replayed in plain MuJoCo."""
    gait = json.loads((run_dir / "best_gait.json").read_text())
    model = mujoco.MjModel.from_xml_path(str(run_dir / "model.xml"))
    data = mujoco.MjData(model)
    data.qpos[:] = gait["initial_qpos"]
    data.qvel[:] = gait["initial_qvel"]
    targets = np.asarray(gait["targets"])
    per_step = round(gait["step_time"] / gait["dt"])
    z0, x0 = data.qpos[1], data.qpos[0]
    for k in range(num_steps * per_step):
        data.ctrl[:] = targets[k % len(targets)]
        mujoco.mj_step(model, data)
        ok = (np.all(np.isfinite(data.qpos)) and data.qpos[1] > height_ratio * z0
              and abs(data.qpos[2]) < max_pitch)
        if not ok:
            return k // per_step, float(data.qpos[0] - x0)
    return num_steps, float(data.qpos[0] - x0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Makes the shares of emitted gaits that walk in docs/objective.md (Every emitted "
               "gait keeps walking: the long-replay confirmation).")
    ap.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--generations", type=int, default=200)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--replay-steps", type=int, default=100)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default="runs/emitted")
    a = ap.parse_args(argv)
    from edagait_jax.cli import main as edagait

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        run = out / f"seed{seed}"
        cmd = ["optimize", "--preset", a.preset, "--seed", str(seed), "--generations",
               str(a.generations), "--no-progress", "--no-figures", "--overwrite",
               "--out", str(run)]
        for s in a.set:
            cmd += ["--set", s]
        t0 = time.perf_counter()
        rc = edagait(cmd)
        wall = time.perf_counter() - t0
        if rc != 0:
            print(f"seed {seed}: edagait optimize exited {rc}", file=sys.stderr)
            return rc
        doc = json.loads((run / "best_gait.json").read_text())
        steps, dist = plain_replay(run, a.replay_steps)
        m = doc.get("metrics") or {}
        row = dict(seed=seed, cost=m.get("cost"), steps_walked=steps, distance=round(dist, 4),
                   walks=int(steps >= a.replay_steps), wall_s=round(wall, 2))
        rows.append(row)
        print(f"seed {seed}: cost {row['cost']:.4f}, replay {steps}/{a.replay_steps} steps, "
              f"{dist:.3f} m ({wall:.1f} s)", flush=True)
    share = sum(r["walks"] for r in rows) / len(rows)
    summary = dict(preset=a.preset, generations=a.generations, seeds=len(rows),
                   replay_steps=a.replay_steps, share_walking=share, sets=a.set, rows=rows)
    with open(out / "emitted.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "emitted.json").write_text(json.dumps(summary, indent=1))
    print(f"{sum(r['walks'] for r in rows)} of {len(rows)} emitted gaits walk "
          f"{a.replay_steps} steps ({100 * share:.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
