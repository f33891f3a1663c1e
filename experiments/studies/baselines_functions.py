"""The strategies on 10-D sphere, Rosenbrock and Rastrigin at equal evaluation budgets.

A check of the implementations where figures are known (CMA-ES solves the 10-D sphere to 1e-8
in about 1,500-2,000 evaluations at its default population, the 10-D Rosenbrock in about 6,000-
7,000), and a first look at how PBILc at the paper's alpha compares with its relatives:

    python experiments/studies/baselines_functions.py --out runs/baselines_functions

Every method: the same start (mean 3 in every coordinate, sigma0 2), population P = 20 (Q = 10
where a method selects), G generations (budget P * G evaluations), 30 seeds vmapped in one
compiled ``run_scan`` per method and function. Random search samples N(start, sigma0^2) every
generation and keeps the best. Per method: median and interquartile range of the final best,
the share of seeds that reach the threshold (1e-8 on sphere and Rosenbrock, 1e-2 on Rastrigin,
whose global minimum is 0) and the median evaluations they needed, and the two-sided
Mann-Whitney U p-value of the final best against PBILc at the paper's alpha = 0.01.

Writes ``OUT/baselines_functions.csv``, ``OUT/baselines_functions.md`` and
``OUT/baselines_functions.png`` (median best-so-far with the interquartile band).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax import eda
from edagait_jax.loop import run_scan
from edagait_jax.stats import mann_whitney, markdown_table, median_iqr, pyplot, save_figure

MAKES = ("docs/results.md section 1 (the strategies on test functions): its tables and "
         "docs/figures/baselines_functions.png; data: docs/data/baselines_functions.csv")


def sphere(x):
    return jnp.sum(x**2, axis=-1)


def rosenbrock(x):
    return jnp.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2,
                   axis=-1)


def rastrigin(x):
    return 10.0 * x.shape[-1] + jnp.sum(x**2 - 10.0 * jnp.cos(2 * jnp.pi * x), axis=-1)


FUNCTIONS = {"sphere": (sphere, 1e-8), "rosenbrock": (rosenbrock, 1e-8),
             "rastrigin": (rastrigin, 1e-2)}
# name -> (registered strategy, keyword arguments); None: random search.
METHODS = {
    "PBILc, alpha 0.01 (paper)": ("pbilc", {"learning_rate": 0.01}),
    "PBILc, alpha 0.1": ("pbilc", {"learning_rate": 0.1}),
    "PBILc, alpha 0.5": ("pbilc", {"learning_rate": 0.5}),
    "UMDA-c, alpha 0.5": ("umda", {"learning_rate": 0.5}),
    "EMNA-global, alpha 0.5": ("emna", {"learning_rate": 0.5}),
    "CMA-ES (evosax)": ("cma_es", {}),
    "GA (evosax SimpleGA)": ("ga", {}),
    "random search": (None, {}),
}
REFERENCE = "PBILc, alpha 0.01 (paper)"


def random_search(f, keys, mean, sigma, p, g):
    """Best-so-far ``[S, G]`` of sampling N(mean, sigma^2) P times a generation."""
    def one(key):
        def body(best, k):
            x = mean + sigma * jax.random.normal(k, (p, mean.shape[0]))
            best = jnp.minimum(best, jnp.min(f(x)))
            return best, best

        _, hist = jax.lax.scan(body, jnp.inf, jax.random.split(key, g))
        return hist

    return jax.jit(jax.vmap(one))(keys)


def run_method(name, f, keys, mean, sigma, p, q, g):
    strategy_name, kw = METHODS[name]
    if strategy_name is None:
        return np.asarray(random_search(f, keys, mean, sigma, p, g))
    if "num_selected" in eda.STRATEGY_INFO[strategy_name].kwargs:  # not CMA-ES, the GA
        kw = {"num_selected": q, **kw}
    s = eda.make_strategy(strategy_name, num_dims=mean.shape[0], population_size=p, **kw)
    fn = jax.jit(jax.vmap(lambda k: run_scan(s, f, k, mean, sigma, g)[1]["best_so_far"]))
    return np.asarray(fn(keys))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", default="runs/baselines_functions")
    ap.add_argument("--dims", type=int, default=10)
    ap.add_argument("--population", type=int, default=20)
    ap.add_argument("--generations", type=int, default=500)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--quick", action="store_true",
                    help="sphere only, 3-D, P = 8, 5 generations, 2 seeds: a smoke test")
    args = ap.parse_args(argv)
    functions = FUNCTIONS
    if args.quick:
        args.dims, args.population, args.generations, args.seeds = 3, 8, 5, 2
        functions = {"sphere": FUNCTIONS["sphere"]}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    p, g, q = args.population, args.generations, args.population // 2
    mean = jnp.full((args.dims,), 3.0)
    sigma = 2.0
    keys = jax.random.split(jax.random.key(0), args.seeds)
    rows, curves = [], {}
    for fname, (f, threshold) in functions.items():
        results = {}
        for name in METHODS:
            t0 = time.perf_counter()
            hist = run_method(name, f, keys, mean, sigma, p, q, g)  # [S, G]
            results[name] = hist
            curves[(fname, name)] = hist
            print(f"{fname:>10} {name:>26}: median final {np.median(hist[:, -1]):.3g} "
                  f"({time.perf_counter() - t0:.1f} s)", flush=True)
        ref = results[REFERENCE][:, -1]
        for name, hist in results.items():
            final = hist[:, -1]
            reached = hist <= threshold
            ok = reached.any(axis=1)
            first = np.where(ok, reached.argmax(axis=1), -1)
            evals = (first[ok] + 1) * p
            pval = (float("nan") if name == REFERENCE
                    else float(mann_whitney(final, ref).pvalue))
            med, q25, q75 = median_iqr(final)
            rows.append(dict(
                function=fname, method=name, dims=args.dims, population=p, generations=g,
                budget=p * g, seeds=args.seeds, median_best=med, q25=q25, q75=q75,
                threshold=threshold, reached_share=float(ok.mean()),
                median_evals_to_threshold=float(np.median(evals)) if ok.any() else float("nan"),
                mannwhitney_p_vs_paper=pval))
    with open(out / "baselines_functions.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"{args.dims}-D, P = {p} (Q = {q}), {g} generations = {p * g:,} evaluations, "
             f"{args.seeds} seeds, start mean 3, sigma0 2; jax {jax.__version__}, "
             f"{jax.devices()[0].device_kind}.", ""]
    for fname in functions:
        thr = functions[fname][1]
        cells = []
        for r in rows:
            if r["function"] != fname:
                continue
            ev = r["median_evals_to_threshold"]
            pv = r["mannwhitney_p_vs_paper"]
            cells.append([r["method"], f"{r['median_best']:.3g}",
                          f"{r['q25']:.3g} to {r['q75']:.3g}", f"{r['reached_share']:.0%}",
                          "-" if np.isnan(ev) else f"{ev:,.0f}",
                          "-" if np.isnan(pv) else f"{pv:.2g}"])
        lines += [f"**{fname}** (threshold {thr:g})", "", *markdown_table(
            ["method", "median final best", "IQR", "reached threshold",
             "median evaluations to it", "Mann-Whitney p vs paper PBILc"], cells, "lrrrrr"), ""]
    (out / "baselines_functions.md").write_text("\n".join(lines))
    print("\n".join(lines))
    fig, axes = pyplot().subplots(1, len(functions), figsize=(5 * len(functions), 4),
                                  squeeze=False)
    axes = axes[0]
    x = (np.arange(g) + 1) * p
    for ax, fname in zip(axes, functions, strict=True):
        for name in METHODS:
            med, lo, hi = median_iqr(np.maximum(curves[(fname, name)], 1e-12), axis=0)
            (line,) = ax.plot(x, med, label=name, lw=1.2)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
        ax.set_yscale("log")
        ax.set_title(f"{args.dims}-D {fname}: median best-so-far, IQR band")
        ax.set_xlabel("evaluations")
        ax.axhline(FUNCTIONS[fname][1], color="k", ls=":", lw=0.8)
    axes[0].set_ylabel("best-so-far f")
    axes[-1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    save_figure(fig, out / "baselines_functions.png")
    print(f"wrote {out}/baselines_functions.{{csv,md,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
