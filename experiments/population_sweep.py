"""Population size study: evaluations per second and final best cost against P.

For each P in ``--populations`` (Q = P/2, the paper's alpha and sigma0), runs ``--generations``
generations from the nominal gait with the same code path as ``edagait sweep`` and reports the
throughput of the simulator backend (evaluations / s, compile excluded by a warm-up generation)
and the final best cost. Writes ``OUT/population_sweep.csv`` and ``OUT/population_sweep.png``.

Usage::

    python experiments/population_sweep.py                       # P in 10,20,40,80, 40 gens
    python experiments/population_sweep.py --populations 40,400,4000 --backend mjx   # on a GPU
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
COLUMNS = ("population", "selected", "generations", "evaluations", "wall_s", "evals_per_s",
           "best_cost", "zmp_dev", "torque", "steps_walked")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--populations", default="10,20,40,80")
    ap.add_argument("--generations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--out", default=str(ROOT / "runs" / "population_sweep"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = preset("paper").with_overrides({"eda.backend": args.backend,
                                           "eda.generations": args.generations})
    prob = runs.make_problem(base)
    prob.ensure_reference()
    nominal = np.asarray(prob.nominal(), np.float32)
    rows = []
    for p in [int(t) for t in args.populations.split(",")]:
        cfg = base.with_overrides({"eda.population": p, "eda.selected": max(2, p // 2),
                                   "eda.seed": args.seed})
        strategy = runs.make_strategy(cfg, prob)
        obj = runs.host_objective(prob)
        optimize(obj, strategy, jax.random.key(0), nominal, cfg.eda.sigma0, 1, progress=False,
                 jit_objective=False)  # warm-up: compile for this P
        t0 = time.perf_counter()
        res = optimize(obj, strategy, jax.random.key(cfg.eda.seed), nominal, cfg.eda.sigma0,
                       cfg.eda.generations, progress=False, jit_objective=False)
        wall = time.perf_counter() - t0
        (m,) = runs.evaluate_gaits(prob, np.asarray(res.state.best_solution)[None])
        evals = p * cfg.eda.generations
        rows.append(dict(population=p, selected=cfg.eda.selected, generations=cfg.eda.generations,
                         evaluations=evals, wall_s=round(wall, 2),
                         evals_per_s=round(evals / wall, 1), best_cost=m["cost"],
                         zmp_dev=m["zmp_dev"], torque=m["torque"],
                         steps_walked=m["steps_walked"]))
        print(f"P={p}: {evals / wall:.0f} evaluations/s, best cost {m['cost']:.4f}", flush=True)
    runs.write_csv(out / "population_sweep.csv", COLUMNS, rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ps = [r["population"] for r in rows]
    ax[0].plot(ps, [r["evals_per_s"] for r in rows], "o-")
    ax[0].set(xscale="log", xlabel="population P", ylabel="evaluations / s",
              title=f"throughput ({prob.backend} backend)")
    ax[1].plot(ps, [r["best_cost"] for r in rows], "o-")
    ax[1].set(xscale="log", yscale="log", xlabel="population P", ylabel="final best cost",
              title=f"best cost after {args.generations} generations")
    for a in ax:
        a.grid(alpha=0.3, which="both")
    fig.savefig(out / "population_sweep.png", dpi=120, bbox_inches="tight")
    print(format_table(rows, COLUMNS))
    print(f"population_sweep: wrote {out / 'population_sweep.csv'} and "
          f"{out / 'population_sweep.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
