"""Hyperparameter study: learning rate alpha x ZMP weight beta_f (beta_g = 1 - beta_f).

A small grid (default alpha in 0.01, 0.05, 0.2 and beta_f in 0.25, 0.5, 0.75, P=40, Q=20,
``--generations`` 40, one seed) run with the CLI's code path; each cell reports the final best
cost under its own beta_f and the learned gait's raw ZMP deviation and torque, which are what
beta_f trades against each other. Writes ``OUT/hparam_study.csv`` and a heatmap
``OUT/hparam_study.png``.

Usage::

    python experiments/hparam_study.py
    python experiments/hparam_study.py --alphas 0.01,0.1 --betas 0.2,0.8 --generations 100
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

from edagait_jax import runs
from edagait_jax.config import preset
from edagait_jax.optimize import optimize
from edagait_jax.runs.sweeps import format_table

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("learning_rate", "beta_f", "best_cost", "zmp_dev", "torque", "steps_walked",
           "wall_s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alphas", default="0.01,0.05,0.2")
    ap.add_argument("--betas", default="0.25,0.5,0.75")
    ap.add_argument("--generations", type=int, default=40)
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--out", default=str(ROOT / "runs" / "hparam_study"))
    args = ap.parse_args(argv)
    alphas = [float(t) for t in args.alphas.split(",")]
    betas = [float(t) for t in args.betas.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for b in betas:
        base = preset("paper").with_overrides({
            "eda.backend": args.backend, "eda.generations": args.generations,
            "eda.population": args.population, "eda.selected": max(2, args.population // 2),
            "eda.seed": args.seed, "objective.beta_f": b})
        prob = runs.make_problem(base)
        prob.ensure_reference()
        nominal = np.asarray(prob.nominal(), np.float32)
        for a in alphas:
            cfg = base.with_overrides({"eda.learning_rate": a})
            t0 = time.perf_counter()
            res = optimize(runs.host_objective(prob), runs.make_strategy(cfg, prob),
                           jax.random.key(cfg.eda.seed), nominal, cfg.eda.sigma0,
                           cfg.eda.generations, progress=False, jit_objective=False)
            (m,) = runs.evaluate_gaits(prob, np.asarray(res.state.best_solution)[None])
            rows.append(dict(learning_rate=a, beta_f=b, best_cost=m["cost"],
                             zmp_dev=m["zmp_dev"], torque=m["torque"],
                             steps_walked=m["steps_walked"],
                             wall_s=round(time.perf_counter() - t0, 2)))
            print(f"alpha={a} beta_f={b}: best cost {m['cost']:.4f}", flush=True)
    runs.write_csv(out / "hparam_study.csv", COLUMNS, rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.array([[next(r["best_cost"] for r in rows
                           if r["learning_rate"] == a and r["beta_f"] == b) for a in alphas]
                     for b in betas])
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    im = ax.imshow(np.log10(grid), cmap="viridis_r", origin="lower")
    for i in range(len(betas)):
        for j in range(len(alphas)):
            ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", color="w", fontsize=9)
    ax.set_xticks(range(len(alphas)), [str(a) for a in alphas])
    ax.set_yticks(range(len(betas)), [str(b) for b in betas])
    ax.set(xlabel="learning rate alpha", ylabel="beta_f (beta_g = 1 - beta_f)",
           title=f"final best cost, {args.generations} generations")
    fig.colorbar(im, label="log10 cost")
    fig.savefig(out / "hparam_study.png", dpi=120, bbox_inches="tight")
    print(format_table(rows, COLUMNS))
    print(f"hparam_study: wrote {out / 'hparam_study.csv'} and {out / 'hparam_study.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
