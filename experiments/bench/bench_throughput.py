"""Throughput benchmark: MJX against native MuJoCo on this machine, in one run.

The same front end as ``edagait benchmark`` (this script forwards its arguments to it):

    python experiments/bench/bench_throughput.py --preset cpu          # 2-core CPU: P up to 4096
    python experiments/bench/bench_throughput.py --preset gpu          # one GPU: P up to 65536
    python experiments/bench/bench_throughput.py --populations 64,1024 --backends mujoco

Prints a table, writes bench_throughput.csv, physics_checks.csv and bench_throughput.png under
--out (default runs/bench). See docs/benchmarks.md for committed figures.
"""

import sys

from edagait_jax.cli import main

MAKES = ("Makes the throughput tables and figures of docs/benchmarks.md (docs/benchmarks/"
         "*_bench_throughput.csv and .png); the options are those of `edagait benchmark`:")

if __name__ == "__main__":
    if {"-h", "--help"} & set(sys.argv[1:]):
        print(MAKES, end="\n\n")
    sys.exit(main(["benchmark", *sys.argv[1:]]))
