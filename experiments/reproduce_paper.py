"""Reproduce the paper's experiment (section VI): PBILc, sample 40 keep 20, alpha 0.01, 200 gens.

Runs ``edagait optimize --preset paper`` through the CLI's own code path (``edagait_jax.cli.main``),
then copies Figs. 4-6, the stick-figure strip and the convergence curve to ``docs/figures/`` and
writes ``docs/reproduction_table.md`` (cost, ZMP deviation, torque, steps walked, distance of the
nominal gait and of the learned one, and the run time).

Usage::

    python experiments/reproduce_paper.py                    # ~1-2 min on a 2-core CPU (native)
    python experiments/reproduce_paper.py --generations 50 --out runs/quick_paper
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

from edagait_jax.cli import main as edagait

ROOT = Path(__file__).resolve().parents[1]
FIGS = ("fig4_q1_distribution.png", "fig5_torque.png", "fig6_zmp.png", "sticks.png",
        "convergence.png")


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
        "experiments/reproduce_paper.py` (edagait " + cfg["edagait_version"] + ").",
        "",
        "| gait | cost (eq. 12) | ZMP deviation (m^2, mean 1/2 dx^2) | torque (N*m, mean sum "
        "abs tau) | steps walked | distance (m) | violation |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in (("nominal (IK)", n), ("learned (best)", b)):
        lines.append(f"| {name} | {m['cost']:.4f} | {m['zmp_dev']:.3e} | {m['torque']:.4f} | "
                     f"{m['steps_walked']:.0f} of {steps} | {m['distance']:.3f} | "
                     f"{m['violation']:.3g} |")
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


def run(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "reproduce_paper"), help="run dir")
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="where figures/ and the table go")
    ap.add_argument("--generations", type=int, default=None)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true")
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
    (docs / "reproduction_table.md").write_text(table(run_dir))
    print(f"reproduce_paper: run in {run_dir}; figures in {docs / 'figures'} "
          f"({', '.join(FIGS)}); table in {docs / 'reproduction_table.md'}")
    print((docs / "reproduction_table.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(run())
