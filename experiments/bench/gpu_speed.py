"""GPU speed at faithful precision: profile, settings measured alone, segmented evaluation.

One process, one device; every figure of a part is taken in this process, against a baseline
of the same process. Run from the repository root (``experiments/gpu/gpu_speed.sh`` runs all parts,
the deterministic-ops ones in processes of their own, within one time budget):

    python experiments/bench/gpu_speed.py --out OUT --parts profile native variants segmented
    XLA_FLAGS=--xla_gpu_deterministic_ops=true python experiments/bench/gpu_speed.py --out OUT \\
        --parts determinism --tag deterministic_ops

Parts (results appended to OUT/speed.jsonl as they come, tables to OUT/*.md):

* ``profile``: :func:`edagait_jax.profiling.profile_evaluation` of the full evaluation at the
  default precision (float64 on a GPU), P gaits from N(nominal, 0.02 rad): phases, source
  functions, device busy against wall time, scatter ops.
* ``native``: native MuJoCo (``mujoco.rollout`` on every host thread) on the same P gaits.
* ``variants``: the baseline and one change at a time (float32 ``highest``; no joint-limit
  rows; Newton 1 iteration; 2 line-search iterations): physics steps/s of the full evaluation
  (median of 3 calls after compilation), and agreement with native MuJoCo at the baseline
  physics over the first 400 of the gaits (Q-best overlap, Spearman, same best gait).
* ``segmented``: a real optimization (PBILc, P, Q = P/2, alpha 0.01, from the nominal at each
  ``--sigmas`` sigma0) evaluated lockstep and segmented (one segment per gait step), run twice
  with the same seed: the second pass timed (every program compiled by the first), its
  evaluations per second and gaits simulated per segment. (The figures of the first H100 call
  in docs/benchmarks.md were medians of generations 2-3 of a single pass.)
* ``determinism``: throughput and a repeat evaluation (bit-identical or not) under the XLA
  flags this process was started with (``--tag`` names them), and a profile of the phases.

``--small`` shrinks every size for a CPU smoke test.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax import BipedProblem, pbilc
from edagait_jax.agreement import compare, sample_gaits, scored
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.profiling import profile_evaluation, profile_table

MAKES = ("the tables of docs/benchmarks.md 'Where an evaluation spends its time, and the "
         "segmented evaluation' and 'On one H100 (issue 15)' (experiments/gpu/gpu_speed.sh runs "
         "it; raw records in docs/benchmarks/)")

VARIANTS = {
    "baseline": ({}, None),
    "highest (float32)": ({}, "highest"),
    "no joint-limit rows": ({"joint_limits": False}, None),
    "highest + no joint-limit rows": ({"joint_limits": False}, "highest"),
    "scatter-add sums (MJX's own)": ({"mjx_fixed_order_sums": False}, None),
    "Newton 1 iteration": ({"iterations": 1}, None),
    "line search 2 iterations": ({"ls_iterations": 2}, None),
}


def log(out: Path, rec: dict, name: str = "speed.jsonl") -> None:
    """Print ``rec`` (with the device and XLA flags) as one JSON line and append it to
    ``out / name``."""
    rec = dict(rec, device=str(jax.local_devices()[0].device_kind),
               xla_flags=os.environ.get("XLA_FLAGS", ""))
    line = json.dumps(rec, default=float)
    print(line, flush=True)
    with open(out / name, "a") as f:
        f.write(line + "\n")


def steps_per_gait(problem) -> int:
    return problem.gait.control_steps_per_step(problem.spec.timestep) * problem.gait.num_steps


def timed(fn, reps=3):
    jax.block_until_ready(fn())
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def part_profile(args, out, x, precision, spec=None):
    prob = BipedProblem(backend="mjx", precision=precision, reference=(1.0, 1.0),
                        **({"spec": spec} if spec is not None else {}))
    prof = profile_evaluation(prob, x, "/tmp/edagait_trace_" + args.tag, calls=1)
    prof["steps_per_s"] = len(x) * steps_per_gait(prob) / prof["wall_s"]
    name = f"profile_{prof['precision']}_{args.tag}.md"
    (out / name).write_text(profile_table(prof) + "\n\nscatter ops: "
                            + json.dumps(prof["scatter_ops"]) + "\n")
    log(out, dict(part="profile", tag=args.tag, **{k: v for k, v in prof.items()
                                                   if k != "functions"}))
    return prof


def part_native(args, out, x):
    nat = BipedProblem(backend="mujoco")
    nat.ensure_reference()
    jax.block_until_ready(nat.raw_metrics(x[: min(len(x), 64)]))  # compile the metrics
    t0 = time.perf_counter()
    jax.block_until_ready(nat.raw_metrics(x))
    wall = time.perf_counter() - t0
    log(out, dict(part="native", population=len(x), wall_s=wall, threads=os.cpu_count(),
                  steps_per_s=len(x) * steps_per_gait(nat) / wall))
    return nat


def part_variants(args, out, x, nat, names):
    ref = nat.ensure_reference()
    n_agree = min(400, len(x))
    native = scored(nat, {k: np.asarray(v) for k, v in nat.raw_metrics(x[:n_agree]).items()},
                    ref)
    base = None
    for name in names:
        changes, precision = VARIANTS[name]
        spec = dataclasses.replace(nat.spec, **changes)
        prob = BipedProblem(backend="mjx", spec=spec, precision=precision or "auto",
                            reference=ref)
        xs = jnp.asarray(x)
        t0 = time.perf_counter()
        m = prob.raw_metrics(xs)
        jax.block_until_ready(m)
        first = time.perf_counter() - t0
        wall = timed(lambda prob=prob, xs=xs: prob.raw_metrics(xs))
        mine = scored(prob, {k: np.asarray(v)[:n_agree] for k, v in m.items()}, ref)
        agree = compare(native, mine)
        sps = len(x) * steps_per_gait(prob) / wall
        base = base or sps
        log(out, dict(part="variant", variant=name, precision=prob.precision, changes=changes,
                      population=len(x), wall_s=wall, compile_s=first - wall, steps_per_s=sps,
                      vs_baseline=sps / base, **agree))
        del prob, m


def part_segmented(args, out, sigmas, population, generations):
    """The same seeded optimization twice per mode: the first pass compiles every program it
    meets (the segmented evaluation compiles one per batch size it needs), the second is
    timed; evaluations per second over the whole second pass."""
    ref = BipedProblem(backend="mujoco").ensure_reference()
    lock = BipedProblem(backend="mjx", reference=ref)
    seg = BipedProblem(backend="mjx", reference=ref, segments=lock.gait.num_steps)
    for sigma in sigmas:
        for name, prob in (("lockstep", lock), ("segmented", seg)):
            eda = pbilc(num_dims=prob.num_dims, population_size=population,
                        num_selected=population // 2, learning_rate=0.01, lower=prob.lower,
                        upper=prob.upper)
            for timed_pass in (False, True):
                key = jax.random.key(0)
                state = eda.init(key, jnp.asarray(prob.nominal(), jnp.float32), sigma)
                times, counts, feasible, best = [], [], [], []
                for _ in range(generations):
                    key, k = jax.random.split(key)
                    pop, state = eda.ask(k, state)
                    t0 = time.perf_counter()
                    fit, _ = prob.evaluate(pop)
                    fit = np.asarray(fit)
                    times.append(time.perf_counter() - t0)
                    state = eda.tell(state, pop, jnp.asarray(fit))
                    feasible.append(float(np.mean(fit < INFEASIBLE)))
                    best.append(float(fit.min()))
                    if name == "segmented":
                        counts.append(list(prob.simulator.last_counts))
                if not timed_pass:
                    compile_pass_s = float(np.sum(times))
            log(out, dict(part="segmented", mode=name, sigma0=sigma, population=population,
                          generations=generations, compile_pass_s=compile_pass_s,
                          s_per_gen=times, evals_per_s=population * generations / sum(times),
                          feasible_share=feasible, best=best, segment_counts=counts))


def part_determinism(args, out, x):
    spec = dataclasses.replace(BipedProblem().spec,
                               mjx_fixed_order_sums=args.sums == "fixed")
    prob = BipedProblem(backend="mjx", spec=spec, reference=(1.0, 1.0))
    xs = jnp.asarray(x)
    t0 = time.perf_counter()
    a = {k: np.asarray(v) for k, v in prob.raw_metrics(xs).items()}
    first = time.perf_counter() - t0
    repeats = [{k: np.asarray(v) for k, v in prob.raw_metrics(xs).items()}
               for _ in range(args.repeats)]
    wall = timed(lambda: prob.raw_metrics(xs))
    diff = max(float(np.max(np.abs(a[k].astype(np.float64) - b[k]))) for b in repeats
               for k in a)
    flips = max(int(np.sum((a["violation"] <= 0) != (b["violation"] <= 0))) for b in repeats)
    same = all(np.array_equal(a[k], b[k]) for b in repeats for k in a)
    # A digest of the first evaluation's metrics: equal digests in two processes = the same
    # bits across processes (experiments/gpu/gpu_checks.sh compares the saved arrays too).
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(a[k]).tobytes()
                                     for k in sorted(a))).hexdigest()
    np.savez(out / f"determinism_{args.tag}.npz", **a)
    extra = {}
    if args.sums == "fixed" and not args.no_scatter_check:  # vs MJX's scatter-add, same process
        other = dataclasses.replace(spec, mjx_fixed_order_sums=False)
        plain = {k: np.asarray(v) for k, v in BipedProblem(
            backend="mjx", spec=other, reference=(1.0, 1.0)).raw_metrics(xs).items()}
        extra = dict(vs_segment_sum_max_abs_diff={
            k: float(np.max(np.abs(a[k].astype(np.float64) - plain[k]))) for k in a},
            vs_segment_sum_feasibility_flips=int(np.sum((a["violation"] <= 0)
                                                        != (plain["violation"] <= 0))))
    log(out, dict(part="determinism", tag=args.tag, precision=prob.precision, **extra,
                  sums=args.sums, repeats=args.repeats,
                  population=len(x), wall_s=wall, compile_s=first - wall,
                  steps_per_s=len(x) * steps_per_gait(prob) / wall, repeat_max_abs_diff=diff,
                  feasibility_flips=flips, bit_identical=same, digest=digest))
    if not args.no_det_profile:
        part_profile(args, out, x, "auto", spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--out", default="runs/gpu_speed")
    ap.add_argument("--parts", nargs="+", default=["profile", "native", "variants",
                                                   "segmented"])
    ap.add_argument("--population", type=int, default=32768)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--sigmas", nargs="+", type=float, default=[0.02, 0.05])
    ap.add_argument("--generations", type=int, default=4)
    ap.add_argument("--tag", default="default_flags")
    ap.add_argument("--no-det-profile", action="store_true")
    ap.add_argument("--no-scatter-check", action="store_true",
                    help="determinism part with fixed sums: skip the comparison with MJX's "
                         "scatter-add sums")
    ap.add_argument("--sums", choices=("fixed", "scatter"), default="fixed",
                    help="profile and determinism parts: MJX's body-tree sums in a fixed order "
                         "(the default, BipedSpec.mjx_fixed_order_sums) or by MJX's scatter-add "
                         "(the figures in docs/benchmarks/h100_speed_* were taken so)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="determinism part: evaluations compared with the first")
    ap.add_argument("--small", action="store_true", help="tiny sizes (CPU smoke test)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    p = 64 if args.small else args.population
    x = sample_gaits(BipedProblem(backend="mujoco"), p, 0.02, seed=0)
    nat = None
    for part in args.parts:
        t0 = time.perf_counter()
        if part == "profile":
            part_profile(args, out, x, "auto", dataclasses.replace(
                BipedProblem().spec, mjx_fixed_order_sums=args.sums == "fixed"))
        elif part == "native":
            nat = part_native(args, out, x)
        elif part == "variants":
            nat = nat or BipedProblem(backend="mujoco")
            part_variants(args, out, x, nat, args.variants)
        elif part == "segmented":
            part_segmented(args, out, args.sigmas, 32 if args.small else p,
                           2 if args.small else args.generations)
        elif part == "determinism":
            part_determinism(args, out, x)
        else:
            raise SystemExit(f"unknown part {part!r}")
        print(f"## part {part} done in {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
