"""Gaits under fresh perturbed physics: success rate, cost spread, the price of robustness.

    python experiments/studies/robustness_study.py --out runs/robustness --num 1000 \\
        nominal runs/reproduce_paper/best_gait.json runs/best/best_gait.json \\
        runs/robust8/best_gait.json
    python experiments/studies/robustness_study.py --quick --out /tmp/rs nominal     # a smoke test

Every gait (``nominal`` is the nominal IK gait of the paper preset; any other argument a gait
file) meets the same ``--num`` robots drawn from :class:`edagait_jax.robots.Perturbations` with
``--seed`` (by default 12345, not the seed 0 that ``--robust K`` optimizes against, so these
are fresh robots). Per gait:

* the share that walk ``--steps`` steps in the long replay (as the gait file plays), with its
  95 % Wilson interval, and the steps walked (median, 10th percentile);
* eq. 12 over the 4-step evaluation on each robot (normalized by the nominal gait on the exact
  model): median and interquartile range over the robots on which the gait is feasible, and the
  share of robots on which it is feasible;
* its cost on the exact model (what a plain optimization ranks by).

Writes ``OUT/robustness.md``, ``OUT/robustness.json`` and ``OUT/robustness.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from edagait_jax import robots as rb
from edagait_jax import robust, runs
from edagait_jax.config import preset
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.runs.gaitfile import load_gait
from edagait_jax.sim.replay import Replay
from edagait_jax.stats import markdown_table, median_iqr, pyplot, save_figure, wilson_interval

MAKES = ("docs/results.md section 8 (robust gaits): its table (docs/data/robustness.md) and "
         "docs/figures/robustness.png; data: docs/data/robustness.json")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("gaits", nargs="+", help="'nominal' or gait files (best_gait.json)")
    ap.add_argument("--num", type=int, default=1000, help="perturbed robots")
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--steps", type=int, default=100, help="steps of the long replay")
    ap.add_argument("--out", default="runs/robustness")
    ap.add_argument("--quick", action="store_true", help="8 robots, 6-step replays")
    args = ap.parse_args(argv)
    if args.quick:
        args.num, args.steps = 8, 6
    cfg = preset("paper")
    prob = runs.make_problem(cfg)
    prob.ensure_reference()
    names, decisions = [], []
    for g in args.gaits:
        if g == "nominal":
            names.append("nominal (IK)")
            decisions.append(np.asarray(prob.nominal(), np.float32))
            continue
        decision, gcfg, _, _ = load_gait(Path(g))
        if (gcfg.spec, gcfg.gait) != (cfg.spec, cfg.gait):
            raise SystemExit(f"{g}: another robot or gait timing than the paper preset's")
        names.append(str(Path(g).parent.name or g))
        decisions.append(np.asarray(decision, np.float32))
    x = np.stack(decisions)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ranges = rb.Perturbations()
    ps = rb.sample(cfg.spec, ranges, args.num, args.seed)
    o = cfg.objective
    rep = Replay(cfg.spec, cfg.gait, args.steps,
                 height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch)(x, ps)
    rp = robust.RobustProblem(prob, ps)
    per_gait = [rp.raw_metrics_per_model(x[i:i + 1]) for i in range(len(x))]  # bounded memory
    per = {k: np.concatenate([d[k] for d in per_gait]) for k in per_gait[0]}
    flat = {k: np.asarray(v).reshape(-1) for k, v in per.items()}
    fit, cost = prob.cost(flat)
    fit = np.asarray(fit).reshape(len(x), -1)
    cost = np.asarray(cost).reshape(len(x), -1)
    exact, _ = prob.evaluate(x)
    wall = time.perf_counter() - t0
    rows = []
    for i, name in enumerate(names):
        walks = np.asarray(rep.walks[i], bool)
        lo, hi = wilson_interval(int(walks.sum()), args.num)
        feas = fit[i] < INFEASIBLE
        c = cost[i][feas]
        c_med, c25, c75 = median_iqr(c) if c.size else (float("nan"),) * 3
        rows.append(dict(
            gait=name, success_rate=float(walks.mean()), ci95=[lo, hi],
            median_steps=float(np.median(rep.steps_walked[i])),
            q10_steps=float(np.quantile(rep.steps_walked[i], 0.1)),
            feasible_share=float(feas.mean()),
            median_cost=c_med, cost_q25=c25, cost_q75=c75,
            exact_cost=float(np.asarray(exact)[i])))
    lines = [f"{args.num} perturbed robots (seed {args.seed}; ranges: "
             f"{json.dumps(ranges.as_dict())}), {args.steps}-step replays; "
             f"{wall:.0f} s.", "", *markdown_table(
                 ["gait", f"walks {args.steps} steps", "95 % CI",
                  "steps walked: median, 10th pct", "feasible on (4-step evaluation)",
                  "cost on those: median", "IQR", "cost on the exact model"],
                 [[r["gait"], f"{r['success_rate']:.1%}",
                   f"{r['ci95'][0]:.1%} to {r['ci95'][1]:.1%}",
                   f"{r['median_steps']:.0f}, {r['q10_steps']:.0f}", f"{r['feasible_share']:.1%}",
                   f"{r['median_cost']:.3f}", f"{r['cost_q25']:.3f} to {r['cost_q75']:.3f}",
                   f"{r['exact_cost']:.3f}"] for r in rows], "lrrrrrrr")]
    (out / "robustness.md").write_text("\n".join(lines) + "\n")
    (out / "robustness.json").write_text(json.dumps(dict(
        num=args.num, seed=args.seed, steps=args.steps, gaits=args.gaits, rows=rows,
        steps_walked=np.asarray(rep.steps_walked).tolist()), indent=1))
    print("\n".join(lines))
    fig, ax = pyplot().subplots(1, 3, figsize=(15, 4))
    rate = [r["success_rate"] for r in rows]
    err = np.array([[r["success_rate"] - r["ci95"][0], r["ci95"][1] - r["success_rate"]]
                    for r in rows]).T
    ax[0].bar(range(len(rows)), rate, yerr=err, capsize=4)
    ax[0].set_xticks(range(len(rows)), names, rotation=12, fontsize=8)
    ax[0].set(ylim=(0, 1), ylabel=f"share walking {args.steps} steps",
              title=f"{args.num} fresh perturbed robots (95 % CI)")
    bins = np.arange(0, args.steps + 2) - 0.5
    for i, name in enumerate(names):
        ax[1].hist(rep.steps_walked[i], bins=bins, histtype="step", lw=1.3, label=name)
        c = cost[i][fit[i] < INFEASIBLE]
        if c.size:
            ax[2].hist(c, bins=40, histtype="step", lw=1.3, label=name)
    ax[1].set(xlabel="steps walked before a fall", ylabel="robots", yscale="log",
              title="steps walked")
    ax[2].set(xlabel="eq. 12 on a perturbed robot (feasible ones)", ylabel="robots",
              title="cost spread")
    for a in ax[1:]:
        a.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "robustness.png")
    print(f"wrote {out}/robustness.{{md,json,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
