"""Stability against energy: the front of ZMP deviation against torque as beta_f sweeps [0, 1].

    python experiments/pareto_front.py --out runs/pareto_front     # about 5 minutes on 2 cores

One ``edagait optimize`` run per beta_f (the paper preset: PBILc, P = 40, Q = 20, alpha 0.01,
200 generations, seed 0, native backend; eq. 12 with beta_g = 1 - beta_f), each run's emitted
best gait (confirmed by the 100-step plain-MuJoCo replay) scored by its two terms: the mean ZMP
deviation f (m^2) and the mean summed |torque| g (N*m) over the sample poses. The figure marks
the non-dominated gaits, the paper's balance beta_f = 0.5 (this package's default) and the knee
(the front point farthest from the chord between its two ends, in coordinates normalized by the
nominal gait), and ``OUT/pareto_front.md`` lists every run. The stick strips and ZMP plots of
the gaits at both ends and at the knee are each run's ``figures/sticks.png`` and
``figures/fig6_zmp.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run(beta: float, out: Path, generations: int, seed: int) -> dict:
    run_dir = out / f"beta_{beta:.2f}"
    cmd = [sys.executable, "-m", "edagait_jax.cli", "optimize", "--preset", "paper",
           "--beta-f", f"{beta:g}", "--seed", str(seed), "--generations", str(generations),
           "--no-video", "--no-progress", "--out", str(run_dir), "--overwrite"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    doc = json.loads((run_dir / "best_gait.json").read_text())
    m, n = doc["metrics"], doc["nominal_metrics"]
    return dict(beta_f=beta, zmp_dev=m["zmp_dev"], torque=m["torque"], cost=m["cost"],
                walks=bool(doc["long_replay"]["walks"]), nominal_zmp_dev=n["zmp_dev"],
                nominal_torque=n["torque"], wall_s=time.perf_counter() - t0, run=str(run_dir))


def nondominated(f, g) -> np.ndarray:
    idx = np.arange(len(f))
    return np.array([not np.any((f <= f[i]) & (g <= g[i]) & ((f < f[i]) | (g < g[i])))
                     for i in idx])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/pareto_front")
    ap.add_argument("--betas", type=int, default=11, help="beta_f values, evenly in [0, 1]")
    ap.add_argument("--generations", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for beta in np.linspace(0.0, 1.0, args.betas):
        r = run(float(beta), out, args.generations, args.seed)
        rows.append(r)
        print(json.dumps(r), flush=True)
    f = np.array([r["zmp_dev"] for r in rows])
    g = np.array([r["torque"] for r in rows])
    f0, g0 = rows[0]["nominal_zmp_dev"], rows[0]["nominal_torque"]
    front = nondominated(f, g)
    fn, gn = f / f0, g / g0
    pts = np.flatnonzero(front)
    order = pts[np.argsort(fn[pts])]
    a, b = np.array([fn[order[0]], gn[order[0]]]), np.array([fn[order[-1]], gn[order[-1]]])
    chord = b - a
    dist = [abs(chord[0] * (gn[i] - a[1]) - chord[1] * (fn[i] - a[0])) / max(
        np.linalg.norm(chord), 1e-12) for i in order]
    knee = int(order[int(np.argmax(dist))])
    lines = ["| beta_f | ZMP deviation (m^2) | torque (N*m) | cost (eq. 12) | on the front | "
             "walks 100 steps | run |", "|---:|---:|---:|---:|---|---|---|"]
    for i, r in enumerate(rows):
        tag = "knee" if i == knee else ("yes" if front[i] else "")
        lines.append(f"| {r['beta_f']:.1f} | {r['zmp_dev']:.3g} | {r['torque']:.3f} | "
                     f"{r['cost']:.3f} | {tag} | {'yes' if r['walks'] else 'no'} | "
                     f"{Path(r['run']).name} |")
    lines.append(f"\nnominal gait: ZMP deviation {f0:.3g} m^2, torque {g0:.3f} N*m")
    (out / "pareto_front.md").write_text("\n".join(lines) + "\n")
    (out / "pareto_front.json").write_text(json.dumps(dict(rows=rows, knee=knee), indent=1))
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
    ax.plot(f[order], g[order], "-", color="0.6", lw=1, zorder=1)
    sc = ax.scatter(f, g, c=[r["beta_f"] for r in rows], cmap="viridis", s=40, zorder=2)
    ax.scatter(f[~front], g[~front], facecolors="none", edgecolors="r", s=90, zorder=3,
               label="dominated")
    half = int(np.argmin(np.abs(np.array([r["beta_f"] for r in rows]) - 0.5)))
    ax.scatter([f[half]], [g[half]], marker="s", facecolors="none", edgecolors="k", s=140,
               zorder=3, label="paper's balance, beta_f = 0.5")
    ax.scatter([f[knee]], [g[knee]], marker="*", color="orange", s=220, zorder=4, label="knee")
    ax.scatter([f0], [g0], marker="x", color="k", s=60, label="nominal gait")
    fig.colorbar(sc, ax=ax, label="beta_f")
    ax.set_xlabel("mean ZMP deviation f (m^2)")
    ax.set_ylabel("mean summed |torque| g (N*m)")
    ax.set_title("Best gait of each beta_f (paper preset, seed 0)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "pareto_front.png")
    print(f"wrote {out}/pareto_front.{{md,json,png}}; knee beta_f = {rows[knee]['beta_f']:.1f}")


if __name__ == "__main__":
    main()
