"""Stability against energy: the front of ZMP deviation against torque as beta_f sweeps [0, 1].

    python experiments/studies/pareto_front.py --out runs/pareto_front           # ~9 min on 2 cores
    python experiments/studies/pareto_front.py --alpha 0.01 --seeds 1 --generations 200 \\
        --out runs/pareto_front_paper        # the paper preset, one seed (docs section 2)
    python experiments/studies/pareto_front.py --quick --out /tmp/pf             # a smoke test

For each beta_f in ``--betas`` values evenly in [0, 1] (eq. 12 with beta_g = 1 - beta_f),
``--seeds`` PBILc runs (P = 40, Q = 20, ``--alpha``, ``--generations``, from the nominal gait)
vmapped in one program (:func:`edagait_jax.sweep.vmapped_runs`); each run's emitted best gait
(confirmed by the 100-step plain-MuJoCo replay, and checked again here) is scored by eq. 12's
two terms: the mean ZMP deviation f (m^2) and the mean summed |torque| g (N*m) over the sample
poses. The front is the non-dominated set of all emitted gaits; the knee is the front point
farthest from the chord between the front's ends (coordinates normalized by the nominal gait).
The figure marks every gait (coloured by its beta_f), the front, the median of each beta_f, the
paper's balance beta_f = 0.5 and the knee; the stick strips and ZMP plots of the gaits at both
ends of the front and at the knee are ``OUT/{sticks,zmp}_<end>.png``. Writes
``OUT/pareto_front.{md,json,png}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from edagait_jax import plots, runs
from edagait_jax.config import preset
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.stats import markdown_table, pyplot, save_figure
from edagait_jax.sweep import vmapped_runs

MAKES = ("docs/results.md section 2 (stability against energy; --alpha 0.01: "
         "docs/figures/pareto_front.png, data docs/data/pareto_front.json) and section 7 (the "
         "front with a tuned alpha: docs/figures/pareto_tuned/, the front and the stick and ZMP "
         "figures of its ends and knee; data docs/data/pareto_front_tuned.json), with their "
         "tables")


def nondominated(f, g) -> np.ndarray:
    return np.array([not np.any((f <= f[i]) & (g <= g[i]) & ((f < f[i]) | (g < g[i])))
                     for i in range(len(f))])


def knee_of(fn, gn, front) -> int:
    pts = np.flatnonzero(front)
    order = pts[np.argsort(fn[pts])]
    a, b = np.array([fn[order[0]], gn[order[0]]]), np.array([fn[order[-1]], gn[order[-1]]])
    chord = b - a
    dist = [abs(chord[0] * (gn[i] - a[1]) - chord[1] * (fn[i] - a[0])) / max(
        np.linalg.norm(chord), 1e-12) for i in order]
    return int(order[int(np.argmax(dist))])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", default="runs/pareto_front")
    ap.add_argument("--betas", type=int, default=11, help="beta_f values, evenly in [0, 1]")
    ap.add_argument("--seeds", type=int, default=5, help="runs per beta_f (seeds 0, 1, ...)")
    ap.add_argument("--alpha", type=float, default=0.5,
                    help="PBILc learning rate (0.5: the best of the alpha study; the paper's "
                         "is 0.01)")
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--quick", action="store_true",
                    help="2 betas (0 and 1), 2 seeds, P = 8, 2 generations, 10-step replays")
    args = ap.parse_args(argv)
    if args.betas < 2 or args.seeds < 1:
        ap.error("--betas must be >= 2 and --seeds >= 1")
    over = {"eda.backend": "mujoco", "eda.population": args.population,
            "eda.selected": args.population // 2, "eda.generations": args.generations,
            "eda.learning_rate": args.alpha}
    if args.quick:
        args.betas, args.seeds = 2, 2
        over.update({"eda.population": 8, "eda.selected": 4, "eda.generations": 2,
                     "confirm.replay_steps": 10})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seeds))
    gaits = []  # one dict per emitted gait
    t_all = time.perf_counter()
    cfgs = {}
    for beta in np.linspace(0.0, 1.0, args.betas):
        beta = round(float(beta), 4)
        cfg = preset("paper").with_overrides({**over, "objective.beta_f": beta})
        cfgs[beta] = cfg
        prob = runs.make_problem(cfg)
        prob.ensure_reference()
        strategy = runs.strategy_from_config(cfg, prob)
        t0 = time.perf_counter()
        states, _ = vmapped_runs(runs.host_objective(prob, cfg), strategy, seeds,
                                 [args.alpha] * len(seeds), np.asarray(prob.nominal(),
                                                                       np.float32),
                                 np.float32(cfg.eda.sigma0), cfg.eda.generations)
        best_x = np.asarray(states.best_solution, np.float32)
        scored = runs.evaluate_gaits(prob, best_x, cfg.confirm.replay_steps)
        for seed, x, m in zip(seeds, best_x, scored, strict=True):
            gaits.append(dict(beta_f=beta, seed=seed, zmp_dev=m["zmp_dev"], torque=m["torque"],
                              cost=m["cost"], feasible=bool(m["cost"] < INFEASIBLE),
                              walks=bool(m.get("replay_walks", 0.0) > 0.5),
                              decision=[float(v) for v in x]))
        print(f"beta_f {beta:.2f}: {len(seeds)} runs in {time.perf_counter() - t0:.0f} s, "
              f"median ZMP dev {np.median([g['zmp_dev'] for g in gaits[-len(seeds):]]):.3g} "
              f"m^2, torque {np.median([g['torque'] for g in gaits[-len(seeds):]]):.3f} N*m",
              flush=True)
    nom = runs.evaluate_gaits(runs.make_problem(cfgs[0.5] if 0.5 in cfgs else cfg),
                              np.asarray(prob.nominal(), np.float32)[None])[0]
    f0, g0 = nom["zmp_dev"], nom["torque"]
    ok = [g for g in gaits if g["feasible"] and g["walks"]]
    f = np.array([g["zmp_dev"] for g in ok])
    g = np.array([g["torque"] for g in ok])
    front = nondominated(f, g)
    knee = knee_of(f / f0, g / g0, front)
    fr = np.flatnonzero(front)
    ends = {"least_torque": int(fr[np.argmin(g[fr])]), "knee": knee,
            "least_zmp": int(fr[np.argmin(f[fr])])}
    for i, gait in enumerate(ok):
        gait["on_front"] = bool(front[i])
    betas = sorted(cfgs)
    med = {b: (float(np.median([x["zmp_dev"] for x in ok if x["beta_f"] == b])),
               float(np.median([x["torque"] for x in ok if x["beta_f"] == b])))
           for b in betas if any(x["beta_f"] == b for x in ok)}
    lines = [f"PBILc, P = {cfg.eda.population}, alpha "
             f"{args.alpha:g}, {cfg.eda.generations} generations, {args.seeds} seeds per beta_f; "
             f"{len(ok)} of {len(gaits)} emitted gaits feasible and walking the long replay; "
             f"{int(front.sum())} on the front; {time.perf_counter() - t_all:.0f} s in all.", ""]
    cells = []
    for b in betas:
        mine = [x for x in gaits if x["beta_f"] == b]
        zm, tm = med.get(b, (float("nan"), float("nan")))
        cells.append([f"{b:.1f}", f"{zm:.3g}", f"{tm:.3f}",
                      f"{sum(x.get('on_front', False) for x in mine)} of {len(mine)}",
                      f"{sum(x['walks'] for x in mine)} of {len(mine)}"])
    lines += markdown_table(["beta_f", "ZMP deviation, median (m^2)", "torque, median (N*m)",
                             "gaits on the front", "walk 100 steps"], cells, "rrrrr")
    lines += ["", *markdown_table(
        ["front point", "beta_f", "seed", "ZMP deviation (m^2)", "torque (N*m)"],
        [[name.replace("_", " "), f"{ok[i]['beta_f']:.1f}", ok[i]["seed"],
          f"{ok[i]['zmp_dev']:.3g}", f"{ok[i]['torque']:.3f}"] for name, i in ends.items()],
        "lrrrr")]
    lines.append(f"\nnominal gait: ZMP deviation {f0:.3g} m^2, torque {g0:.3f} N*m")
    (out / "pareto_front.md").write_text("\n".join(lines) + "\n")
    (out / "pareto_front.json").write_text(json.dumps(dict(
        gaits=gaits, ends={k: dict(beta_f=ok[i]["beta_f"], seed=ok[i]["seed"])
                           for k, i in ends.items()},
        nominal=dict(zmp_dev=f0, torque=g0), alpha=args.alpha, seeds=args.seeds,
        generations=cfg.eda.generations), indent=1))
    print("\n".join(lines))
    for name, i in ends.items():
        c = cfgs[ok[i]["beta_f"]]
        x = np.asarray(ok[i]["decision"], np.float32)
        title = f"{name.replace('_', ' ')}: beta_f {ok[i]['beta_f']:.1f}, seed {ok[i]['seed']}"
        plots.fig_sticks(c, x, out / f"sticks_{name}.png", title=title)
        plots.fig_zmp(c, x, out / f"zmp_{name}.png")
    fig, ax = pyplot().subplots(figsize=(6.5, 4.8))
    order = fr[np.argsort(f[fr])]
    ax.plot(f[order], g[order], "-", color="0.5", lw=1, zorder=1, label="front")
    sc = ax.scatter(f, g, c=[x["beta_f"] for x in ok], cmap="viridis", s=18, alpha=0.7,
                    zorder=2)
    ax.scatter([m[0] for m in med.values()], [m[1] for m in med.values()],
               c=list(med), cmap="viridis", s=90, marker="D", edgecolors="k", zorder=3,
               label="median of each beta_f")
    if 0.5 in med:
        ax.scatter([med[0.5][0]], [med[0.5][1]], marker="s", facecolors="none",
                   edgecolors="r", s=200, zorder=4, label="paper's balance, beta_f = 0.5")
    ax.scatter([f[knee]], [g[knee]], marker="*", color="orange", s=240, zorder=5,
               label="knee of the front")
    ax.scatter([f0], [g0], marker="x", color="k", s=60, label="nominal gait")
    fig.colorbar(sc, ax=ax, label="beta_f")
    ax.set(xlabel="mean ZMP deviation f (m^2)", ylabel="mean summed |torque| g (N*m)",
           title=f"Emitted gaits, alpha {args.alpha:g}, {args.seeds} seeds per beta_f")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "pareto_front.png")
    print(f"wrote {out}/pareto_front.{{md,json,png}} and the stick and ZMP figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
