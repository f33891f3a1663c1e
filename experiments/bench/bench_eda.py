"""Time one EDA generation (ask + tell, jitted; PBILc by default) against population size P and
dimension D.

The fitness is drawn uniformly at random inside the jitted function (O(P) work), so the figure is
the EDA's own cost: sampling ``[P, D]``, ranking ``[P]``, eqs. 13-14. Compile time is measured
separately (first call), then the median of ``--repeats`` calls with ``block_until_ready``.
Combinations whose population ``P * D * 4`` bytes exceed ``--max-bytes`` are skipped.

Usage::

    python experiments/bench/bench_eda.py            # P in 10..1e6, D in 10, 100, 1000
    python experiments/bench/bench_eda.py --quick    # P <= 1e5, fewer repeats
    python experiments/bench/bench_eda.py --out DIR  # CSV in DIR/bench_eda.csv
    python experiments/bench/bench_eda.py --strategy umda   # any name of eda.STRATEGY_INFO
"""

from __future__ import annotations

import argparse
import csv
import platform
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from edagait_jax import eda

POPULATIONS = (10, 100, 1_000, 10_000, 100_000, 1_000_000)
DIMENSIONS = (10, 100, 1000)


def bench_one(population_size: int, num_dims: int, repeats: int,
              strategy: str = "pbilc") -> dict[str, float]:
    """Compile and time one (P, D) combination; returns seconds."""
    s = eda.make_strategy(strategy, num_dims=num_dims, population_size=population_size,
                          num_selected=max(2, population_size // 2), learning_rate=0.1)

    @jax.jit
    def generation(key, state):
        key_ask, key_fit = jax.random.split(key)
        population, state = s.ask(key_ask, state)
        fitness = jax.random.uniform(key_fit, (population_size,))
        return s.tell(state, population, fitness)

    state = s.init(jax.random.key(0), jnp.zeros(num_dims), 1.0)
    keys = jax.random.split(jax.random.key(1), repeats + 1)
    t0 = time.perf_counter()
    state = jax.block_until_ready(generation(keys[0], state))
    compile_s = time.perf_counter() - t0
    times = []
    for k in keys[1:]:
        t0 = time.perf_counter()
        state = jax.block_until_ready(generation(k, state))
        times.append(time.perf_counter() - t0)
    return {"compile_s": compile_s, "median_s": statistics.median(times), "min_s": min(times)}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Makes the ask + tell table of docs/eda.md (Measured figures).")
    parser.add_argument("--quick", action="store_true", help="P <= 1e5 and 3 repeats")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_eda"))
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--max-bytes", type=float, default=4e9)
    parser.add_argument("--strategy", choices=sorted(eda.STRATEGY_INFO), default="pbilc")
    args = parser.parse_args()
    pops = [p for p in POPULATIONS if not args.quick or p <= 100_000]
    repeats = args.repeats or (3 if args.quick else 7)
    device = jax.devices()[0]
    print(f"{args.strategy}: jax {jax.__version__}, {device.platform} ({device.device_kind}), "
          f"{platform.processor() or platform.machine()}, repeats={repeats}")
    header = f"{'P':>9} {'D':>6} {'compile s':>10} {'median ms':>11} {'ms/1e6 P*D':>11}"
    print(header)
    rows = []
    for d in DIMENSIONS:
        for p in pops:
            if p * d * 4 > args.max_bytes:
                print(f"{p:>9} {d:>6}   skipped (P*D*4 = {p * d * 4 / 1e9:.1f} GB)")
                continue
            r = bench_one(p, d, repeats, args.strategy)
            per = 1e3 * r["median_s"] / (p * d / 1e6)
            print(f"{p:>9} {d:>6} {r['compile_s']:>10.3f} {1e3 * r['median_s']:>11.3f} "
                  f"{per:>11.3f}", flush=True)
            rows.append({"strategy": args.strategy, "population_size": p, "num_dims": d, **r,
                         "jax": jax.__version__, "backend": device.platform})
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_eda.csv"
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
