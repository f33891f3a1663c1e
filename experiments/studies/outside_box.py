"""Gaits outside the box they were trained in: held-out robustness inside and outside the
default ranges, under pushes, and in a second engine, against the exact-model cost.

    python experiments/studies/outside_box.py --out runs/outside \\
        robust=docs/data/robust_front/runs/robust_300_xeon_s*/best_gait.json
    python experiments/studies/outside_box.py --out runs/outside --report-only    # table and figure
    python experiments/studies/outside_box.py --quick --out /tmp/ob nominal=nominal  # a smoke test

Each argument is ``DESIGN=GAIT_FILE`` (a shell glob of gait files gives one row a file; the
design names the rows' group); ``nominal`` is the nominal IK gait. Every gait meets the same
robots (common random numbers) under each condition:

* ``check``: the robustness check's robots (default ranges, check seed 12345, ``--num``), the
  set every run's check draws from;
* ``wide``: the default ranges at 1.5x (:data:`WIDE`: every symmetric range and every range
  from zero 1.5 times as wide, the friction range 1.5 times as wide about its centre), fresh
  robots of seed 2718 (no training stream);
* ``push``: the default ranges and one push on the torso of up to 4 N for 0.1 s at a random
  instant (``Perturbations(push=4)``), fresh robots of seed 3141;
* ``drake`` and ``drake4x`` (with ``--drake N``, where Drake is installed): N robots of the
  check's stream replayed in Drake at the contact matched to MuJoCo's and at 4x its stiffness
  (:mod:`edagait_jax.runs.transfer`).

Per condition the share of robots on which the gait walks ``--steps`` steps, with its 95 %
Wilson interval; per design the medians over its gaits. Writes ``OUT/outside.csv`` (a row a
gait), ``OUT/outside.md`` (medians and ranges per design) and ``OUT/outside.png`` (held-out
share inside and outside the box against exact-model cost). A gait already in
``OUT/outside.csv`` is not measured again.
"""

from __future__ import annotations

import argparse
import csv
import glob
import sys
import time
from pathlib import Path

import numpy as np

from edagait_jax import robots as rb
from edagait_jax import robust
from edagait_jax.config import preset
from edagait_jax.runs.gaitfile import load_gait
from edagait_jax.stats import markdown_table, pyplot, save_figure

MAKES = ("docs/results.md section 11 (robust outside the training box): its table and "
         "docs/figures/outside_box.png; data: docs/data/outside_box/")

#: The default ranges at 1.5x (what ``wide`` draws from; push and contact off).
WIDE = dict(mass=0.15, torso_com=0.15, friction=(0.325, 1.375), servo_gain=0.15,
            servo_lag=(0.0, 0.03), backlash=(0.0, 0.02625), slope_deg=3.0)
CONDITIONS = {
    "check": (None, 12345),
    "wide": (WIDE, 2718),
    "push": (dict(push=4.0), 3141),
}
#: The goals of a gait that walks outside its box (shares in per cent, the cost at most).
GOALS = dict(check=99.0, wide=98.0, push=97.0, drake=99.0, drake4x=95.0)
GOAL_COST = 0.28
FIELDS = ("design", "gait", "cost", *(f"{c}_{k}" for c in (*CONDITIONS, "drake", "drake4x")
                                      for k in ("share", "lo", "hi")), "robots", "wall_s")


