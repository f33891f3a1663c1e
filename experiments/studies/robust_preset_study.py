"""Which robust optimization gives the lowest exact-model cost at high robustness?

    python experiments/studies/robust_preset_study.py --out runs/robust_preset \\
        --designs preset,fixed8,plain --seeds 0-9 --workers 1          # hours on 2 cores
    python experiments/studies/robust_preset_study.py --quick --out /tmp/rps  # a smoke test, ~1 min
    # on a machine with many cores: 8 runs side by side, 2 rollout threads each
    EDAGAIT_THREADS=2 python experiments/studies/robust_preset_study.py --workers 8 ...

Each (design, seed) is one ``edagait optimize`` run (a subprocess, no figures, no video, no
per-run check), then ``edagait robustness`` of its ``best_gait.json`` on the same ``--check-num``
fresh perturbed robots (seed ``--check-seed``, default 12345, the default ranges; no run
trains on them: fixed training robots come from ``robust.seed`` 0, redrawn ones from
their own stream). Per run: the exact-model cost of eq. 12 (what a plain run ranks by), the
share of the check's robots it walks 100 steps on with its 95 % Wilson interval, the steps
walked, the evaluations and the run's wall time.

Designs (``DESIGNS``; every one CMA-ES, P = 40, from the nominal gait at sigma0 0.02 rad, the
``best`` preset's search): the exact model at 4,000 and 8,000 evaluations; K robots fixed for
the whole run vs redrawn every generation (common random numbers within a generation); K; mean
vs CVaR vs worst; the budget.

Writes as each run finishes (``--resume`` skips the runs already in OUT/results.csv):
``OUT/results.csv`` (one row per run), then ``OUT/results.md`` (per design: median and IQR of
cost and robustness over the seeds, and each run) and ``OUT/front.png`` (robustness against
exact-model cost, every run a dot, each design's medians a cross).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from edagait_jax.stats import markdown_table, median_iqr_text, pyplot, save_figure

ROOT = Path(__file__).resolve().parents[2]
MAKES = ("docs/results.md section 9 (a robust preset): its tables and "
         "docs/figures/robust_preset_front.png; data: docs/data/robust_preset/")

REDRAW = ["--set", "robust.redraw=true"]
#: name -> (what it is, optimize arguments on top of --preset best).
DESIGNS: dict[str, tuple[str, list[str]]] = {
    "plain": ("exact model, 4,000 evaluations (--preset best)", []),
    "plain_g200": ("exact model, 8,000 evaluations", ["--generations", "200"]),
    "fixed8_g100": ("8 fixed robots, mean, 4,000 evaluations", ["--robust", "8"]),
    "fixed8": ("8 fixed robots, mean, 8,000 evaluations", ["--robust", "8", "--generations",
                                                           "200"]),
    "fixed16": ("16 fixed robots, mean, 8,000 evaluations", ["--robust", "16", "--generations",
                                                             "200"]),
    "fixed8_cvar": ("8 fixed robots, CVaR 0.75, 8,000 evaluations",
                    ["--robust", "8", "--generations", "200", "--set",
                     "robust.risk=cvar"]),
    "redraw8_g100": ("8 robots redrawn each generation, mean, 4,000 evaluations",
                     ["--robust", "8", *REDRAW]),
    "redraw8": ("8 robots redrawn each generation, mean, 8,000 evaluations",
                ["--robust", "8", "--generations", "200", *REDRAW]),
    "redraw8_g400": ("8 robots redrawn each generation, mean, 16,000 evaluations",
                     ["--robust", "8", "--generations", "400", *REDRAW]),
    "redraw8_cvar": ("8 robots redrawn each generation, CVaR 0.75, 8,000 evaluations",
                     ["--robust", "8", "--generations", "200", *REDRAW,
                      "--set", "robust.risk=cvar"]),
    "redraw16": ("16 robots redrawn each generation, mean, 8,000 evaluations",
                 ["--robust", "16", "--generations", "200", *REDRAW]),
    "redraw4": ("4 robots redrawn each generation, mean, 8,000 evaluations",
                ["--robust", "4", "--generations", "200", *REDRAW]),
}
CONFIRM = ["--set", "confirm.robots=8"]
DESIGNS.update({
    "plain_confirm8": ("exact model, 8 robots in the long-replay confirmation, 8,000 "
                       "evaluations", ["--generations", "200", *CONFIRM]),
    "plain_confirm8_g400": ("exact model, 8 robots in the confirmation, 16,000 evaluations",
                            ["--generations", "400", *CONFIRM]),
    "fixed8_confirm8": ("8 fixed robots, mean, 8 robots in the confirmation, 8,000 "
                        "evaluations", ["--robust", "8", "--generations", "200", *CONFIRM]),
    "redraw8_confirm8": ("8 robots redrawn each generation, mean, 8 robots in the "
                         "confirmation, 8,000 evaluations",
                         ["--robust", "8", "--generations", "200", *REDRAW, *CONFIRM]),
    "plain_confirm16": ("exact model, 16 robots in the confirmation, 8,000 evaluations",
                        ["--generations", "200", "--set", "confirm.robots=16"]),
})
#: The robust preset: which design `--preset robust` ships (kept equal to config.PRESETS).
PRESET_DESIGN = "preset"
DESIGNS[PRESET_DESIGN] = ("--preset robust", ["--preset", "robust"])
DESIGNS["preset_confirm16"] = ("--preset robust with 16 robots in the confirmation (the preset "
                               "before 32)", ["--preset", "robust", "--set",
                                              "confirm.robots=16"])

COLUMNS = ("design", "seed", "cost", "share", "lo", "hi", "walks", "robots", "median_steps",
           "p10_steps", "evaluations", "run_wall_s", "check_wall_s")


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def _edagait(*args: str, env: dict) -> str:
    cmd = [sys.executable, "-m", "edagait_jax.cli", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[2:])} failed ({res.returncode}): "
                           f"{res.stderr.strip()[-2000:]}")
    return res.stdout


def run_one(design: str, seed: int, out: Path, args) -> dict:
    """One optimization and its robustness check; returns the results row."""
    extra = DESIGNS[design][1]
    run_dir = out / "runs" / f"{design}_seed{seed}"
    env = dict(os.environ)
    preset = [] if "--preset" in extra else ["--preset", "best"]
    budget = ["--generations", "5", "--population", "8"] if args.quick else []
    t0 = time.perf_counter()
    _edagait("optimize", *preset, *extra, *budget, "--seed", str(seed), "--out", str(run_dir),
             "--overwrite", "--no-figures", "--no-video", "--no-progress", "--check", "0",
             env=env)
    run_wall = time.perf_counter() - t0
    gait = run_dir / "best_gait.json"
    doc = json.loads(gait.read_text())
    cfg = json.loads((run_dir / "config.json").read_text())
    t0 = time.perf_counter()
    rob = json.loads(_edagait("robustness", str(gait), "--num", str(args.check_num), "--seed",
                              str(args.check_seed), "--steps", str(args.check_steps), "--json",
                              env=env))
    check_wall = time.perf_counter() - t0
    g = rob["gaits"][0]
    return dict(design=design, seed=seed, cost=doc["metrics"]["cost"],
                share=g["success_rate"], lo=g["ci95"][0], hi=g["ci95"][1],
                walks=round(g["success_rate"] * args.check_num), robots=args.check_num,
                median_steps=g["median_steps"], p10_steps=g["q10_steps"],
                evaluations=cfg["generations_done"] * cfg["config"]["eda"]["population"],
                run_wall_s=round(run_wall, 1), check_wall_s=round(check_wall, 1))


def read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open() as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in COLUMNS[1:]:
            r[k] = float(r[k])
        r["seed"] = int(r["seed"])
    return rows


def summarize(rows: list[dict], out: Path) -> str:
    """OUT/results.md and OUT/front.png from the rows; returns the markdown."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["design"], []).append(r)
    lines = [f"Robustness: share of the same {int(rows[0]['robots'])} fresh perturbed robots "
             f"(seed {rows[0].get('check_seed', 12345)}, default ranges) on which the gait walks "
             f"100 steps; cost: eq. 12 on the exact model. Medians over seeds, IQR in "
             f"brackets.", ""]
    cells = []
    for name, rs in by.items():
        share = np.array([r["share"] for r in rs])
        cells.append([name, DESIGNS.get(name, ("?",))[0], len(rs),
                      median_iqr_text([r["cost"] for r in rs], ".3f"),
                      median_iqr_text(share, ".1f", scale=100, unit=" %"),
                      f"{int(np.sum(share >= 0.98))} of {len(rs)}",
                      f"{np.median([r['run_wall_s'] for r in rs]):.0f}"])
    lines += markdown_table(["design", "what", "seeds", "median cost [IQR]",
                             "median robustness [IQR]", "runs >= 98 %", "median run wall (s)"],
                            cells, "llrllrr")
    lines += ["", "Every run:", "", *markdown_table(
        ["design", "seed", "cost", "robustness (95 % CI)", "median steps", "evaluations",
         "run wall (s)"],
        [[r["design"], r["seed"], f"{r['cost']:.3f}",
          f"{100 * r['share']:.1f} % ({100 * r['lo']:.1f}-{100 * r['hi']:.1f})",
          f"{r['median_steps']:.0f}", int(r["evaluations"]), f"{r['run_wall_s']:.0f}"]
         for r in sorted(rows, key=lambda r: (r["design"], r["seed"]))], "lrrlrrr")]
    text = "\n".join(lines) + "\n"
    (out / "results.md").write_text(text)
    _front(by, out / "front.png")
    return text


