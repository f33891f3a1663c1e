"""Which stage of one MJX step is not repeatable on this device?

    python experiments/diagnostics/determinism_probe.py --population 32768 --repeat 3 \
        --out runs/probe

Builds P initial states of perturbed gaits (both feet on the floor: contacts, joint limits and
the servo torques all active), applies one jitted, vmapped ``mjx.step`` (at --precision) to the
same inputs --repeat times in this process and lists every field of the resulting ``mjx.Data``
that differs between calls, with its largest absolute difference and how many gaits differ.
Read them along MuJoCo's pipeline (positions and subtree centres of mass -> mass matrix ``qM`` /
bias forces -> contacts and constraint rows ``efc_*`` -> solver ``qacc``, ``efc_force`` ->
integration): the earliest stage with a differing field is the one that is not deterministic
(everything computed from it differs too). Run it with and without
XLA_FLAGS=--xla_gpu_deterministic_ops=true.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def probe(population: int = 4096, repeat: int = 3, sigma: float = 0.02, seed: int = 0,
          precision: str = "highest") -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx

    from edagait_jax.biped.gait import GaitConfig, nominal_decision
    from edagait_jax.biped.model import load_model
    from edagait_jax.biped.spec import BipedSpec
    from edagait_jax.sim import precision as P
    from edagait_jax.sim.controls import make_controls_fn

    spec, gait = BipedSpec(), GaitConfig(num_steps=1)
    controls = make_controls_fn(spec, gait)
    rng = np.random.default_rng(seed)
    x = jnp.asarray((nominal_decision(spec, gait)
                     + rng.normal(0.0, sigma, (population, 18))).astype(np.float32))
    with P.x64_scope(precision):
        m = mjx.put_model(load_model(spec))
        d0 = mjx.make_data(m)

        def step(decision):
            with P.matmul_scope(precision):
                ctrl, qpos, qvel = controls(decision)
                d = d0.replace(qpos=qpos.astype(d0.qpos.dtype), qvel=qvel.astype(d0.qvel.dtype),
                               ctrl=ctrl[0].astype(d0.ctrl.dtype))
                return mjx.step(m, d)

        f = jax.jit(jax.vmap(step))
        t0 = time.perf_counter()
        outs = [jax.device_get(f(x))]
        compile_s = time.perf_counter() - t0
        for _ in range(repeat - 1):
            outs.append(jax.device_get(f(x)))
    leaves = [jax.tree_util.tree_flatten_with_path(o)[0] for o in outs]
    diffs = []
    for i, (path, a) in enumerate(leaves[0]):
        a = np.asarray(a)
        if not np.issubdtype(a.dtype, np.number) or a.size == 0:
            continue
        worst, rows = 0.0, 0
        for other in leaves[1:]:
            b = np.asarray(other[i][1])
            if np.array_equal(a, b, equal_nan=True):
                continue
            d = np.abs(a.astype(np.float64) - b.astype(np.float64))
            worst = max(worst, float(np.nanmax(d)))
            rows = max(rows, int(np.sum(np.any(d.reshape(d.shape[0], -1) > 0, axis=1))))
        if worst > 0 or rows:
            diffs.append(dict(field=jax.tree_util.keystr(path), max_abs_diff=worst,
                              gaits_differing=rows))
    return dict(population=population, repeat=repeat, precision=precision,
                compile_s=compile_s, num_fields=len(leaves[0]), differing=diffs,
                bit_identical=not diffs, device=str(jax.devices()[0].device_kind),
                xla_flags=os.environ.get("XLA_FLAGS", ""))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Makes the stage-by-stage finding of docs/reliability.md section 4 (What makes "
               "MJX non-deterministic on a GPU); experiments/gpu/gpu_trust.sh runs it.")
    ap.add_argument("--population", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--precision", default="highest", choices=("highest", "default", "float64"))
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    res = probe(args.population, args.repeat, precision=args.precision)
    print(json.dumps(res, indent=2), flush=True)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        tag = "deterministic" if "xla_gpu_deterministic_ops=true" in res["xla_flags"] else "default"
        (Path(args.out) / f"probe_{tag}.json").write_text(json.dumps(res, indent=2) + "\n")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
