"""The strategies on the gait at equal evaluation budgets, from the same starting gait.

    python experiments/studies/baselines_gait.py --out runs/baselines_gait      # ~30 min on 2 cores
    python experiments/studies/baselines_gait.py --quick --out /tmp/bg              # a smoke test
    python experiments/studies/baselines_gait.py --backend mjx --batch --out runs/bg_gpu  # on a GPU

Every method starts from the nominal IK gait with the paper preset's sigma0 (0.02 rad in every
key-pose angle), samples P = 40 gaits a generation for G generations (budget P * G evaluations of
eq. 12), and is run for ``--seeds`` seeds (0, 1, ...). The seeds of one method are vmapped in one
program (:func:`edagait_jax.sweep.vmapped_runs`): each generation evaluates the R x P gaits of all
seeds as one batch on the chosen backend. With ``--batch`` all methods run in one program
(:func:`edagait_jax.sweep.vmapped_groups`): each generation evaluates the gaits of every method's
seeds as one batch (7 methods x 30 seeds x P = 40: 8,400 gaits), what fills a GPU; a run samples
exactly as it does alone, and only its wall time is then the whole program's.
Every run uses the same objective as ``edagait optimize``: eq. 12 with the feasibility-first
rule and the long-replay confirmation, so a run's best-so-far is always a gait that walked the
100-step plain-MuJoCo replay.

Methods: PBILc at the paper's alpha 0.01 and at alpha 0.5 (the best of the alpha study, docs/
results.md section 3), UMDA-c and EMNA-global at alpha 0.5, evosax CMA-ES and SimpleGA at their
defaults (sigma0 as their initial step size), and random search: N(nominal, sigma0^2) clipped to
the joint bounds every generation, the best confirmed gait kept (PBILc with alpha = 0 would be the
same, but alpha must be in (0, 1]).

Per method: median and interquartile range of the final best cost; the share of runs whose
emitted gait is feasible and walks 100 steps in a fresh plain-MuJoCo replay (checked again here,
after the run); the share of runs that reach ``--threshold`` and the median evaluations they
needed; and the two-sided Mann-Whitney U p-value of the final best against the paper's PBILc.

Writes, as each method finishes (a crash loses at most the method in flight; ``--resume`` skips
the methods already in OUT): ``OUT/curves/<method>.npz`` (best-so-far ``[G, R]`` and the emitted
gaits), then ``OUT/baselines_gait.csv``, ``OUT/baselines_gait.md`` and ``OUT/baselines_gait.png``
(median best-so-far with the interquartile band against evaluations).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from edagait_jax import robust, runs
from edagait_jax.config import preset
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.stats import (
    mann_whitney,
    markdown_table,
    median_iqr,
    median_iqr_text,
    pyplot,
    save_figure,
)
from edagait_jax.sweep import RunGroup, vmapped_groups

MAKES = ("docs/results.md section 4 (the strategies on the gait at equal budgets): its tables, "
         "docs/figures/baselines_gait.png (4,000 evaluations) and "
         "docs/figures/baselines_gait_32k.png (32,000); data: docs/data/baselines_gait_4k/ and "
         "docs/data/baselines_gait_32k/")

# slug -> (label, strategy name or None for random search, config overrides)
METHODS = {
    "pbilc_paper": ("PBILc, alpha 0.01 (paper)", "pbilc", {"eda.learning_rate": 0.01}),
    "pbilc_0.5": ("PBILc, alpha 0.5", "pbilc", {"eda.learning_rate": 0.5}),
    "umda_0.5": ("UMDA-c, alpha 0.5", "umda", {"eda.learning_rate": 0.5}),
    "emna_0.5": ("EMNA-global, alpha 0.5", "emna", {"eda.learning_rate": 0.5}),
    "cma_es": ("CMA-ES (evosax)", "cma_es", {}),
    "ga": ("GA (evosax SimpleGA)", "ga", {}),
    "random": ("random search", None, {}),
}
REFERENCE = "pbilc_paper"


def _share(q):
    return "not checked" if np.isnan(q) else f"{q:.1%}"


class RandomSearch:
    """Random search as a group of runs (:func:`edagait_jax.sweep.vmapped_groups`): every
    generation each run draws N(nominal, sigma0^2) clipped to the joint bounds, and keeps the
    best gait it was told of (the lowest fitness: a confirmed one, as for every strategy)."""

    def __init__(self, prob, seeds, nominal, sigma0, p):
        self.runs, self.population, self.sigma0 = len(seeds), p, sigma0
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.nominal = nominal
        self.lower, self.upper = np.asarray(prob.lower), np.asarray(prob.upper)
        self.best_fitness = np.full(self.runs, np.inf)
        self.best_solution = np.tile(nominal, (self.runs, 1))
        self._x = None

    def ask(self):
        d = self.nominal.shape[0]
        x = np.concatenate([self.nominal + self.sigma0 * g.standard_normal((self.population, d))
                            for g in self.rngs])
        self._x = np.clip(x, self.lower, self.upper).astype(np.float32)
        return self._x

    def tell(self, fitness):
        r, p = self.runs, self.population
        f = np.asarray(fitness, np.float64).reshape(r, p)
        i = np.argmin(f, axis=1)
        better = f[np.arange(r), i] < self.best_fitness
        self.best_fitness = np.where(better, f[np.arange(r), i], self.best_fitness)
        self.best_solution[better] = self._x.reshape(r, p, -1)[np.arange(r), i][better]


class Tracked:
    """The run objective, watched: the best gait of every run so far (as the strategy tracks
    it: the lowest fitness it was handed) and a copy of them after the generations of
    ``milestones``, so one run to 32,000 evaluations also gives the gaits it would have handed
    over at 4,000, 8,000 and 16,000."""

    takes_best_so_far = True

    def __init__(self, inner, runs: int, p: int, milestones):
        self.inner, self.runs, self.p = inner, runs, p
        self.milestones = set(milestones)
        self.best = np.full(runs, np.inf)
        self.best_x = None
        self.generation = 0
        self.snapshots: dict[int, np.ndarray] = {}

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __call__(self, x, best_so_far=None):
        fitness, aux = self.inner(x, best_so_far=best_so_far)
        x = np.asarray(x)
        if self.best_x is None:
            self.best_x = np.array(x.reshape(self.runs, self.p, -1)[:, 0])
        f = np.asarray(fitness, np.float64).reshape(self.runs, self.p)
        i = np.argmin(f, axis=1)
        r = np.arange(self.runs)
        better = f[r, i] < self.best
        self.best = np.where(better, f[r, i], self.best)
        self.best_x[better] = x.reshape(self.runs, self.p, -1)[r, i][better]
        self.generation += 1
        if self.generation in self.milestones:
            self.snapshots[self.generation] = self.best_x.copy()
        return fitness, aux


def _group(slug, base, prob, seeds):
    """The run group of one method (its seeds vmapped), from the shared problem."""
    _, strategy_name, overrides = METHODS[slug]
    cfg = base.with_overrides({**overrides, **({"eda.strategy": strategy_name}
                                               if strategy_name else {})})
    nominal = np.asarray(prob.nominal(), np.float32)
    e = cfg.eda
    if strategy_name is None:
        return RandomSearch(prob, seeds, nominal, e.sigma0, e.population)
    return RunGroup(runs.strategy_from_config(cfg, prob), seeds, [e.learning_rate] * len(seeds),
                    nominal, np.float32(e.sigma0))


def run_methods(slugs, base, seeds, milestones=()):
    """Run the methods ``slugs`` over ``seeds``, all in one program: each generation the gaits of
    every method's runs are one batch (one objective call). ``[slugs]`` of one method is that
    method alone. The eda overrides of a method do not change the problem, so all share one.

    Returns ``{slug: (label, hist [G, R], best_x [R, D], snapshots {generation: [R, D]})}`` and
    the problem.
    """
    prob = runs.make_problem(base)
    prob.ensure_reference()
    groups = [_group(slug, base, prob, seeds) for slug in slugs]
    r = len(seeds)
    objective = Tracked(runs.host_objective(prob, base), r * len(slugs), base.eda.population,
                        milestones)
    hists = vmapped_groups(objective, groups, base.eda.generations)
    objective.snapshots[base.eda.generations] = objective.best_x.copy()
    out = {}
    for k, (slug, grp, hist) in enumerate(zip(slugs, groups, hists, strict=True)):
        best_x = np.asarray(grp.best_solution, np.float32)
        snaps = {gen: x[k * r:(k + 1) * r] for gen, x in objective.snapshots.items()}
        snaps[base.eda.generations] = best_x
        out[slug] = (METHODS[slug][0], np.asarray(hist, np.float64), best_x, snaps)
    return out, prob


def _finish(slug, ran, prob, base, wall, batched, milestones, args, out,  # noqa: PLR0913
            results):
    """Check one method's gaits (fresh eq. 12 and 100-step replay; robustness at each budget),
    save ``OUT/curves/<slug>.npz`` and put it in ``results``."""
    label, hist, best_x, snaps = ran
    n_seeds, g, p = best_x.shape[0], hist.shape[0], args.population_used
    path = out / "curves" / f"{slug}.npz"
    # fresh eq. 12 and the long replay
    check = runs.evaluate_gaits(prob, best_x, base.confirm.replay_steps)
    walks = np.array([c.get("replay_walks", 0.0) for c in check]) > 0.5
    feasible = np.array([c["cost"] for c in check]) < INFEASIBLE
    # The robustness of every run's gait at every budget: the same fresh robots for all.
    t1 = time.perf_counter()
    share = np.full((len(milestones), n_seeds), np.nan)
    if args.check_num > 0:
        for k, gen in enumerate(milestones):
            for r, c in enumerate(robust.check(prob.spec, prob.gait, snaps[gen],
                                               args.check_num)):
                share[k, r] = c["share"]
    res = dict(history=hist, best_x=best_x, walks=walks, feasible=feasible,
               cost=np.array([c["cost"] for c in check]),
               zmp_dev=np.array([c["zmp_dev"] for c in check]),
               torque=np.array([c["torque"] for c in check]), wall_s=np.float64(wall),
               batched=np.bool_(batched),
               check_generations=np.asarray(milestones), check_share=share,
               check_s=np.float64(time.perf_counter() - t1),
               check_cost=np.array([hist[gen - 1] for gen in milestones]))
    np.savez(path, **res)
    results[slug] = res
    print(f"{label:>28}: median best {np.median(hist[-1]):.4f}, walks "
          f"{walks.sum()}/{len(walks)}, "
          + (f"{wall:.0f} s for all methods" if batched
             else f"{wall:.0f} s ({p * g * n_seeds / wall:.0f} evals/s)")
          +
          f"; robustness median {_share(median_iqr(share[-1], ignore_nan=True)[0])} "
          f"({res['check_s']:.0f} s)",
          flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", default="runs/baselines_gait")
    ap.add_argument("--seeds", type=int, default=30, help="seeds per method (0, 1, ...)")
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--threshold", type=float, default=0.40,
                    help="cost (eq. 12) whose first crossing counts as 'reached'")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"comma-separated subset of {','.join(METHODS)}")
    ap.add_argument("--backend", default="mujoco", choices=("auto", "mujoco", "mjx"))
    ap.add_argument("--resume", action="store_true", help="skip methods already in OUT/curves")
    ap.add_argument("--batch", action="store_true",
                    help="all methods in one program: each generation evaluates the gaits of "
                         "every method's seeds as one batch (what fills a GPU); the wall time is "
                         "then the whole program's, shared by the methods")
    ap.add_argument("--budgets", default="4000,8000,16000,32000",
                    help="evaluations at which each run's gait is checked for robustness (those "
                         "within the run; the last generation always)")
    ap.add_argument("--check-num", type=int, default=200,
                    help="robots of the robustness check of each run's gait at each budget "
                         "(robust.check, seed 12345, the check's own stream); 0: none")
    ap.add_argument("--quick", action="store_true",
                    help="2 seeds, P = 8, 3 generations, 10-step replays: a smoke test")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad:
        ap.error(f"--methods: unknown {bad}")
    over = {"eda.backend": args.backend, "eda.population": args.population,
            "eda.selected": args.population // 2, "eda.generations": args.generations}
    n_seeds = args.seeds
    if args.quick:
        over.update({"eda.population": 8, "eda.selected": 4, "eda.generations": 3,
                     "confirm.replay_steps": 10})
        n_seeds = 2
        args.check_num = min(args.check_num, 4)
    base = preset("paper").with_overrides(over)
    seeds = list(range(n_seeds))
    p, g = base.eda.population, base.eda.generations
    args.population_used = p
    milestones = sorted({int(b) // p for b in args.budgets.split(",") if b.strip()
                         if 0 < int(b) // p <= g} | {g})
    out = Path(args.out)
    (out / "curves").mkdir(parents=True, exist_ok=True)
    results = {}
    todo = []
    for slug in methods:
        path = out / "curves" / f"{slug}.npz"
        if args.resume and path.exists():
            z = np.load(path)
            if z["history"].shape == (g, n_seeds) and "check_share" in z:
                results[slug] = dict(z)
                print(f"{slug}: loaded from {path}", flush=True)
                continue
        todo.append(slug)
    # --batch: one program for all methods (their wall time is the whole program's, shared);
    # otherwise one program per method, run as its turn comes.
    plan = [todo] if args.batch and todo else [[slug] for slug in todo]
    for chunk in plan:
        t0 = time.perf_counter()
        ran, prob = run_methods(chunk, base, seeds, milestones)
        wall = time.perf_counter() - t0
        if len(chunk) > 1:
            print(f"{len(chunk)} methods x {n_seeds} seeds in one program: {wall:.1f} s "
                  f"({p * g * n_seeds * len(chunk) / wall:.0f} evals/s)", flush=True)
        for slug in chunk:
            _finish(slug, ran[slug], prob, base, wall, len(chunk) > 1, milestones, args, out,
                    results)
    # The paper's PBILc is the reference of the p-values (NaN where it was not run).
    ref = results[REFERENCE]["history"][-1] if REFERENCE in results else None
    rows = []
    for slug, res in results.items():
        hist = res["history"]
        final = hist[-1]
        reached = hist <= args.threshold
        ok = reached.any(axis=0)
        first = np.where(ok, reached.argmax(axis=0), -1)
        evals = (first[ok] + 1) * p
        pval = (float("nan") if slug == REFERENCE or ref is None
                else float(mann_whitney(final, ref).pvalue))
        med, q25, q75 = median_iqr(final)
        rows.append(dict(
            method=METHODS[slug][0], slug=slug, population=p, generations=g, budget=p * g,
            seeds=n_seeds, median_best=med, q25=q25, q75=q75,
            walks_share=float(np.mean(res["walks"] & res["feasible"])),
            threshold=args.threshold, reached_share=float(ok.mean()),
            median_evals_to_threshold=float(np.median(evals)) if ok.any() else float("nan"),
            mannwhitney_p_vs_paper=pval, median_zmp_dev=float(np.median(res["zmp_dev"])),
            median_torque=float(np.median(res["torque"])), wall_s=float(res["wall_s"]),
            batched=bool(res.get("batched", False)),
            **dict(zip(("median_robustness", "robustness_q25", "robustness_q75"),
                       median_iqr(res["check_share"][-1], ignore_nan=True),
                       strict=True))))
    with open(out / "baselines_gait.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cells = []
    for r in rows:
        ev, pv = r["median_evals_to_threshold"], r["mannwhitney_p_vs_paper"]
        cells.append([r["method"], f"{r['median_best']:.4f}",
                      f"{r['q25']:.4f} to {r['q75']:.4f}", f"{r['walks_share']:.0%}",
                      f"{r['reached_share']:.0%}", "-" if np.isnan(ev) else f"{ev:,.0f}",
                      f"{r['median_zmp_dev']:.3g}", f"{r['median_torque']:.3f}",
                      "-" if np.isnan(pv) else f"{pv:.2g}",
                      f"{r['wall_s']:.0f}{' (all methods, one program)' if r['batched'] else ''}"])
    lines = [f"The gait, P = {p} (Q = {p // 2} where a method selects), {g} generations = "
             f"{p * g:,} evaluations a run, {n_seeds} seeds, from the nominal gait with sigma0 "
             f"{base.eda.sigma0} rad; backend {runs.make_problem(base).backend}, jax "
             f"{jax.__version__}.", "", *markdown_table(
                 ["method", "median final best", "IQR",
                  "emitted gait feasible and walks 100 steps", f"reached {args.threshold:g}",
                  "median evaluations to it", "ZMP dev. median (m^2)", "torque median (N*m)",
                  "Mann-Whitney p vs paper PBILc", "wall (s)"], cells, "lrrrrrrrrr")]
    checked = args.check_num > 0
    lines += ["", (f"Cost and robustness by budget (robustness: share of the same "
                   f"{args.check_num} fresh perturbed robots, robust.check seed 12345, on which "
                   "the run's gait at that budget walks 100 steps; medians over seeds, IQR in "
                   "brackets):") if checked else
              "Cost by budget (medians over seeds, IQR in brackets; robustness not checked: "
              "--check-num 0):", ""]
    cells = []
    for slug, res in results.items():
        for k, gen in enumerate(res["check_generations"]):
            cells.append([METHODS[slug][0], f"{int(gen) * p:,}",
                          median_iqr_text(res["check_cost"][k], ".3f"),
                          median_iqr_text(res["check_share"][k], ".1f", scale=100, unit=" %",
                                          ignore_nan=True)])
    lines += markdown_table(["method", "evaluations", "median best cost [IQR]",
                             "median robustness [IQR]"], cells, "lrll")
    (out / "baselines_gait.md").write_text("\n".join(lines) + "\n")
    (out / "baselines_gait.json").write_text(json.dumps(rows, indent=1))
    print("\n".join(lines))
    fig, (ax, ax2) = pyplot().subplots(1, 2, figsize=(12, 4.5))
    x = (np.arange(g) + 1) * p
    # One budget checked: robustness against cost of the gaits handed over (a point a method);
    # several: robustness against the budget (a line a method).
    one_budget = all(len(res["check_generations"]) == 1 for res in results.values())
    for i, (slug, res) in enumerate(results.items()):
        h = np.where(res["history"] < INFEASIBLE, res["history"], np.nan)  # feasible only
        med, lo, hi = median_iqr(h, axis=1, ignore_nan=True)  # NaN: no feasible run yet
        (line,) = ax.plot(x, med, label=METHODS[slug][0], lw=1.3)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
        xb = np.asarray(res["check_generations"]) * p
        sm, s25, s75 = median_iqr(100 * np.asarray(res["check_share"]), axis=1, ignore_nan=True)
        if one_budget:
            cm, c25, c75 = median_iqr(np.asarray(res["check_cost"])[-1])
            ax2.errorbar(cm, sm[-1], xerr=[[cm - c25], [c75 - cm]],
                         yerr=[[sm[-1] - s25[-1]], [s75[-1] - sm[-1]]],
                         color=line.get_color(), marker="o", ms=5, capsize=3, lw=1.2)
            ax2.annotate(METHODS[slug][0], (cm, sm[-1]), fontsize=7, textcoords="offset points",
                         xytext=(4, 4 if i % 3 == 0 else -10))
        else:
            ax2.errorbar(xb, sm, yerr=[sm - s25, s75 - sm], color=line.get_color(),
                         marker="o", ms=4, capsize=3, lw=1.2, label=METHODS[slug][0])
    ax.axhline(args.threshold, color="k", ls=":", lw=0.8)
    ax.set(xlabel="evaluations", ylabel="best-so-far cost (eq. 12)",
           title=f"gait, {n_seeds} seeds: median and IQR band")
    ax.legend(fontsize=7)
    if g * p > 8000:
        ax.set_xscale("log")
        ax2.set_xscale("log")
    if one_budget:
        ax2.set(xlabel=f"cost (eq. 12) of the gait handed over at {g * p:,} evaluations",
                ylabel=f"walks 100 steps on {args.check_num} fresh robots (%)",
                title="robustness against cost: medians and IQRs over seeds")
    else:
        ax2.set(xlabel="evaluations (the run's gait at that budget)",
                ylabel=f"walks 100 steps on {args.check_num} fresh robots (%)",
                title="robustness of the gait handed over: median and IQR")
    ax2.grid(alpha=0.3)
    if not checked:
        ax2.text(0.5, 0.5, "robustness not checked (--check-num 0)", ha="center", va="center",
                 transform=ax2.transAxes)
    fig.tight_layout()
    save_figure(fig, out / "baselines_gait.png")
    print(f"wrote {out}/baselines_gait.{{csv,md,json,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
