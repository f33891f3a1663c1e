"""Hyperparameter study of PBILc on the gait: alpha x Q/P, sigma0, and P at a fixed budget.

    python experiments/studies/hparam_study.py --out runs/hparam_study          # ~20 min on 2 cores
    python experiments/studies/hparam_study.py --quick --out /tmp/hs            # a smoke test

Every run starts from the nominal gait (the paper preset otherwise: eq. 12 with beta_f 0.5, the
feasibility-first rule, the long-replay confirmation) and spends the same budget of
``--budget`` evaluations (default 4,000: P = 40 for 100 generations). Three studies:

* ``alpha_q``: alpha in ``--alphas`` x Q/P in ``--ratios`` at P = 40, sigma0 0.02 rad;
* ``sigma0``: sigma0 in ``--sigmas`` x alpha in {0.01 (the paper's), the best alpha of
  ``alpha_q``} at P = 40, Q = 20;
* ``population``: P in ``--populations`` (Q = P/2, ``budget // P`` generations) at that best
  alpha, sigma0 0.02.

``--seeds`` seeds a cell. The runs that share a shape are one vmapped program
(:func:`edagait_jax.sweep.vmapped_runs`, alpha and sigma0 traced): one program per Q in
``alpha_q``, one for all of ``sigma0``, one per P in ``population``. Per cell: median and
interquartile range of the final best cost. Writes, as each program ends,
``OUT/hparam_study.csv`` (one row per run), then ``OUT/hparam_cells.csv`` (one row per cell),
``OUT/hparam_study.md`` and ``OUT/hparam_study.png`` (a heat map of alpha x Q/P and the curves
of sigma0 and P).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import jax
import numpy as np

from edagait_jax import runs
from edagait_jax.config import preset
from edagait_jax.stats import markdown_table, median_iqr, pyplot, save_figure
from edagait_jax.sweep import vmapped_runs

MAKES = ("docs/results.md section 6 (hyperparameters of PBILc on the gait): its tables and "
         "docs/figures/hparam_study.png; data: docs/data/hparam_study.csv and "
         "docs/data/hparam_cells.csv")

RUN_COLUMNS = ("study", "population", "selected", "ratio", "learning_rate", "sigma0", "seed",
               "generations", "evaluations", "best_cost", "program_wall_s")


def floats(text):
    return [float(t) for t in text.split(",") if t.strip()]


def program(base, p, q, generations, cells, seeds):
    """One vmapped program: ``cells`` = [(alpha, sigma0)], each run with every seed."""
    cfg = base.with_overrides({"eda.population": p, "eda.selected": q,
                               "eda.generations": generations})
    prob = runs.make_problem(cfg)
    prob.ensure_reference()
    strategy = runs.strategy_from_config(cfg, prob)
    nominal = np.asarray(prob.nominal(), np.float32)
    plan = [(a, s, seed) for a, s in cells for seed in seeds]
    t0 = time.perf_counter()
    _, hist = vmapped_runs(runs.host_objective(prob, cfg), strategy, [r[2] for r in plan],
                           [r[0] for r in plan], nominal, 0.0, generations,
                           stds=[r[1] for r in plan])
    wall = time.perf_counter() - t0
    final = np.asarray(hist)[-1]
    return [dict(population=p, selected=q, ratio=round(q / p, 4), learning_rate=a, sigma0=s,
                 seed=seed, generations=generations, evaluations=p * generations,
                 best_cost=float(final[i]), program_wall_s=round(wall, 1))
            for i, (a, s, seed) in enumerate(plan)]


def cell_table(rows, keys):
    cells = {}
    for r in rows:
        cells.setdefault(tuple(r[k] for k in keys), []).append(r["best_cost"])
    out = []
    for k, v in cells.items():
        med, q25, q75 = median_iqr(v)
        out.append({**dict(zip(keys, k, strict=True)), "runs": len(v), "median": med,
                    "q25": q25, "q75": q75})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", default="runs/hparam_study")
    ap.add_argument("--budget", type=int, default=4000, help="evaluations a run")
    ap.add_argument("--seeds", type=int, default=4, help="seeds a cell (0, 1, ...)")
    ap.add_argument("--alphas", default="0.005,0.01,0.05,0.1,0.2,0.5")
    ap.add_argument("--ratios", default="0.1,0.25,0.5", help="Q/P values")
    ap.add_argument("--sigmas", default="0.01,0.02,0.05,0.1")
    ap.add_argument("--populations", default="20,40,80,160,320")
    ap.add_argument("--studies", default="alpha_q,sigma0,population")
    ap.add_argument("--backend", default="mujoco", choices=("auto", "mujoco", "mjx"))
    ap.add_argument("--quick", action="store_true",
                    help="budget 16, 1 seed, two values of each, 10-step replays: a smoke test")
    args = ap.parse_args(argv)
    over = {"eda.backend": args.backend}
    if args.quick:
        args.budget, args.seeds = 16, 1
        args.alphas, args.ratios, args.sigmas, args.populations = "0.01,0.5", "0.25,0.5", \
            "0.02,0.05", "4,8"
        over["confirm.replay_steps"] = 10
    studies = [s.strip() for s in args.studies.split(",") if s.strip()]
    unknown = set(studies) - {"alpha_q", "sigma0", "population"}
    if unknown:
        ap.error(f"--studies: unknown {sorted(unknown)}")
    base = preset("paper").with_overrides(over)
    seeds = list(range(args.seeds))
    p0 = 8 if args.quick else 40
    if args.budget < max([p0] + [int(p) for p in floats(args.populations)]):
        ap.error("--budget must allow one generation of the largest population")
    sigma_default = base.eda.sigma0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []

    def save(new, study):
        for r in new:
            r["study"] = study
        rows.extend(new)
        with open(out / "hparam_study.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=RUN_COLUMNS)
            w.writeheader()
            w.writerows(rows)
        print(f"{study}: {len(new)} runs, program {new[0]['program_wall_s']} s", flush=True)

    alphas = floats(args.alphas)
    best_alpha = 0.5 if 0.5 in alphas else alphas[-1]
    if "alpha_q" in studies:
        for ratio in floats(args.ratios):
            q = max(2, round(ratio * p0))
            save(program(base, p0, q, args.budget // p0,
                         [(a, sigma_default) for a in alphas], seeds), "alpha_q")
        aq = cell_table([r for r in rows if r["study"] == "alpha_q"],
                        ("learning_rate", "ratio"))
        best_alpha = min(aq, key=lambda c: c["median"])["learning_rate"]
    if "sigma0" in studies:
        cells = [(a, s) for a in sorted({base.eda.learning_rate, best_alpha})
                 for s in floats(args.sigmas)]
        save(program(base, p0, p0 // 2, args.budget // p0, cells, seeds), "sigma0")
    if "population" in studies:
        for p in [int(t) for t in floats(args.populations)]:
            save(program(base, p, max(2, p // 2), args.budget // p,
                         [(best_alpha, sigma_default)], seeds), "population")

    tables = {
        "alpha_q": cell_table([r for r in rows if r["study"] == "alpha_q"],
                              ("learning_rate", "ratio")),
        "sigma0": cell_table([r for r in rows if r["study"] == "sigma0"],
                             ("learning_rate", "sigma0")),
        "population": cell_table([r for r in rows if r["study"] == "population"],
                                 ("population", "learning_rate")),
    }
    cell_rows = [{"study": k, **c} for k, v in tables.items() for c in v]
    keys = ["study", "learning_rate", "ratio", "sigma0", "population", "runs", "median", "q25",
            "q75"]
    with open(out / "hparam_cells.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        w.writerows(cell_rows)
    lines = [f"Budget {args.budget:,} evaluations a run, {args.seeds} seeds a cell, backend "
             f"{runs.make_problem(base).backend}, jax {jax.__version__}; the best alpha of "
             f"alpha x Q/P: {best_alpha:g}.", ""]
    heads = {"alpha_q": ("alpha", "Q/P"), "sigma0": ("alpha", "sigma0 (rad)"),
             "population": ("P", "alpha")}
    for study, cells in tables.items():
        if not cells:
            continue
        a, b = heads[study]
        ka, kb = [k for k in cells[0] if k not in ("runs", "median", "q25", "q75")]
        lines += [f"**{study}**", "", *markdown_table(
            [a, b, "median best cost", "IQR", "runs"],
            [[f"{c[ka]:g}", f"{c[kb]:g}", f"{c['median']:.4f}",
              f"{c['q25']:.4f} to {c['q75']:.4f}", c["runs"]]
             for c in sorted(cells, key=lambda c: (c[ka], c[kb]))], "rrrrr"), ""]
    (out / "hparam_study.md").write_text("\n".join(lines))
    print("\n".join(lines))
    plot(tables, out)
    print(f"wrote {out}/hparam_study.{{csv,md,png}} and hparam_cells.csv")
    return 0


def plot(tables, out):
    fig, ax = pyplot().subplots(1, 3, figsize=(15, 4.2))
    aq = tables["alpha_q"]
    if aq:
        al = sorted({c["learning_rate"] for c in aq})
        ra = sorted({c["ratio"] for c in aq})
        grid = np.full((len(ra), len(al)), np.nan)
        for c in aq:
            grid[ra.index(c["ratio"]), al.index(c["learning_rate"])] = c["median"]
        im = ax[0].imshow(grid, origin="lower", cmap="viridis_r", aspect="auto")
        for i in range(len(ra)):
            for j in range(len(al)):
                ax[0].text(j, i, f"{grid[i, j]:.3f}", ha="center", va="center", fontsize=8,
                           color="w" if grid[i, j] > np.nanmean(grid) else "k")
        ax[0].set_xticks(range(len(al)), [f"{a:g}" for a in al])
        ax[0].set_yticks(range(len(ra)), [f"{r:g}" for r in ra])
        ax[0].set(xlabel="alpha", ylabel="Q/P", title="median best cost, P = 40")
        fig.colorbar(im, ax=ax[0])
    sg = tables["sigma0"]
    for a in sorted({c["learning_rate"] for c in sg}):
        cs = sorted((c for c in sg if c["learning_rate"] == a), key=lambda c: c["sigma0"])
        x = [c["sigma0"] for c in cs]
        (ln,) = ax[1].plot(x, [c["median"] for c in cs], "o-", label=f"alpha {a:g}")
        ax[1].fill_between(x, [c["q25"] for c in cs], [c["q75"] for c in cs],
                           color=ln.get_color(), alpha=0.2, lw=0)
    ax[1].set(xscale="log", xlabel="sigma0 (rad)", ylabel="best cost (eq. 12)",
              title="sigma0: median and IQR")
    pp = sorted(tables["population"], key=lambda c: c["population"])
    if pp:
        x = [c["population"] for c in pp]
        ax[2].plot(x, [c["median"] for c in pp], "o-")
        ax[2].fill_between(x, [c["q25"] for c in pp], [c["q75"] for c in pp], alpha=0.2, lw=0)
    ax[2].set(xscale="log", xlabel="P (Q = P/2), same budget", ylabel="best cost (eq. 12)",
              title="population at a fixed budget")
    for a in ax[1:]:
        a.grid(alpha=0.3, which="both")
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "hparam_study.png")


if __name__ == "__main__":
    sys.exit(main())
