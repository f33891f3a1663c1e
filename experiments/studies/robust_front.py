"""The cost-robustness front: what each --min-robustness R hands over, over seeds.

    python experiments/studies/robust_front.py --out runs/front                       # the study
    python experiments/studies/robust_front.py --out runs/front --jobs 8 --threads 2 --pin  # 16c
    python experiments/studies/robust_front.py --out runs/front --report-only        # table, figure

Every run is ``edagait optimize`` (a process of its own, so runs go side by side) of one
*design* at one seed, its gait checked on the same held-out robots (the robustness check's
stream, seed 12345, ``--check-num`` robots, never a training or certification robot):

* ``R=<r>``: the search of ``--search`` (``best``: the best preset, CMA-ES ranked by the exact
  model; ``robust``: the robust preset's search over 8 redrawn robots, without its fixed
  32-robot confirmation) with ``--min-robustness r``: the gait handed over is the cheapest the
  run certified (one-sided 95 % lower bound of its share of fresh robots >= r);
* ``best`` and ``robust``: the two presets as they ship (``robust`` ranks by the exact model's
  cost among the gaits feasible on its 8 redrawn robots, ``robust.risk=exact``, for
  300 generations);
* ``robust_200``: the robust preset at 200 generations (the preset before it ran 300:
  CHANGELOG.md);
* ``robust_mean``: that 200-generation preset ranked by the mean of eq. 12 over its 8 robots
  instead (``robust.risk=mean``, the robust preset before it);
* ``nominal``: the nominal gait (one check; cost 1 by construction);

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
import queue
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
                    help="only these designs (comma-separated: R=0.9, best, robust, robust_200, "
                         "robust_mean, nominal)")
    ap.add_argument("--check-num", type=int, default=1000, help="held-out robots per gait")
    ap.add_argument("--jobs", type=int, default=1, help="runs side by side")
    ap.add_argument("--threads", type=int, default=None,
                    help="rollout threads of each run (EDAGAIT_THREADS; default cores / jobs)")
    ap.add_argument("--pin", action="store_true",
                    help="pin each run to cores of its own (--threads of them; Linux), so that "
                         "runs side by side each time on that many cores")
    ap.add_argument("--generations", type=int, default=None,
                    help="override every design's generations (a longer budget, or a smoke test)")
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
              ["--preset", "robust", "--set", "confirm.robots=0"])
    ps = a.preset_seeds or a.seeds
    out = [(f"R={r:g}", [*search, "--min-robustness", f"{r:g}"], a.seeds)
           for r in (float(v) for v in a.levels.split(","))]
    before = ["--preset", "robust", "--generations", "200"]
    out += [("best", ["--preset", "best"], ps), ("robust", ["--preset", "robust"], ps),
            ("robust_200", before, ps),
            ("robust_mean", [*before, "--set", "robust.risk=mean"], ps),
            ("nominal", [], 1)]
    keep = set(a.designs.split(",")) if a.designs else {n for n, *_ in out}
    return [d for d in out if d[0] in keep]


def _run(a: argparse.Namespace, name: str, args: list[str], seed: int, env: dict,
         cores: queue.Queue | None = None) -> dict:
    """One design at one seed (skipped when its gait file is complete); its row."""
    if cores is None:
        return _run_on(a, name, args, seed, env, None)
    mine = cores.get()  # a free set of cores, handed back when the run ends
    try:
        return _run_on(a, name, args, seed, env, mine)
    finally:
        cores.put(mine)


def _run_on(a, name, args, seed, env, cores) -> dict:
    pin = None if cores is None else (lambda: os.sched_setaffinity(0, cores))
    out = Path(a.out) / name.replace("=", "") / f"s{seed}"
    gait_file = out / "best_gait.json"
    if name == "nominal":
        gait_file = out / "nominal.json"
        if not gait_file.is_file():
            out.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-m", "edagait_jax.cli", "evaluate",
                                  "--nominal", "--check", str(a.check_num), "--json"],
                                 env=env, capture_output=True, text=True, preexec_fn=pin)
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
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, preexec_fn=pin)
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


def _order(rows: list[dict]) -> list[str]:
    """The designs of ``rows``: the R levels rising, then the presets, the nominal gait, and
    any other design in the order met."""
    names = list(dict.fromkeys(r["design"] for r in rows))
    rank = {"best": 1, "robust_mean": 2, "robust_200": 3, "robust": 4, "nominal": 5}

    def key(n):
        if n.startswith("R="):
            return (0, float(n[2:]))
        return (rank.get(n, 6), names.index(n))

    return sorted(names, key=key)


def _table(rows: list[dict]) -> list[str]:
    names = _order(rows)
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


GOAL = (0.30, 98.0)  # the target: exact-model cost <= 0.30 at >= 98 % held out
PRESET_STYLE = {"best": ("tab:red", "s"), "robust": ("tab:blue", "D"),
                "robust_mean": ("tab:purple", "P"), "robust_200": ("tab:cyan", "X"),
                "nominal": ("0.4", "^")}
COST_TOP = 0.65  # the axis' top: a design above it (the nominal gait, cost 1) is drawn at the edge


def _figure(rows: list[dict], path: Path, check_num: int) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.6))
    names = _order(rows)
    levels = [n for n in names if n.startswith("R=")]
    ramp = dict(zip(levels, plt.get_cmap("viridis")(np.linspace(0.1, 0.8, len(levels))),
                    strict=True))
    ax.add_patch(plt.Rectangle((GOAL[1], 0.0), 100.5 - GOAL[1], GOAL[0], color="gold",
                               alpha=0.25, zorder=0, label=f"goal: cost <= {GOAL[0]:.2f} at "
                               f">= {GOAL[1]:.0f} %"))
    for n in names:
        rs = [r for r in rows if r["design"] == n]
        col, mark = (ramp[n], "o") if n in ramp else PRESET_STYLE.get(n, ("k", "o"))
        c = median_iqr([r["cost"] for r in rs])
        s = median_iqr([100 * r["share"] for r in rs])
        shown = {"robust_mean": "robust at 200 generations, robust_risk=mean",
                 "robust_200": "robust at 200 generations"}.get(n, n)
        label = f"{'--min-robustness ' + n[2:] if n in ramp else shown} ({len(rs)} seed" \
                f"{'s' * (len(rs) != 1)})"
        if c[0] > COST_TOP:  # off the axis: a marker at the edge, its cost written beside it
            ax.scatter([s[0]], [COST_TOP - 0.01], marker=mark, color=col, s=40,
                       label=f"{label}, cost {c[0]:.2f}")
            ax.annotate(f"{n}: cost {c[0]:.2f}", (s[0], COST_TOP - 0.01), fontsize=7,
                        xytext=(5, -10), textcoords="offset points")
            continue
        ax.scatter([100 * r["share"] for r in rs], [min(r["cost"], COST_TOP) for r in rs],
                   s=10, alpha=0.35, color=col, marker=mark)
        ax.errorbar([s[0]], [c[0]], xerr=[[s[0] - s[1]], [s[2] - s[0]]],
                    yerr=[[c[0] - c[1]], [c[2] - c[0]]], fmt=mark, color=col, capsize=3,
                    markersize=6, label=label)
    ax.set_ylim(0.24, COST_TOP)
    ax.set_xlim(right=100.5)
    ax.set_xlabel(f"held-out robustness: share of {check_num} fresh robots walked (%)")
    ax.set_ylabel("exact-model cost, eq. 12 (nominal = 1)")
    ax.set_title("pick your point: cost against robustness (median, IQR over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left", framealpha=0.9)
    save_figure(fig, path)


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
        cores = None
        if a.pin:
            have = sorted(os.sched_getaffinity(0))
            if len(have) < a.jobs * threads:
                raise SystemExit(f"--pin: {a.jobs} jobs x {threads} threads need "
                                 f"{a.jobs * threads} cores, this process has {len(have)}")
            cores = queue.Queue()
            for j in range(a.jobs):
                cores.put(set(have[j * threads:(j + 1) * threads]))
        print(f"{len(tasks)} runs, {a.jobs} at a time, {threads} threads each"
              f"{' (each pinned to cores of its own)' * bool(a.pin)}", flush=True)
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max(1, a.jobs)) as pool, \
                open(out / "front.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, FIELDS)
            w.writeheader()
            futures = [pool.submit(_run, a, n, args, s, env, cores) for n, args, s in tasks]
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
    layout = ("the runs' machine and layout: where the study says" if a.report_only else
              f"{os.cpu_count()} CPU threads, {a.jobs} run(s) at a time, {threads} thread(s) "
              f"each{', pinned' * bool(a.pin)}")
    lines = [f"Each gait on the same {a.check_num} held-out robots (check seed 12345); "
             f"{layout}.", "", *_table(rows)]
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
