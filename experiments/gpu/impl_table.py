"""Throughput and agreement of one MJX setting, with native MuJoCo in the same process.

    python experiments/gpu/impl_table.py --out OUT --impl jax --tag shipped --native
    XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL \\
        python experiments/gpu/impl_table.py --out OUT --impl jax --tag cmdbuf
    python experiments/gpu/impl_table.py --out OUT --impl warp --tag warp
    python experiments/gpu/impl_table.py --out OUT --impl warp --graph-mode NONE --tag warp_nograph
    python experiments/gpu/impl_table.py --out OUT --tag iter1 --iterations 1 --ls-iterations 2
    python experiments/gpu/impl_table.py --out OUT --tag unroll4 --unroll 4
    python experiments/gpu/impl_table.py --out /tmp/t --small --native    # CPU smoke test

One process measures one setting (``--impl`` jax or warp = ``BipedSpec.mjx_impl``, ``--precision``,
``--iterations``/``--ls-iterations`` of MJX's solver (native MuJoCo keeps the shipped 2 and 4:
the agreement is with the shipped physics), ``--unroll`` of the rollout's inner scan, and the
process's ``XLA_FLAGS``, named by ``--tag``), in this order, each record one JSON line of
``OUT/impl_table.jsonl`` as soon as it is taken (device, XLA flags and tag included):

* ``agreement``: 400 gaits from N(nominal, 0.02 rad) (4 steps) by this setting and by native
  MuJoCo (:func:`edagait_jax.agreement.backend_agreement`): feasibility agreement, Spearman,
  Q-best overlap, the same best gait; evaluated twice, so ``bit_identical`` says whether two
  evaluations of the same gaits are the same bit for bit.
* ``plain``: evaluations/s and physics steps/s of the full evaluation (rollout + metrics) of P
  gaits for each ``--populations`` P (first call, compile included, and the median of ``--reps``
  further calls); with ``--native``, native MuJoCo on this host's threads at the same P.
* ``robust``: the robust evaluation of P = total / K gaits on K perturbed robots (batched model
  fields, ``RobustProblem.raw_metrics_per_model``) at the same totals, and natively with
  ``--native``.

The native reference and the gaits are the same in every process (seeded), so rows of several
processes of one call compare. Every record has ``jax_enable_x64`` (JAX's flag as the process
left it) and ``env_jax_enable_x64`` (the environment variable, unset: ``null``); ``dtypes``
records the dtypes of the first plain row's metrics, and ``done`` the flag after the last row
(MuJoCo Warp's evaluation enables 64-bit types only inside its call). ``--budget`` seconds:
rows left once it is spent are skipped (the log says so).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))  # the repository root: edagait_jax
sys.path.insert(0, str(HERE.parent / "bench"))  # experiments/bench/: gpu_speed.py

import gpu_speed  # noqa: E402  (experiments/bench/gpu_speed.py: its log and step count)
from robust_gpu import timed  # noqa: E402  (this folder: first call and median of repeats)

from edagait_jax import BipedProblem, robust  # noqa: E402
from edagait_jax import robots as rb  # noqa: E402
from edagait_jax.agreement import backend_agreement, sample_gaits  # noqa: E402
from edagait_jax.biped.gait import GaitConfig  # noqa: E402
from edagait_jax.biped.spec import BipedSpec  # noqa: E402
from edagait_jax.sim import mjx as mjx_sim  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/impl_table")
    ap.add_argument("--impl", choices=("jax", "warp"), default="jax")
    ap.add_argument("--precision", default="auto")
    ap.add_argument("--tag", default=None, help="the setting's name in the records")
    ap.add_argument("--populations", default="1024,4096,16384,32768")
    ap.add_argument("--robots", type=int, default=16, help="K of the robust rows (0: none)")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--native", action="store_true", help="also native MuJoCo's rows")
    ap.add_argument("--no-agreement", action="store_true")
    ap.add_argument("--budget", type=float, default=float("inf"), help="seconds for the rows")
    ap.add_argument("--small", action="store_true", help="tiny sizes (CPU smoke test)")
    ap.add_argument("--iterations", type=int, default=None,
                    help="MJX's solver iterations (default: BipedSpec's 2; native keeps 2)")
    ap.add_argument("--ls-iterations", type=int, default=None,
                    help="MJX's line-search iterations (default: BipedSpec's 4; native keeps 4)")
    ap.add_argument("--unroll", type=int, default=1,
                    help="lax.scan unroll of each sample interval's control steps (1: none)")
    ap.add_argument("--graph-mode", default=None,
                    choices=("NONE", "JAX", "WARP", "WARP_STAGED", "WARP_STAGED_EX"),
                    help="MuJoCo Warp's CUDA graph capture (--impl warp; default: "
                         "mujoco-mjx's, WARP)")
    args = ap.parse_args(argv)
    mjx_sim.SCAN_UNROLL = args.unroll  # before any rollout is traced
    mjx_sim.WARP_GRAPH_MODE = args.graph_mode  # before any simulator is built
    pops = [int(p) for p in args.populations.split(",")]
    agree_n, chunk = 400, max(pops)
    if args.small:
        pops, args.robots, args.steps, args.reps, agree_n = [16, 32], 2, 1, 1, 40
        chunk = max(pops)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    gait = GaitConfig(num_steps=args.steps)
    tuned = {k: v for k, v in (("iterations", args.iterations),
                               ("ls_iterations", args.ls_iterations)) if v is not None}
    spec = BipedSpec(mjx_impl=args.impl, **tuned)  # native MuJoCo keeps BipedSpec's own
    nat = BipedProblem(gait=gait, backend="mujoco")
    ref = nat.ensure_reference()
    prob = BipedProblem(spec=spec, gait=gait, backend="mjx", reference=ref,
                        precision=args.precision, chunk_size=chunk)
    tag = args.tag or f"{args.impl}_{prob.precision}"
    n = gpu_speed.steps_per_gait(prob)
    base = dict(tag=tag, impl=args.impl, precision=prob.precision, steps=args.steps,
                steps_per_gait=n, threads=os.cpu_count(), iterations=spec.iterations,
                ls_iterations=spec.ls_iterations, unroll=args.unroll,
                graph_mode=args.graph_mode,
                jax_enable_x64=bool(jax.config.jax_enable_x64),
                env_jax_enable_x64=os.environ.get("JAX_ENABLE_X64"))

    def log(rec):
        gpu_speed.log(out, dict(base, **rec), "impl_table.jsonl")

    def left() -> bool:
        return time.perf_counter() - t_start < args.budget

    if not args.no_agreement:
        nat_a = BipedProblem(gait=gait, backend="mujoco")
        mjx_a = BipedProblem(spec=spec, gait=gait, backend="mjx", precision=args.precision,
                             chunk_size=agree_n + 1)
        rec = backend_agreement(agree_n, problems=(nat_a, mjx_a), repeat=2, seed=0)
        rec.pop("device", None)
        rep = rec.pop("repeats")
        log(dict(part="agreement", bit_identical=rep["bit_identical"],
                 repeat_max_abs_diff=rep["max_abs_diff_any"],
                 repeat_feasibility_flips=rep["feasibility_flips"], **rec))

    for p in pops:
        if not left():
            log(dict(part="plain", population=p, skipped="budget spent"))
            continue
        x = sample_gaits(nat, p, 0.02, seed=1)
        prob.simulator.reset()  # no padding to an earlier, larger compiled chunk
        first, t = timed(lambda x=x: prob.raw_metrics(x), args.reps)
        log(dict(part="plain", backend="mjx", population=p, first_s=first, seconds=t,
                 evals_per_s=p / t, steps_per_s=p * n / t))
        if p == pops[0]:  # the metrics' dtypes, and JAX's flag after an evaluation
            m = prob.raw_metrics(x)
            log(dict(part="dtypes", population=p, after_x64=bool(jax.config.jax_enable_x64),
                     dtypes={k: str(np.asarray(v).dtype) for k, v in m.items()}))
        if args.native:
            _, tn = timed(lambda x=x: nat.raw_metrics(x), 1)
            log(dict(part="plain", backend="mujoco", population=p, seconds=tn,
                     evals_per_s=p / tn, steps_per_s=p * n / tn, mjx_vs_native=tn / t))

    k = args.robots
    if k > 0:
        ps = rb.sample(nat.spec, rb.Perturbations(), k, seed=0)
        rp = robust.RobustProblem(prob, ps)
        rn = robust.RobustProblem(nat, ps)
        for total in pops:
            if not left():
                log(dict(part="robust", rollouts=total, skipped="budget spent"))
                continue
            g = max(1, total // k)
            x = sample_gaits(nat, g, 0.02, seed=1)
            prob.simulator.reset()
            first, t = timed(lambda x=x: rp.raw_metrics_per_model(x), args.reps)
            log(dict(part="robust", backend="mjx", rollouts=g * k, gaits=g, robots=k,
                     first_s=first, seconds=t, evals_per_s=g * k / t,
                     steps_per_s=g * k * n / t))
            if args.native:
                _, tn = timed(lambda x=x: rn.raw_metrics_per_model(x), 1)
                log(dict(part="robust", backend="mujoco", rollouts=g * k, gaits=g, robots=k,
                         seconds=tn, evals_per_s=g * k / tn, steps_per_s=g * k * n / tn,
                         mjx_vs_native=tn / t))
    log(dict(part="done", wall_s=time.perf_counter() - t_start,
             after_x64=bool(jax.config.jax_enable_x64)))


if __name__ == "__main__":
    main()
