"""Feasible share of gaits sampled around the nominal, overall and per constraint.

    python experiments/studies/feasibility.py              # before/after table, 2,000 gaits a sigma
    python experiments/studies/feasibility.py --sensitivity     # plus each tolerance at x0.5 and x2
    python experiments/studies/feasibility.py --num-gaits 200 --out runs/feasibility

Gaits are drawn from N(nominal, sigma^2) for sigma in ``--sigmas`` (seeded) and evaluated with the
native backend (4 steps, the default gait). "before" is the objective as it was up to version
0.1.0 (GC1's floor slack 1 mm, ZC against the phase schedule's support, no scuff constraint),
reproduced by config overrides; "after" is today's default. A constraint "binds" for a gait when
its violation measure is > 0. Writes ``feasibility.json`` and ``feasibility.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from edagait_jax.config import ConfigError, RunConfig
from edagait_jax.problem import CONSTRAINT_NAMES
from edagait_jax.stats import markdown_row, markdown_table

MAKES = ("the before/after feasibility table and (--sensitivity) the tolerance sensitivity "
         "table of docs/objective.md (Tolerances, and the measurements they are argued from)")

BEFORE = {"objective.gc1_floor_slack": 0.001, "objective.zc_support": "schedule",
          "objective.w_scuff": 0.0}
# Each tolerance at a lower and a higher value than its default.
SENSITIVITY = {"gc1_floor_slack": (0.0015, 0.006), "scuff_guard": (0.15, 0.375),
               "fall_height_ratio": (0.6, 0.8), "fall_pitch": (math.pi / 8, math.pi / 3),
               "min_step_ratio": (0.6, 0.9), "min_progress_ratio": (0.25, 0.75)}


def feasible_shares(cfg: RunConfig, sigma: float, num: int, seed: int = 0) -> dict[str, float]:
    """Share of ``num`` gaits from N(nominal, sigma) that are feasible / violate each constraint.

    A constraint with weight 0 does not count (it is reported as NaN).
    """
    from edagait_jax import runs

    prob = runs.make_problem(cfg, backend="mujoco")
    rng = np.random.default_rng(seed)
    x = (prob.nominal() + rng.normal(0.0, sigma, (num, prob.num_dims))).astype(np.float32)
    _, m = prob.evaluate(x)
    m = {k: np.asarray(v) for k, v in m.items()}
    out = {"feasible": float(np.mean(m["violation"] <= 0))}
    o = cfg.objective
    for name in CONSTRAINT_NAMES:
        weight = getattr(o, f"w_{name}", 1.0)
        out[name] = float(np.mean(m[name] > 0)) if weight > 0 else float("nan")
    return out


def _cell(v: float) -> str:
    return "-" if v != v else f"{100 * v:.1f} %"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, epilog=f"Makes {MAKES}.",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-gaits", type=int, default=2000)
    ap.add_argument("--sigmas", type=float, nargs="+", default=[0.02, 0.05])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sensitivity", action="store_true",
                    help="also each tolerance at a lower and a higher value (sigma 0.02)")
    ap.add_argument("--out", default="runs/feasibility")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    after = RunConfig()
    before = after.with_overrides(BEFORE)
    results: dict[str, dict] = {"num_gaits": a.num_gaits, "seed": a.seed, "table": {}}
    cols = ["feasible", *CONSTRAINT_NAMES]
    lines = [f"{a.num_gaits} gaits per row from N(nominal, sigma^2), native MuJoCo, 4 steps; "
             "share of gaits feasible, and violating each constraint.", "",
             *markdown_table(["sigma (rad)", "objective", *cols])]
    for sigma in a.sigmas:
        for label, cfg in (("before", before), ("after", after)):
            row = feasible_shares(cfg, sigma, a.num_gaits, a.seed)
            results["table"][f"{label}@{sigma}"] = row
            lines.append(markdown_row([sigma, label, *(_cell(row[c]) for c in cols)]))
            print(lines[-1], flush=True)
    if a.sensitivity:
        head = ["tolerance", "lower value", "feasible", "default", "feasible", "higher value",
                "feasible"]
        lines += ["", "Sensitivity (sigma 0.02): feasible share with one tolerance changed.", "",
                  *markdown_table(head)]
        base = feasible_shares(after, 0.02, a.num_gaits, a.seed)["feasible"]
        results["sensitivity"] = {}
        for name, (low, high) in SENSITIVITY.items():
            v = getattr(after.objective, name)
            shares = []
            for val in (low, high):
                try:
                    shares.append(feasible_shares(after.with_overrides({f"objective.{name}": val}),
                                                  0.02, a.num_gaits, a.seed)["feasible"])
                except ConfigError:  # the nominal gait itself violates the tolerance
                    shares.append(float("nan"))
            results["sensitivity"][name] = dict(default=v, low=low, high=high, base=base,
                                                feasible_low=shares[0], feasible_high=shares[1])
            lines.append(markdown_row([name, f"{low:.4g}", _cell(shares[0]), f"{v:.4g}",
                                       _cell(base), f"{high:.4g}", _cell(shares[1])]))
            print(lines[-1], flush=True)
    (out / "feasibility.json").write_text(json.dumps(results, indent=1))
    (out / "feasibility.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
