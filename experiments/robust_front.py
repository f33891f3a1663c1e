"""The cost-robustness front: what each --min-robustness R hands over, over seeds.

    python experiments/robust_front.py --out runs/front                       # the study
    python experiments/robust_front.py --out runs/front --jobs 8 --threads 2  # 16 cores
    python experiments/robust_front.py --out runs/front --report-only         # table, figure

Every run is ``edagait optimize`` (a process of its own, so runs go side by side) of one
*design* at one seed, its gait checked on the same held-out robots (the robustness check's
stream, seed 12345, ``--check-num`` robots, never a training or certification robot):

* ``R=<r>``: the search of ``--search`` (``best``: the best preset, CMA-ES ranked by the exact
  model; ``robust``: the robust preset's ranking over 8 redrawn robots, without its fixed
  32-robot confirmation) with ``--min-robustness r``: the gait handed over is the cheapest the
  run certified (one-sided 95 % lower bound of its share of fresh robots >= r);
* ``best`` and ``robust``: the two presets as they ship;
* ``nominal``: the nominal gait (one check; cost 1 by construction).

Each run's exact-model cost, held-out share, certificate and wall time (the whole process:
start-up, search, certificate and the held-out check) go to
``OUT/front.csv``; ``OUT/front.md`` is the table of medians with IQRs over seeds, and
``OUT/front.png`` the figure (exact-model cost against held-out robustness, a median cross with
IQR arms per design). A run whose ``best_gait.json`` is complete is not run again, so the study
resumes where it stopped.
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

from edagait_jax.stats import markdown_table, median_iqr, pyplot, save_figure

MAKES = ("docs/results.md section 10 (the cost-robustness front): its table, "
         "docs/figures/robust_front.png; data: docs/data/robust_front/")
FIELDS = ("design", "seed", "cost", "share", "ci_lo", "ci_hi", "walks", "robots", "certified",
          "cert_walks", "cert_robots", "cert_bound", "wall_s", "run_dir")


def _parse() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", required=True, help="the study folder")
    ap.add_argument("--levels", default="0.8,0.9,0.95,0.98,0.99",
                    help="the R values of --min-robustness (comma-separated)")
    ap.add_argument("--seeds", type=int, default=5, help="seeds per design (0..N-1)")
    ap.add_argument("--preset-seeds", type=int, default=None,
                    help="seeds of the two presets (default: --seeds)")
    ap.add_argument("--search", choices=("best", "robust"), default="best",
                    help="the search the R designs certify the gaits of")
    ap.add_argument("--designs", default=None,
                    help="only these designs (comma-separated: R=0.9, best, robust, nominal)")
    ap.add_argument("--check-num", type=int, default=1000, help="held-out robots per gait")
    ap.add_argument("--jobs", type=int, default=1, help="runs side by side")
    ap.add_argument("--threads", type=int, default=None,
                    help="rollout threads of each run (EDAGAIT_THREADS; default cores / jobs)")
    ap.add_argument("--generations", type=int, default=None,
                    help="override every design's generations (a smoke test)")
    ap.add_argument("--population", type=int, default=None, help="override P (a smoke test)")
    ap.add_argument("--report-only", action="store_true",
                    help="no runs: the table and figure of OUT/front.csv and of any --add CSV")
    ap.add_argument("--add", action="append", default=[],
                    help="with --report-only: another study's front.csv to report beside it "
                         "(e.g. designs run on another machine)")
    return ap.parse_args()


def _designs(a: argparse.Namespace) -> list[tuple[str, list[str], int]]:
    """``(name, optimize arguments, seeds)`` of every design."""
    search = (["--preset", "best"] if a.search == "best" else
              ["--preset", "robust", "--set", "objective.confirm_robots=0"])
    ps = a.preset_seeds or a.seeds
    out = [(f"R={r:g}", [*search, "--min-robustness", f"{r:g}"], a.seeds)
           for r in (float(v) for v in a.levels.split(","))]
    out += [("best", ["--preset", "best"], ps), ("robust", ["--preset", "robust"], ps),
            ("nominal", [], 1)]
    if a.designs:
        keep = set(a.designs.split(","))
        out = [d for d in out if d[0] in keep]
    return out


def _run(a: argparse.Namespace, name: str, args: list[str], seed: int, env: dict) -> dict:
    """One design at one seed (skipped when its gait file is complete); its row."""
    out = Path(a.out) / name.replace("=", "") / f"s{seed}"
    gait_file = out / "best_gait.json"
    if name == "nominal":
        gait_file = out / "nominal.json"
        if not gait_file.is_file():
            out.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-m", "edagait_jax.cli", "evaluate",
                                  "--nominal", "--check", str(a.check_num), "--json"],
                                 env=env, capture_output=True, text=True)
            if res.returncode:
                raise SystemExit(f"nominal: {res.stderr.strip().splitlines()[-1:]}")
            doc = json.loads(res.stdout)
            doc["wall_s"] = time.perf_counter() - t0
            gait_file.write_text(json.dumps(doc))
        doc = json.loads(gait_file.read_text())
        m = doc["gaits"][0] if "gaits" in doc else doc
        return _row(name, seed, m.get("metrics", m), doc.get("robustness") or m.get("robustness"),
                    None, doc["wall_s"], out)
    done = gait_file.is_file() and json.loads(gait_file.read_text()).get("status") == "complete"
    if not done:
        extra = []
        if a.generations:
            extra += ["--generations", str(a.generations)]
        if a.population:
            extra += ["--population", str(a.population)]
        cmd = [sys.executable, "-m", "edagait_jax.cli", "optimize", *args, *extra,
               "--seed", str(seed), "--check", str(a.check_num), "--no-figures",
               "--no-progress", "--out", str(out), "--overwrite"]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, env=env, capture_output=True, text=True)
        (out / "log.txt").write_text(res.stdout + res.stderr)
        if res.returncode:
            raise SystemExit(f"{name} seed {seed}: exit {res.returncode}; see {out}/log.txt")
        (out / "wall_s.txt").write_text(f"{time.perf_counter() - t0:.1f}\n")
    doc = json.loads(gait_file.read_text())
    wall = out / "wall_s.txt"  # the whole process: start-up, search, certificate, check
    wall = (float(wall.read_text()) if wall.is_file() else
            json.loads((out / "config.json").read_text()).get("wall_time_s"))
    return _row(name, seed, doc["metrics"], doc["robustness"], doc.get("certificate"),
                wall, out)


def _row(name, seed, metrics, check, cert, wall, out) -> dict:
    return dict(design=name, seed=seed, cost=metrics["cost"], share=check["share"],
                ci_lo=check["interval"][0], ci_hi=check["interval"][1], walks=check["walks"],
                robots=check["robots"], certified=None if cert is None else cert["certified"],
                cert_walks=None if cert is None else cert["walks"],
                cert_robots=None if cert is None else cert["robots"],
                cert_bound=None if cert is None else cert["lower_bound"],
                wall_s=wall, run_dir=str(out))


def _table(rows: list[dict]) -> list[str]:
    names = list(dict.fromkeys(r["design"] for r in rows))
    body = []
    for n in names:
        rs = [r for r in rows if r["design"] == n]
        c, s, w = (median_iqr([r[k] for r in rs]) for k in ("cost", "share", "wall_s"))
        cert = [r for r in rs if r["certified"] is not None]
        held = "-"
        if n.startswith("R=") and cert:  # a certified gait's held-out share >= R - CI width
            level = float(n[2:])
            ok = [r["share"] >= level - (r["ci_hi"] - r["ci_lo"]) for r in cert if r["certified"]]
            held = f"{sum(ok)} of {len(ok)}"
        body.append([n, len(rs), f"{c[0]:.3f} [{c[1]:.3f}, {c[2]:.3f}]",
                     f"{100 * s[0]:.1f} % [{100 * s[1]:.1f}, {100 * s[2]:.1f}]",
                     f"{sum(bool(r['certified']) for r in cert)} of {len(cert)}" if cert else "-",
                     held, f"{w[0]:.0f} [{w[1]:.0f}, {w[2]:.0f}]"])
    return markdown_table(["design", "seeds", "exact-model cost, median [IQR]",
                           "held-out robustness, median [IQR]", "certified",
                           "held-out >= R - CI width", "wall s, median [IQR]"], body, "lrrrrrr")


def _figure(rows: list[dict], path: Path, check_num: int) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    names = list(dict.fromkeys(r["design"] for r in rows))
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, max(1, len(names))))
    for n, col in zip(names, colors, strict=True):
        rs = [r for r in rows if r["design"] == n]
        c = median_iqr([r["cost"] for r in rs])
        s = median_iqr([100 * r["share"] for r in rs])
        ax.scatter([100 * r["share"] for r in rs], [r["cost"] for r in rs], s=10, alpha=0.35,
                   color=col)
        ax.errorbar([s[0]], [c[0]], xerr=[[s[0] - s[1]], [s[2] - s[0]]],
                    yerr=[[c[0] - c[1]], [c[2] - c[0]]], fmt="o", color=col, capsize=3,
                    label=f"{n} ({len(rs)} seed{'s' * (len(rs) != 1)})")
    ax.set_xlabel(f"held-out robustness: share of {check_num} fresh robots walked (%)")
    ax.set_ylabel("exact-model cost, eq. 12 (nominal = 1)")
    ax.set_title("pick your point: cost against robustness (median, IQR over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    save_figure(fig, path)
    plt.close(fig)


def main() -> int:
    a = _parse()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    threads = a.threads or max(1, (os.cpu_count() or 1) // max(1, a.jobs))
    env["EDAGAIT_THREADS"] = str(threads)
    rows: list[dict] = []
    if not a.report_only:
        tasks = [(n, args, s) for n, args, k in _designs(a) for s in range(k)]
        print(f"{len(tasks)} runs, {a.jobs} at a time, {threads} threads each", flush=True)
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max(1, a.jobs)) as pool, \
                open(out / "front.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, FIELDS)
            w.writeheader()
            futures = [pool.submit(_run, a, n, args, s, env) for n, args, s in tasks]
            for f in as_completed(futures):  # each row as it comes: a stopped study keeps them
                r = f.result()
                rows.append(r)
                w.writerow(r)
                fh.flush()
                print(f"{r['design']} seed {r['seed']}: cost {r['cost']:.3f}, held-out "
                      f"{100 * r['share']:.1f} %, certified {r['certified']}, "
                      f"{r['wall_s']:.0f} s ({time.perf_counter() - t0:.0f} s in all)",
                      flush=True)
    else:
        for path in [out / "front.csv", *map(Path, a.add)]:
            rows += _read(path)
    lines = [f"Each gait on the same {a.check_num} held-out robots (check seed 12345); "
             f"{os.cpu_count()} CPU threads, {a.jobs} run(s) at a time, {threads} thread(s) "
             f"each.", "", *_table(rows)]
    (out / "front.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    _figure(rows, out / "front.png", a.check_num)
    print(f"wrote {out / 'front.csv'}, {out / 'front.md'}, {out / 'front.png'}")
    return 0


def _read(path: Path) -> list[dict]:
    rows = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            for k in ("cost", "share", "ci_lo", "ci_hi", "wall_s", "cert_bound"):
                r[k] = float(r[k]) if r[k] not in ("", "None") else None
            r["seed"] = int(r["seed"])
            r["certified"] = {"True": True, "False": False}.get(r["certified"])
            rows.append(r)
    return rows


if __name__ == "__main__":
    sys.exit(main())
