"""Population size study: best cost and wall time against P, at fixed generations or budget.

For each P in ``--populations`` (Q = P/2, sigma0 of the paper preset, ``--learning-rate``),
one run from the nominal gait with the same code path as ``edagait optimize`` (eq. 12, the
feasibility-first rule, the long-replay confirmation of the best so far, which runs in native
MuJoCo on the host threads whatever the backend). Two designs, either or both:

* ``--generations G``: every P runs G generations (the budget grows with P);
* ``--budget B``: every P runs ``B // P`` generations (the same number of evaluations).

Wall time is the run's own (compile excluded by a one-generation warm-up at the same P, long
replays included, as a user meets them). Each row is appended to ``OUT/population_sweep.csv``
as it completes; ``--time-limit`` skips the remaining rows once that many seconds are spent.
Writes ``OUT/population_sweep.png``: best cost against P and against wall time.

Usage::

    python experiments/studies/population_sweep.py --quick --out /tmp/ps          # a smoke test
    python experiments/studies/population_sweep.py                               # P 10..80, 40 gens
    python experiments/studies/population_sweep.py --backend mjx --learning-rate 0.5 \\
        --populations 1024,4096,16384,65536 --generations 20 --budget 131072    # on a GPU
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

from edagait_jax import runs
from edagait_jax.config import preset
from edagait_jax.optimize import optimize
from edagait_jax.runs.sweeps import format_table
from edagait_jax.stats import pyplot, save_figure

ROOT = Path(__file__).resolve().parents[2]
MAKES = ("docs/results.md section 5 (what P is worth on a GPU): "
         "docs/figures/h100_population_sweep.png (--replot of an MJX and a native sweep) and its "
         "table; data: docs/data/h100_population_sweep_mjx.csv and "
         "docs/data/h100_population_sweep_native.csv")

COLUMNS = ("design", "backend", "device", "population", "selected", "learning_rate",
           "generations", "evaluations", "wall_s", "evals_per_s", "best_cost", "zmp_dev",
           "torque", "replay_walks", "long_replays")


def one_run(base, p, generations, alpha, seed):
    cfg = base.with_overrides({"eda.population": p, "eda.selected": max(2, p // 2),
                               "eda.learning_rate": alpha, "eda.seed": seed,
                               "eda.generations": generations})
    prob = runs.make_problem(cfg)
    prob.ensure_reference()
    nominal = np.asarray(prob.nominal(), np.float32)
    strategy = runs.strategy_from_config(cfg, prob)
    warm = runs.host_objective(prob, cfg)
    optimize(warm, strategy, jax.random.key(0), nominal, cfg.eda.sigma0, 1, progress=False,
             jit_objective=False)  # compile every program of this P
    obj = runs.host_objective(prob, cfg)
    t0 = time.perf_counter()
    res = optimize(obj, strategy, jax.random.key(seed), nominal, cfg.eda.sigma0, generations,
                   progress=False, jit_objective=False)
    wall = time.perf_counter() - t0
    (m,) = runs.evaluate_gaits(prob, np.asarray(res.state.best_solution)[None],
                               cfg.confirm.replay_steps)
    evals = p * generations
    return dict(backend=prob.backend, device=str(jax.local_devices()[0].device_kind),
                population=p, selected=cfg.eda.selected, learning_rate=alpha,
                generations=generations, evaluations=evals, wall_s=round(wall, 2),
                evals_per_s=round(evals / wall, 1), best_cost=m["cost"], zmp_dev=m["zmp_dev"],
                torque=m["torque"], replay_walks=m.get("replay_walks", float("nan")),
                long_replays=obj.num_replays)


def plot(rows, out):
    fig, ax = pyplot().subplots(1, 2, figsize=(11, 4))
    groups = sorted({(r["design"], r["backend"]) for r in rows})
    for design, backend in groups:
        rs = sorted((r for r in rows if (r["design"], r["backend"]) == (design, backend)),
                    key=lambda r: int(r["population"]))
        label = f"{backend}, {design}"
        ps = [int(r["population"]) for r in rs]
        cost = [float(r["best_cost"]) for r in rs]
        ax[0].plot(ps, cost, "o-", label=label)
        ax[1].plot([float(r["wall_s"]) for r in rs], cost, "o-", label=label)
        for r in rs:
            ax[1].annotate(f"P={int(r['population'])}", (float(r["wall_s"]), float(r["best_cost"])),
                           fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax[0].set(xscale="log", xlabel="population P", ylabel="best cost (eq. 12)",
              title="best cost against P")
    ax[1].set(xscale="log", xlabel="wall time of the run (s)", ylabel="best cost (eq. 12)",
              title="quality per wall-second")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "population_sweep.png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--populations", default="10,20,40,80")
    ap.add_argument("--generations", type=int, default=None,
                    help="fixed-generations design: G generations at every P")
    ap.add_argument("--budget", type=int, default=None,
                    help="fixed-budget design: B // P generations at every P")
    ap.add_argument("--learning-rate", type=float, default=None,
                    help="alpha (default: the paper preset's 0.01)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backend", default="auto", choices=("auto", "mujoco", "mjx"))
    ap.add_argument("--time-limit", type=float, default=None,
                    help="skip the remaining rows once this many seconds are spent")
    ap.add_argument("--out", default=str(ROOT / "runs" / "population_sweep"))
    ap.add_argument("--quick", action="store_true",
                    help="P = 8 and 16, 2 generations or a budget of 32, 10-step replays")
    ap.add_argument("--replot", nargs="+", metavar="CSV", default=None,
                    help="only draw OUT/population_sweep.png from these population_sweep.csv "
                         "files (e.g. an MJX and a native sweep together)")
    args = ap.parse_args(argv)
    if args.replot:
        rows = []
        for path in args.replot:
            with open(path) as fh:
                rows += list(csv.DictReader(fh))
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        plot(rows, out)
        print(f"population_sweep: drew {out / 'population_sweep.png'} from {len(rows)} rows")
        return 0
    over = {"eda.backend": args.backend}
    if args.quick:
        args.populations, over["confirm.replay_steps"] = "8,16", 10
        args.generations = args.generations or 2
        args.budget = args.budget or 32
    if args.generations is None and args.budget is None:
        args.generations = 40
    try:
        pops = [int(t) for t in args.populations.split(",")]
    except ValueError:
        ap.error(f"--populations: comma-separated integers, got {args.populations!r}")
    if any(p < 2 for p in pops):
        ap.error("--populations: every P must be >= 2")
    if args.budget is not None and args.budget < max(pops):
        ap.error(f"--budget {args.budget} is less than one generation of P = {max(pops)}")
    base = preset("paper").with_overrides(over)
    alpha = args.learning_rate if args.learning_rate is not None else base.eda.learning_rate
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "population_sweep.csv"
    new = not csv_path.exists()
    plan = ([("fixed generations", p, args.generations) for p in pops] if args.generations
            else []) + ([("fixed budget", p, args.budget // p) for p in pops] if args.budget
                        else [])
    t_start = time.perf_counter()
    rows = []
    for design, p, g in plan:
        if args.time_limit is not None and time.perf_counter() - t_start > args.time_limit:
            print(f"population_sweep: time limit reached, skipping {design} P={p}", flush=True)
            continue
        row = {"design": design, **one_run(base, p, g, alpha, args.seed)}
        rows.append(row)
        with open(csv_path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS)
            if new:
                w.writeheader()
                new = False
            w.writerow(row)
        print(f"{design}, P={p}, G={g}: {row['evals_per_s']:.0f} evaluations/s, "
              f"{row['wall_s']:.1f} s, best cost {row['best_cost']:.4f}", flush=True)
    if not rows:
        print("population_sweep: no run completed", file=sys.stderr)
        return 1
    with open(csv_path) as fh:
        all_rows = list(csv.DictReader(fh))
    plot(all_rows, out)
    print(format_table(rows, COLUMNS))
    print(f"population_sweep: wrote {csv_path} and {out / 'population_sweep.png'} "
          f"({os.cpu_count()} host threads)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
