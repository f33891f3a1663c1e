"""Reproduce the paper's experiment (section VI): PBILc, sample 40 keep 20, alpha 0.01, 200 gens.

Runs ``edagait optimize --preset paper`` through the CLI's own code path (``edagait_jax.cli.main``),
then copies Figs. 4-6, the stick-figure strip and the convergence curve to ``docs/figures/`` and
writes ``docs/reproduction_table.md`` (cost, ZMP deviation, torque, steps walked, distance of the
nominal gait and of the learned one, and the run time). The full run (default arguments) also
rewrites the results block between the ``reproduction:start``/``end`` markers of
``docs/reproduction.md``.

With ``--seeds N`` (default 10) it also runs N seeds of the paper's PBILc and N seeds of plain
random sampling around the nominal gait (N(nominal, sigma0^2), the same 8,000 evaluations, the same
long-replay confirmation of the best so far), vmapped over the seeds with one batched evaluation
per generation, and appends to the table: the median and interquartile range of the best cost,
the share of emitted gaits that walk the 100-step replay, a Mann-Whitney U test of the two
samples, and how far PBILc's Gaussian moved (mean |mu_G - mu_0| over the 18 angles, sigma_G /
sigma_0).

Usage::

    python experiments/studies/reproduce_paper.py                    # a few minutes on a 2-core CPU
    python experiments/studies/reproduce_paper.py --generations 50 --seeds 0 --out runs/quick_paper
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

from edagait_jax.cli import main as edagait
from edagait_jax.plots import FIGURE_FILES
from edagait_jax.stats import mann_whitney, markdown_table, median_iqr_text

ROOT = Path(__file__).resolve().parents[2]
FIGS = tuple(FIGURE_FILES.values())  # the figure names, defined once in edagait_jax.plots
MAKES = ("docs/reproduction.md: the table docs/reproduction_table.md, the figures "
         f"docs/figures/ ({', '.join(FIGS)}), docs/data/pbilc_vs_random.json and the "
         "README's reproduction block (a full run only)")


def _pct(new: float, old: float) -> str:
    change = 100 * (new / old - 1)
    return f"{abs(change):.1f} % {'lower' if change <= 0 else 'higher'}"


def table(run: Path) -> str:
    gait = json.loads((run / "best_gait.json").read_text())
    cfg = json.loads((run / "config.json").read_text())
    with (run / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    e = cfg["config"]["eda"]
    n, b = gait["nominal_metrics"], gait["metrics"]
    steps = cfg["config"]["gait"]["num_steps"]
    lines = [
        "# Reproduction of Hu, Zhou & Sun, section VI",
        "",
        f"PBILc, sample P={e['population']} keep Q={e['selected']} (the paper's \"Q=40, P=20\"), "
        f"alpha={e['learning_rate']}, sigma0={e['sigma0']} rad, {len(rows)} generations, seed "
        f"{e['seed']}, {cfg['backend']} backend on {cfg['device']}; "
        f"{int(rows[-1]['evaluations'])} evaluations in {float(rows[-1]['elapsed_s']):.1f} s. "
        f"Each evaluation simulates {steps} steps. Produced by `python "
        "experiments/studies/reproduce_paper.py` (edagait " + cfg["edagait_version"] + ").",
        "",
    ]
    replay = cfg["config"]["objective"].get("replay_steps", 100)
    cells = []
    for name, m in (("nominal (IK)", n), ("learned (best)", b)):
        long = (f"{m['replay_steps_walked']:.0f} of {replay} steps, {m['replay_distance']:.2f} m"
                if "replay_steps_walked" in m else "-")
        cells.append([name, f"{m['cost']:.4f}", f"{m['zmp_dev']:.3e}", f"{m['torque']:.4f}",
                      f"{m['steps_walked']:.0f} of {steps}", f"{m['distance']:.3f}",
                      f"{m['violation']:.3g}", long])
    lines += markdown_table(
        ["gait", "cost (eq. 12)", "ZMP deviation (m^2, mean 1/2 dx^2)",
         "torque (N*m, mean sum abs tau)", "steps walked", "distance (m)", "violation",
         "long replay (plain MuJoCo)"], cells)
    lines += [
        "",
        f"Change against the nominal gait: ZMP deviation {_pct(b['zmp_dev'], n['zmp_dev'])}, "
        f"torque {_pct(b['torque'], n['torque'])}, cost {_pct(b['cost'], n['cost'])}.",
        "",
        "Figures: [Fig. 4](figures/fig4_q1_distribution.png), [Fig. 5](figures/fig5_torque.png),"
        " [Fig. 6](figures/fig6_zmp.png), [sticks](figures/sticks.png), "
        "[convergence](figures/convergence.png).",
        "",
    ]
    return "\n".join(lines)


def compare(num_seeds: int, generations: int | None) -> tuple[str, dict]:
    """PBILc (paper preset) against random sampling around the nominal, ``num_seeds`` each."""
    import time

    import jax
    import numpy as np

    from edagait_jax import runs
    from edagait_jax.config import preset
    from edagait_jax.sweep import vmapped_runs

    cfg = preset("paper")
    e = cfg.eda
    gens = generations or e.generations
    prob = runs.make_problem(cfg)
    objective = runs.host_objective(prob, cfg)
    nominal = np.asarray(prob.nominal(), np.float32)
    seeds = list(range(num_seeds))
    t0 = time.perf_counter()
    states, _ = vmapped_runs(objective, runs.strategy_from_config(cfg, prob), seeds,
                             [e.learning_rate] * num_seeds, nominal, e.sigma0, gens)
    t_pbilc = time.perf_counter() - t0
    pbilc_best = np.asarray(states.best_solution)
    pbilc_fit = np.asarray(states.best_fitness, np.float64)
    mean_move = np.mean(np.abs(np.asarray(states.mean) - nominal[None]), axis=1)
    sigma_ratio = np.mean(np.asarray(states.std), axis=1) / e.sigma0
    # Random sampling: every generation P fresh gaits from N(nominal, sigma0^2); best so far
    # tracked per seed with the same confirmation rule.
    t0 = time.perf_counter()
    rngs = [np.random.default_rng(1000 + s) for s in seeds]
    best_f = np.full(num_seeds, np.inf)
    best_x = np.tile(nominal, (num_seeds, 1))
    for _ in range(gens):
        x = np.concatenate([nominal + e.sigma0 * r.standard_normal((e.population, nominal.size))
                            for r in rngs]).astype(np.float32)
        f, _ = objective(x, best_so_far=best_f)
        f = np.asarray(f, np.float64).reshape(num_seeds, e.population)
        i = np.argmin(f, axis=1)
        better = f[np.arange(num_seeds), i] < best_f
        best_f = np.where(better, f[np.arange(num_seeds), i], best_f)
        best_x[better] = x.reshape(num_seeds, e.population, -1)[np.arange(num_seeds), i][better]
    t_random = time.perf_counter() - t0
    replay = runs.long_replay(prob, cfg.confirm.replay_steps)
    walk_p, walk_r = replay(pbilc_best).walks, replay(best_x).walks
    test = mann_whitney(pbilc_fit, best_f)
    evals = gens * e.population
    lines = [
        f"## PBILc against random sampling, {num_seeds} seeds each, {evals} evaluations a run",
        "",
        f"Random sampling: {e.population} gaits a generation from N(nominal, {e.sigma0}^2), "
        "best so far kept; both with the long-replay confirmation (edagait_jax.confirm). "
        f"Wall time: PBILc {t_pbilc:.0f} s, random {t_random:.0f} s for all seeds "
        "(native backend, vmapped seeds, one batched evaluation a generation).",
        "",
        *markdown_table(
            ["method", "best cost: median [IQR]", "emitted gait walks 100 steps"],
            [["PBILc (paper: P=40, Q=20, alpha=0.01)", median_iqr_text(pbilc_fit),
              f"{int(walk_p.sum())} of {num_seeds}"],
             ["random sampling around the nominal", median_iqr_text(best_f),
              f"{int(walk_r.sum())} of {num_seeds}"]]),
        "",
        f"Mann-Whitney U (two-sided) of the best costs: U = {test.statistic:.1f}, "
        f"p = {test.pvalue:.3g}.",
        f"How far PBILc's Gaussian moved in {gens} generations: mean |mu_G - mu_0| over the "
        f"18 angles {np.median(mean_move):.4f} rad (median over seeds; sigma0 = {e.sigma0}), "
        f"sigma_G / sigma_0 = {np.median(sigma_ratio):.3f}.",
        "",
    ]
    data = dict(pbilc_best_cost=pbilc_fit.tolist(), random_best_cost=best_f.tolist(),
                pbilc_walks=walk_p.tolist(), random_walks=walk_r.tolist(),
                mann_whitney_u=float(test.statistic), p_value=float(test.pvalue),
                mean_move_rad=mean_move.tolist(), sigma_ratio=sigma_ratio.tolist(),
                wall_s=dict(pbilc=t_pbilc, random=t_random), generations=gens)
    jax.clear_caches()
    return "\n".join(lines), data


BLOCK_START = "<!-- reproduction:start (written by experiments/studies/reproduce_paper.py) -->"
BLOCK_END = "<!-- reproduction:end -->"


def results_block(run: Path, data: dict | None) -> str:
    """docs/reproduction.md's results block: the seed-0 table and, with ``data``, PBILc against
    random sampling."""
    import numpy as np

    gait = json.loads((run / "best_gait.json").read_text())
    n, b = gait["nominal_metrics"], gait["metrics"]

    def walk(m):
        return (f"walks, {m['replay_distance']:.2f} m" if m.get("replay_walks") else
                f"falls at step {m.get('replay_steps_walked', float('nan')):.0f}")

    lines = [BLOCK_START, *markdown_table(
        ["gait", "cost (eq. 12)", "ZMP deviation (m^2)", "torque (N*m)",
         "100-step replay in plain MuJoCo"],
        [[name, f"{m['cost']:.3f}", f"{m['zmp_dev']:.2e}", f"{m['torque']:.3f}", walk(m)]
         for name, m in (("nominal (IK)", n), ("learned", b))])]
    if data:
        p, r = np.median(data["pbilc_best_cost"]), np.median(data["random_best_cost"])
        verdict = "does *not* beat" if data["p_value"] >= 0.05 else (
            "beats" if p < r else "loses to")
        lines += ["", f"At the paper's alpha = 0.01 PBILc {verdict} random sampling around the "
                  f"nominal gait at the same budget: median best cost {p:.3f} against {r:.3f} "
                  f"over {len(data['pbilc_best_cost'])} seeds each (Mann-Whitney p = "
                  f"{data['p_value']:.2g}); its Gaussian moves by "
                  f"{np.median(data['mean_move_rad']):.4f} rad in {data['generations']} "
                  "generations."]
    lines.append(BLOCK_END)
    return "\n".join(lines)


def update_block(path: Path, block: str) -> None:
    """Replace the text between the reproduction markers of ``path`` by ``block``."""
    text = path.read_text()
    if BLOCK_START not in text or BLOCK_END not in text:
        raise SystemExit(f"{path}: no reproduction block markers")
    a = text.index(BLOCK_START)
    b = text.index(BLOCK_END) + len(BLOCK_END)
    path.write_text(text[:a] + block + text[b:])


def run(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", default=str(ROOT / "runs" / "reproduce_paper"), help="run dir")
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="where figures/ and the table go")
    ap.add_argument("--generations", type=int, default=None)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--seeds", type=int, default=10,
                    help="seeds of the PBILc vs random-sampling comparison (0: skip it)")
    args = ap.parse_args(argv)
    cli = ["optimize", "--preset", "paper", "--out", args.out, "--overwrite", "--backend",
           args.backend, "--seed", str(args.seed)]
    if args.generations:
        cli += ["--generations", str(args.generations)]
    if args.no_progress:
        cli.append("--no-progress")
    rc = edagait(cli)
    if rc:
        return rc
    run_dir, docs = Path(args.out), Path(args.docs)
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    for name in FIGS:
        shutil.copy2(run_dir / "figures" / name, docs / "figures" / name)
    text = table(run_dir)
    data = None
    if args.seeds:
        extra, data = compare(args.seeds, args.generations)
        text += "\n" + extra
        (docs / "data").mkdir(exist_ok=True)
        (docs / "data" / "pbilc_vs_random.json").write_text(json.dumps(data, indent=1))
    (docs / "reproduction_table.md").write_text(text)
    page = docs / "reproduction.md"
    if not args.generations and args.seeds and page.exists():  # only the full experiment
        update_block(page, results_block(run_dir, data))         # speaks for the page
    print(f"reproduce_paper: run in {run_dir}; figures in {docs / 'figures'} "
          f"({', '.join(FIGS)}); table in {docs / 'reproduction_table.md'}")
    print((docs / "reproduction_table.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(run())
