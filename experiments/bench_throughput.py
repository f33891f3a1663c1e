"""Throughput benchmark: MJX against native MuJoCo on this machine, in one run.

    python experiments/bench_throughput.py --preset cpu          # 2-core CPU: P up to 4096
    python experiments/bench_throughput.py --preset gpu          # one GPU: P up to 65536
    python experiments/bench_throughput.py --populations 64 1024 --backends mujoco

Prints a table, writes bench_throughput.csv, physics_checks.csv and bench_throughput.png under
--out (default runs/bench). See docs/benchmarks.md for committed figures.
"""

import argparse
import os
import sys

from edagait_jax import benchmark


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=sorted(benchmark.PRESETS), default="cpu")
    ap.add_argument("--populations", type=int, nargs="+", help="override the preset's list")
    ap.add_argument("--solvers", nargs="+", help='e.g. "Newton2/4" "CG2/4"')
    ap.add_argument("--backends", nargs="+", default=["mjx", "mujoco"],
                    choices=["mjx", "mujoco"])
    ap.add_argument("--native-max-population", type=int, default=16384)
    ap.add_argument("--time-budget", type=float, default=1e9, help="seconds; skip the rest")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--no-physics-check", action="store_true")
    ap.add_argument("--million", action="store_true",
                    help="also evaluate P = 1,000,000 with MJX, chunked (GPU memory check)")
    ap.add_argument("--chunk-size", type=int, default=32768)
    ap.add_argument("--out", default=os.environ.get("OUT", "runs/bench"))
    a = ap.parse_args(argv)
    preset = benchmark.PRESETS[a.preset]
    benchmark.run(a.populations or preset.populations, backends=a.backends,
                  solvers=a.solvers or preset.solvers, out_dir=a.out,
                  time_budget_s=a.time_budget, native_max_population=a.native_max_population,
                  reps=a.reps, check_physics=not a.no_physics_check, million=a.million,
                  chunk_size=a.chunk_size)
    return 0


if __name__ == "__main__":
    sys.exit(main())
