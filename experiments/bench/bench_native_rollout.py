"""The native rollout APIs of mujoco, side by side on the robust objective's two workloads.

    python experiments/bench/bench_native_rollout.py             # the table on this machine
    python experiments/bench/bench_native_rollout.py --reps 3    # fewer repetitions

``edagait_jax.sim.native.NativeRollout.run`` calls ``mujoco.rollout.rollout(...,
persistent_pool=False)``: a thread pool made and joined per call. mujoco 4.x also has a pool
kept between calls (``persistent_pool=True``), a ``mujoco.rollout.Rollout`` object that owns its
pool (``with Rollout(nthread=n) as r: r.rollout(...)``), output buffers handed in (``state=``,
``sensordata=``: no allocation per call) and a ``chunk_size`` per thread. Two workloads, each
a batch of perturbed robots (one ``MjModel`` per rollout, as the robust ranking and the
confirmation run them): one generation of the robust preset's objective (40 gaits x 8 robots,
the 4-step horizon) and one batch of the confirmation's 100-step replays (16 robots). Every
variant is timed in the same process, interleaved, ``--reps`` times; the table gives the median
rollouts/s, the ratio against ``persistent_pool=False`` and whether the states are bit for bit
those of the baseline.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from mujoco import rollout as mj_rollout

from edagait_jax import robots as rb
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim.native import default_threads
from edagait_jax.sim.replay import Replay
from edagait_jax.stats import markdown_table

MAKES = "the native-rollout table of docs/benchmarks.md ('The native rollout APIs')"


def _workloads(spec: BipedSpec, gait: GaitConfig):
    """``{name: (models, state0 [R, nstate], ctrl [R, n, nu])}``."""
    replay = Replay(spec, gait, 100)
    x = replay.native  # the model, its threads and its initial states
    out = {}
    for name, gaits, robots, steps in (("objective 40 x 8, 4 steps", 40, 8, gait.num_steps),
                                       ("replay 1 x 16, 100 steps", 1, 16, 100)):
        ps = rb.sample(spec, rb.Perturbations(), robots, seed=0)
        models = [rb.perturbed_model(x.model, ps, i) for i in range(robots)] * gaits
        n = steps * replay.per_step
        cycle, s0 = replay.start(np.zeros(18))
        ctrl = np.concatenate([rb.servo_targets(cycle[:n], ps, spec.timestep)] * gaits)
        state0 = np.tile(s0, (gaits * robots, 1))
        out[name] = (models, state0, ctrl)
    return x, out


def _variants(native, pool, models, state0, ctrl, buf_s, buf_d) -> dict:
    """The APIs, each a call of one batch."""
    datas = native.datas
    return {
        "rollout(persistent_pool=False) (today)": lambda: mj_rollout.rollout(
            models, datas, state0, ctrl, persistent_pool=False),
        "rollout(persistent_pool=True)": lambda: mj_rollout.rollout(
            models, datas, state0, ctrl, persistent_pool=True),
        "Rollout object": lambda: pool.rollout(models, datas, state0, ctrl),
        "Rollout object, output buffers": lambda: pool.rollout(
            models, datas, state0, ctrl, state=buf_s, sensordata=buf_d),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--reps", type=int, default=7, help="timed repetitions of each variant")
    a = ap.parse_args(argv)
    spec, gait = BipedSpec(), GaitConfig()
    native, loads = _workloads(spec, gait)
    threads = default_threads()
    pool = mj_rollout.Rollout(nthread=threads)
    rows = []
    try:
        for name, (models, state0, ctrl) in loads.items():
            r = state0.shape[0]
            nstate = state0.shape[1]
            buf_s = np.empty((r, ctrl.shape[1], nstate))
            buf_d = np.empty((r, ctrl.shape[1], native.model.nsensordata))
            variants = _variants(native, pool, models, state0, ctrl, buf_s, buf_d)
            ref = variants["rollout(persistent_pool=False) (today)"]()[0].copy()
            times = {k: [] for k in variants}
            for _ in range(a.reps):
                for k, fn in variants.items():
                    t0 = time.perf_counter()
                    out = fn()
                    times[k].append(time.perf_counter() - t0)
                    same = np.array_equal(out[0], ref, equal_nan=True)
                    times[k + " same"] = times.get(k + " same", True) and same
            base = statistics.median(times["rollout(persistent_pool=False) (today)"])
            for k in variants:
                t = statistics.median(times[k])
                rows.append([name, k, f"{r / t:,.0f}", f"{base / t:.2f}",
                             "yes" if times[k + " same"] else "NO"])
    finally:
        pool.close()
        mj_rollout.shutdown_persistent_pool()
    print(f"{threads} rollout threads, {a.reps} interleaved repetitions, median of each")
    print("\n".join(markdown_table(["workload", "API", "rollouts/s", "x today",
                                    "bit for bit"], rows, "llrrl")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
