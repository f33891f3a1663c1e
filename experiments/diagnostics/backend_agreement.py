"""Ranking agreement of MJX with native MuJoCo (and MJX's repeatability), at one precision.

    python experiments/diagnostics/backend_agreement.py --num-gaits 400 --sigma 0.02 \
        --precision highest \
        --repeat 2 --out runs/agreement

Draws --num-gaits gaits from N(nominal, sigma) (seeded), evaluates them with native MuJoCo and
with MJX at --precision (--impl warp: MuJoCo Warp behind MJX), normalizes both by the native
nominal gait's reference and prints the statistics of edagait_jax.agreement (feasibility
agreement, Spearman of the fitness over all gaits and of the raw eq. 12 cost over the jointly
feasible ones, mean and worst overlap of the Q best in blocks of P, same best gait). --repeat K
evaluates MJX K times on the same gaits and reports the largest difference and the feasibility
flips between repeats. --out DIR writes agreement_<precision>.json and agreement_<precision>.md
(a markdown table) per precision (warp-<precision> with --impl warp); each result is also printed
as one JSON line.

Deterministic GPU kernels are a process setting: run with
XLA_FLAGS=--xla_gpu_deterministic_ops=true, or pass --deterministic (applied before JAX starts).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from edagait_jax.sim.precision import PRECISIONS

MAKES = ("the agreement figures of docs/gpu.md (Agreement with native MuJoCo; with --impl warp, "
         "those of MuJoCo Warp on a CPU: docs/data/warp_cpu/)")


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--num-gaits", type=int, default=400)
    ap.add_argument("--sigma", type=float, default=0.02, help="rad, around the nominal gait")
    ap.add_argument("--steps", type=int, default=4, help="walking steps simulated")
    ap.add_argument("--precision", nargs="+", default=["highest"],
                    choices=PRECISIONS,
                    help="one or more MJX precisions, evaluated one after the other")
    ap.add_argument("--repeat", type=int, default=1, help="MJX evaluations of the same gaits")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--block", type=int, default=40, help="P of the Q-best overlap")
    ap.add_argument("--q", type=int, default=20, help="Q of the Q-best overlap")
    ap.add_argument("--impl", choices=("jax", "warp"), default="jax",
                    help="MJX's implementation (BipedSpec.mjx_impl; warp: float32 only)")
    ap.add_argument("--deterministic", action="store_true",
                    help="deterministic GPU kernels (set before JAX initializes)")
    ap.add_argument("--out", default=None, help="folder for the JSON and markdown results")
    args = ap.parse_args(argv)

    from edagait_jax import device

    if args.deterministic:
        device.enable_deterministic()
    from edagait_jax.agreement import backend_agreement, markdown_table
    from edagait_jax.biped.spec import BipedSpec

    results = []
    for precision in args.precision:
        res = backend_agreement(num_gaits=args.num_gaits, sigma=args.sigma, steps=args.steps,
                                precision=precision, repeat=args.repeat, seed=args.seed,
                                block=args.block, q=args.q, spec=BipedSpec(mjx_impl=args.impl))
        res["impl"] = args.impl
        res["numerics"] = device.numerics_record(precision)
        res["cpu_threads"] = os.cpu_count()
        results.append(res)
        text = markdown_table([res])
        print(json.dumps(res), flush=True)  # one line per result (easy to collect)
        print(text, flush=True)
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            tag = (("warp-" if args.impl == "warp" else "") + precision
                   + ("-deterministic" if device.deterministic_requested() else ""))
            (out / f"agreement_{tag}.json").write_text(json.dumps(res, indent=2) + "\n")
            (out / f"agreement_{tag}.md").write_text(text + "\n")
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