def _parse(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("gaits", nargs="*", help="DESIGN=GAIT_FILE (a glob), or nominal=nominal")
    ap.add_argument("--out", required=True)
    ap.add_argument("--num", type=int, default=1000, help="robots per MuJoCo condition")
    ap.add_argument("--conditions", default=",".join(CONDITIONS),
                    help="the MuJoCo conditions to measure (comma-separated; the others NaN)")
    ap.add_argument("--drake", type=int, default=0,
                    help="robots of the check replayed in Drake (0: no Drake conditions)")
    ap.add_argument("--steps", type=int, default=100, help="steps of each replay")
    ap.add_argument("--report-only", action="store_true", help="no replays: table and figure")
    ap.add_argument("--quick", action="store_true", help="8 robots, 6-step replays")
    return ap.parse_args(argv)


def _gaits(items: list[str]) -> list[tuple[str, str]]:
    out = []
    for item in items:
        design, sep, pattern = item.partition("=")
        if not sep:
            raise SystemExit(f"outside_box: {item!r} is not DESIGN=GAIT_FILE")
        files = [pattern] if pattern == "nominal" else sorted(glob.glob(pattern))
        if not files:
            raise SystemExit(f"outside_box: no gait file matches {pattern!r}")
        out += [(design, f) for f in files]
    return out


def _load(path: str):
    """``(decision [D], cfg, cost)`` of a gait file, or of the nominal gait (cost 1)."""
    if path == "nominal":
        from edagait_jax.biped.gait import nominal_decision

        cfg = preset("paper")
        return np.asarray(nominal_decision(cfg.spec, cfg.gait), np.float64), cfg, 1.0
    decision, cfg, _, doc = load_gait(Path(path))
    return decision, cfg, float(doc["metrics"]["cost"])


def _measure(design: str, path: str, a: argparse.Namespace) -> dict:
    decision, cfg, cost = _load(path)
    o = cfg.objective
    row = dict(design=design, gait=path, cost=cost, robots=a.num)
    t0 = time.perf_counter()
    for name, (ranges, seed) in CONDITIONS.items():
        if name not in a.conditions.split(","):
            row.update({f"{name}_{k}": float("nan") for k in ("share", "lo", "hi")})
            continue
        robots = (rb.check_robots(cfg.spec, a.num, seed) if ranges is None else
                  rb.sample(cfg.spec, rb.Perturbations(**ranges), a.num, seed))
        res = robust.robustness(cfg.spec, cfg.gait, decision[None], None, a.num, seed,
                                num_steps=a.steps, robots=robots,
                                height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch)
        lo, hi = res["interval"][0]
        row.update({f"{name}_share": float(res["success_rate"][0]), f"{name}_lo": float(lo),
                    f"{name}_hi": float(hi)})
    for name in ("drake", "drake4x"):
        row.setdefault(f"{name}_share", float("nan"))
        row.setdefault(f"{name}_lo", float("nan"))
        row.setdefault(f"{name}_hi", float("nan"))
    if a.drake > 0:
        from edagait_jax.runs.transfer import matched_contact_of
        from edagait_jax.sim.drake import DrakeReplay

        robots = rb.check_robots(cfg.spec, a.drake, cfg.check.seed)
        for name, scale in (("drake", 1.0), ("drake4x", 4.0)):
            replay = DrakeReplay(cfg.spec, cfg.gait, a.steps,
                                 contact=matched_contact_of(cfg, scale=scale),
                                 height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch)
            k = int(np.sum(replay(decision[None], robots).walks[0]))
            lo, hi = robust.wilson_interval(k, a.drake)
            row.update({f"{name}_share": k / a.drake, f"{name}_lo": lo, f"{name}_hi": hi})
    row["wall_s"] = round(time.perf_counter() - t0, 1)
    return row


def _read(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return [{k: (v if k in ("design", "gait") else float(v)) for k, v in r.items()}
                for r in csv.DictReader(f)]


def _write(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)


def _report(rows: list[dict], out: Path) -> str:
    designs = list(dict.fromkeys(r["design"] for r in rows))
    conds = [c for c in (*CONDITIONS, "drake", "drake4x")
             if any(np.isfinite(r[f"{c}_share"]) for r in rows)]
    table = []
    for d in designs:
        mine = [r for r in rows if r["design"] == d]
        cells = [d, str(len(mine)), _med([r["cost"] for r in mine], 3)]
        cells += [_med([100 * r[f"{c}_share"] for r in mine], 1) for c in conds]
        table.append(cells)
    head = ["design", "gaits", "cost", *(f"{c} %" for c in conds)]
    text = "\n".join(markdown_table(head, table))
    (out / "outside.md").write_text(
        "Median [min, max] over each design's gaits; held-out shares in per cent of robots "
        f"({int(rows[0]['robots'])} a MuJoCo condition).\n\n" + text + "\n")
    plt = pyplot()
    fig, axes = plt.subplots(1, len(conds), figsize=(3.6 * len(conds), 3.4), sharey=True)
    for ax, c in zip(np.atleast_1d(axes), conds, strict=True):
        for d in designs:
            mine = [r for r in rows if r["design"] == d]
            ax.scatter([100 * r[f"{c}_share"] for r in mine], [r["cost"] for r in mine],
                       label=d, s=18)
        if c in GOALS:  # the goal: right of the dotted line, below the dashed one
            ax.axvline(GOALS[c], color="0.5", ls=":", lw=1)
        ax.axhline(GOAL_COST, color="0.5", ls="--", lw=1)
        ax.set_title(f"{c} (goal >= {GOALS[c]:g} %)" if c in GOALS else c)
        ax.set_xlabel("walks on (% of robots)")
    np.atleast_1d(axes)[0].set_ylabel("exact-model cost (eq. 12)")
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    save_figure(fig, out / "outside.png")
    return text


def _med(values, digits: int) -> str:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return "-"
    return f"{np.median(v):.{digits}f} [{v.min():.{digits}f}, {v.max():.{digits}f}]"


def main(argv=None) -> int:
    a = _parse(argv)
    if a.quick:
        a.num, a.steps = 8, 6
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = _read(out / "outside.csv")
    if not a.report_only:
        done = {(r["design"], r["gait"]) for r in rows}
        for design, path in _gaits(a.gaits):
            if (design, path) in done:
                continue
            rows.append(_measure(design, path, a))
            r = rows[-1]
            print(f"{design} {path}: cost {r['cost']:.3f}, " + ", ".join(
                f"{c} {100 * r[f'{c}_share']:.1f} %" for c in (*CONDITIONS, "drake", "drake4x")
                if np.isfinite(r[f"{c}_share"])) + f" ({r['wall_s']:.0f} s)", flush=True)
            _write(out / "outside.csv", rows)
    if rows:
        print(_report(rows, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
