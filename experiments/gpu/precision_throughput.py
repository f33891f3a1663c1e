"""MJX throughput of the full evaluation at each precision, in one process.

    python experiments/gpu/precision_throughput.py --population 32768 \
        --precision highest default float64 --csv runs/throughput.csv

Each precision gets its own BipedProblem (Newton 2/4, 4 walking steps) measured with
edagait_jax.benchmark.bench_mjx (median of --reps steady calls; compile = first call minus a
steady one). Rows are appended to --csv (created with a header) with the XLA_FLAGS of this
process, so runs with other flags (e.g. deterministic GPU ops, which must be set before JAX
starts) can be appended by another process and compared in one table.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path

from edagait_jax.sim.precision import PRECISIONS

COLUMNS = ("precision", "deterministic_ops", "population", "physics_steps_per_s",
           "s_per_generation", "compile_s", "device", "xla_flags")


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--population", type=int, default=32768)
    ap.add_argument("--precision", nargs="+", default=["highest", "default", "float64"],
                    choices=PRECISIONS)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--deterministic", action="store_true",
                    help="deterministic GPU kernels (set before JAX initializes)")
    ap.add_argument("--csv", default=None, help="append the rows to this CSV")
    args = ap.parse_args(argv)

    from edagait_jax import device

    if args.deterministic:
        device.enable_deterministic()
    from edagait_jax.benchmark import bench_mjx
    from edagait_jax.biped.gait import GaitConfig
    from edagait_jax.problem import BipedProblem

    rows = []
    for precision in args.precision:
        problem = BipedProblem(gait=GaitConfig(num_steps=args.steps), backend="mjx",
                               precision=precision)
        r = bench_mjx(problem, args.population, reps=args.reps)
        row = dict(precision=precision, deterministic_ops=device.deterministic_requested(),
                   population=args.population, physics_steps_per_s=r["physics_steps_per_s"],
                   s_per_generation=r["s_per_generation"], compile_s=r["compile_s"],
                   device=r["device"], xla_flags=os.environ.get("XLA_FLAGS", ""))
        rows.append(row)
        print(f"{precision:>8} deterministic={row['deterministic_ops']!s:<5} "
              f"P={args.population}: {row['physics_steps_per_s'] / 1e6:.3f} M physics steps/s, "
              f"{row['s_per_generation']:.3f} s/gen, compile {row['compile_s']:.1f} s",
              flush=True)
        if args.csv:
            path = Path(args.csv)
            new = not path.is_file()
            with path.open("a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=COLUMNS)
                if new:
                    w.writeheader()
                w.writerow(row)
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
