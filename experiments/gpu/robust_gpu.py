"""Robust evaluation on MJX with batched models (issue 14): throughput and agreement.

    python experiments/gpu/robust_gpu.py --out runs/robust_gpu [--parts throughput agreement]
    python experiments/gpu/robust_gpu.py --out /tmp/r --small          # CPU smoke test

* ``throughput``: B = P x K rollouts of 4-step gaits (P gaits from N(nominal, 0.02), K robots
  from ``robots.sample``) as the robust objective runs them (``RobustProblem.
  raw_metrics_per_model``: one vmapped program, every lane its robot's model fields), against
  the plain evaluation of B gaits on the exact model in the same process: physics steps/s of
  each and their ratio (what batching the model costs); and native MuJoCo's robust evaluation
  on this host's threads (one MjModel per rollout) for the x-native figure.
* ``agreement``: the robust fitness (mean of eq. 12 over the K robots, infeasible unless
  feasible on all K) of N gaits (N(nominal, sigma^2), or around ``--center``'s gait) by MJX's
  batched models and by native MuJoCo, both normalized by
  native's nominal reference: feasibility agreement, Spearman, Q-best overlap (blocks of 40,
  Q = 20), the same best gait; and the per-rollout feasibility agreement of the N x K pairs.

Each record is one JSON line in ``OUT/robust_gpu.jsonl`` (device and XLA flags included).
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

from edagait_jax import BipedProblem, robust  # noqa: E402
from edagait_jax import robots as rb  # noqa: E402
from edagait_jax.agreement import compare, sample_gaits  # noqa: E402
from edagait_jax.objective.bands import INFEASIBLE  # noqa: E402


def log(out: Path, rec: dict) -> None:
    """One JSON line of ``rec`` in ``out / robust_gpu.jsonl`` (and on stdout)."""
    gpu_speed.log(out, rec, "robust_gpu.jsonl")


def timed(fn, reps: int = 3) -> tuple[float, float]:
    """(first call's seconds, compile included; median of ``reps`` further calls)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times))


def part_throughput(args, out, ref):
    k, b = args.robots, args.rollouts
    p = b // k
    prob = BipedProblem(backend="mjx", reference=ref)
    x = sample_gaits(prob, p, 0.02, seed=1)
    xb = sample_gaits(prob, b, 0.02, seed=1)
    ps = rb.sample(prob.spec, rb.Perturbations(), k, seed=0)
    rp = robust.RobustProblem(prob, ps)
    n = gpu_speed.steps_per_gait(prob)
    first_p, plain = timed(lambda: prob.raw_metrics(xb))
    first_r, rob = timed(lambda: rp.raw_metrics_per_model(x))
    log(out, dict(part="throughput", backend="mjx", precision=prob.precision, rollouts=b,
                  gaits=p, robots=k, plain_s=plain, plain_first_s=first_p,
                  batched_models_s=rob, batched_models_first_s=first_r,
                  plain_steps_per_s=b * n / plain, batched_models_steps_per_s=b * n / rob,
                  ratio_batched_to_plain=plain / rob, gaits_per_s=p / rob))
    nat = BipedProblem(backend="mujoco", reference=ref)
    pn = max(1, args.native_rollouts // k)
    rpn = robust.RobustProblem(nat, ps)
    first_n, wall = timed(lambda: rpn.raw_metrics_per_model(x[:pn]), reps=1)
    log(out, dict(part="throughput", backend="mujoco", threads=os.cpu_count(), rollouts=pn * k,
                  gaits=pn, robots=k, batched_models_s=wall,
                  batched_models_steps_per_s=pn * k * n / wall, gaits_per_s=pn / wall,
                  mjx_vs_native=(b * n / rob) / (pn * k * n / wall)))


def part_agreement(args, out, ref):
    k, num = args.robots, args.gaits
    ps = rb.sample(BipedProblem(backend="mujoco").spec, rb.Perturbations(), k, seed=0)
    rows = {}
    center = None
    if args.center:  # gaits around a handed-over gait, where feasibility on all K is common
        from edagait_jax.runs.gaitfile import load_gait

        center = np.asarray(load_gait(Path(args.center))[0], np.float32)
    for backend in ("mujoco", "mjx"):
        prob = BipedProblem(backend=backend, reference=ref)
        x = sample_gaits(prob, num, args.sigma, seed=2)
        if center is not None:
            x = (x - np.asarray(prob.nominal(), np.float32) + center).astype(np.float32)
        rp = robust.RobustProblem(prob, ps)
        t0 = time.perf_counter()
        fit, m = rp.evaluate(x)
        per = rp.raw_metrics_per_model(x)
        rows[backend] = dict(fitness=np.asarray(fit, np.float64),
                             cost=np.asarray(m["cost_raw"], np.float64),
                             feasible=np.asarray(fit) < INFEASIBLE,
                             pair_feasible=np.asarray(per["violation"]) <= 0,
                             seconds=time.perf_counter() - t0, precision=prob.precision)
    nat, mjx = rows["mujoco"], rows["mjx"]
    stats = compare(nat, mjx)
    log(out, dict(part="agreement", gaits=num, robots=k, precision=mjx["precision"],
                  center=args.center or "nominal", sigma=args.sigma,
                  pair_feasibility_agreement=float(np.mean(nat["pair_feasible"]
                                                           == mjx["pair_feasible"])),
                  pair_feasible_native=float(nat["pair_feasible"].mean()),
                  pair_feasible_mjx=float(mjx["pair_feasible"].mean()),
                  native_s=nat["seconds"], mjx_s=mjx["seconds"], **stats))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/robust_gpu")
    ap.add_argument("--parts", nargs="+", default=["throughput", "agreement"],
                    choices=["throughput", "agreement"])
    ap.add_argument("--robots", type=int, default=8, help="K perturbed robots")
    ap.add_argument("--rollouts", type=int, default=32768, help="P x K of the throughput part")
    ap.add_argument("--native-rollouts", type=int, default=2048)
    ap.add_argument("--gaits", type=int, default=400, help="gaits of the agreement part")
    ap.add_argument("--center", default=None,
                    help="a gait file: the agreement part's gaits from N(its gait, sigma^2) "
                         "instead of N(nominal, sigma^2)")
    ap.add_argument("--sigma", type=float, default=0.02, help="rad, of the agreement's gaits")
    ap.add_argument("--small", action="store_true", help="tiny sizes (CPU smoke test)")
    args = ap.parse_args(argv)
    if args.small:
        args.robots, args.rollouts, args.native_rollouts, args.gaits = 2, 16, 8, 40
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ref = BipedProblem(backend="mujoco").ensure_reference()
    for part in args.parts:
        {"throughput": part_throughput, "agreement": part_agreement}[part](args, out, ref)


if __name__ == "__main__":
    main()