def _front(by: dict[str, list[dict]], path: Path) -> None:
    fig, ax = pyplot().subplots(figsize=(7.5, 5))
    for i, (name, rs) in enumerate(by.items()):
        color = f"C{i % 10}"
        c = [r["cost"] for r in rs]
        s = [100 * r["share"] for r in rs]
        ax.scatter(c, s, s=14, color=color, alpha=0.5)
        ax.scatter([np.median(c)], [np.median(s)], marker="X", s=120, color=color,
                   edgecolor="k", label=f"{name} (median of {len(rs)})")
    ax.axhline(98, color="0.5", lw=0.8, ls="--")
    ax.axvline(0.30, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("exact-model cost, eq. 12 (lower is better)")
    ax.set_ylabel("walks 100 steps on fresh perturbed robots (%)")
    ax.set_title("Robustness against cost, CMA-ES (P = 40): each dot a seed's gait")
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--designs", default=f"{PRESET_DESIGN},fixed8_g100,plain",
                    help=f"comma-separated, of: {', '.join(DESIGNS)}")
    ap.add_argument("--seeds", type=_seeds, default=list(range(10)), help="e.g. 0-9 or 0,3,5")
    ap.add_argument("--workers", type=int, default=1, help="runs side by side")
    ap.add_argument("--check-num", type=int, default=1000)
    ap.add_argument("--check-seed", type=int, default=12345)
    ap.add_argument("--check-steps", type=int, default=100)
    ap.add_argument("--out", default="runs/robust_preset")
    ap.add_argument("--resume", action="store_true", help="skip runs already in results.csv")
    ap.add_argument("--quick", action="store_true",
                    help="5 generations of P = 8, 8 robots, 6-step checks: a smoke test")
    args = ap.parse_args(argv)
    designs = [d.strip() for d in args.designs.split(",") if d.strip()]
    unknown = [d for d in designs if d not in DESIGNS]
    if unknown:
        ap.error(f"unknown design(s) {', '.join(unknown)}; known: {', '.join(DESIGNS)}")
    if args.quick:
        args.check_num, args.check_steps = 8, 6
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "results.csv"
    rows = read_rows(csv_path) if args.resume else []
    if not args.resume:
        csv_path.unlink(missing_ok=True)
    done = {(r["design"], r["seed"]) for r in rows}
    jobs = [(d, s) for d in designs for s in args.seeds if (d, s) not in done]
    print(f"robust_preset_study: {len(jobs)} runs ({len(done)} done before), "
          f"{args.workers} side by side, EDAGAIT_THREADS={os.environ.get('EDAGAIT_THREADS')}",
          file=sys.stderr, flush=True)
    new = not csv_path.is_file()
    t_start = time.perf_counter()
    with csv_path.open("a", newline="") as f, ThreadPoolExecutor(args.workers) as pool:
        w = csv.DictWriter(f, COLUMNS)
        if new:
            w.writeheader()
        futures = {pool.submit(run_one, d, s, out, args): (d, s) for d, s in jobs}
        for k, fut in enumerate(as_completed(futures), 1):
            d, s = futures[fut]
            try:
                row = fut.result()
            except Exception as e:  # one failed run is reported, the others go on
                print(f"  [{k}/{len(jobs)}] {d} seed {s}: FAILED: {e}", file=sys.stderr,
                      flush=True)
                continue
            w.writerow(row)
            f.flush()
            rows.append(row)
            print(f"  [{k}/{len(jobs)}] {d} seed {s}: cost {row['cost']:.3f}, walks on "
                  f"{100 * row['share']:.1f} % ({row['run_wall_s']:.0f} s + check "
                  f"{row['check_wall_s']:.0f} s; {time.perf_counter() - t_start:.0f} s in all)",
                  file=sys.stderr, flush=True)
    if rows:
        print(summarize(rows, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
