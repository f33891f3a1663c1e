"""The measured quantities the objective's tolerances are argued from (docs/objective.md).

    python experiments/diagnostics/tolerance_basis.py    # the nominal gait, 10 steps, native MuJoCo

Simulates the nominal gait for 10 steps, sampling every control step, and prints:
servo tracking error |q - q_target| (median, 90th, 99th percentile, max; per joint), contact
penetration of the heel/toe spheres while they touch, the hip height and torso pitch extremes,
when the swing foot still or already touches the floor within the swing phase, and the step
length at toe-off and heel strike.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.objective.zmp import support_schedule
from edagait_jax.problem import BipedProblem
from edagait_jax.sim.controls import make_controls_fn


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Makes the measurements of docs/objective.md (Tolerances, and the measurements "
               "they are argued from).").parse_args(argv)
    prob = BipedProblem(backend="mujoco", gait=GaitConfig(num_steps=10, samples_per_step=0))
    x = np.asarray([prob.nominal()], np.float32)
    traj = jax.device_get(prob.native_trajectories(x))
    ctrl, _, _ = jax.vmap(make_controls_fn(prob.spec, prob.gait))(jnp.asarray(x))
    err = np.abs(np.asarray(traj.qpos[0, :, 3:]) - np.asarray(ctrl[0]))
    q = np.percentile(err, [50, 90, 99, 100])
    print(f"servo tracking error (rad): median {q[0]:.4f}, p90 {q[1]:.4f}, p99 {q[2]:.4f}, "
          f"max {q[3]:.4f}; p90 per joint (hip, knee, ankle; left, right) "
          f"{[round(float(v), 4) for v in np.percentile(err, 90, axis=0)]}")
    r = prob.spec.contact_radius
    feet = np.asarray(traj.foot_points[0])
    found = np.asarray(traj.contact_found[0]) > 0
    pen = 1e3 * np.maximum(0.0, r - feet[..., 1])[found]
    print(f"contact penetration while touching (mm): median {np.median(pen):.2f}, "
          f"p99 {np.percentile(pen, 99):.2f}, max {pen.max():.2f}")
    h, pitch = np.asarray(traj.torso_height[0]), np.asarray(traj.torso_pitch[0])
    print(f"hip height: min {h.min() / h[0]:.3f} of its start; |torso pitch| max "
          f"{np.degrees(np.abs(pitch).max()):.1f} deg")
    g = prob.gait
    t = np.asarray(traj.time[0])
    sched = support_schedule(g, t)
    swing_left = sched.stance_right  # the left leg swings while the right one stands
    touch = np.where(swing_left, found[:, :2].any(1), found[:, 2:].any(1))
    tau = t - sched.step_index * g.step_time
    swing = g.t_a + g.t_b
    late = tau[sched.single & touch & (tau < swing / 2)]
    early = tau[sched.single & touch & (tau >= swing / 2)]
    print(f"swing foot on the floor after toe-off until {late.max() if late.size else 0:.3f} s "
          f"({100 * (late.max() if late.size else 0) / swing:.1f} % of the swing), and from "
          f"{swing - (early.min() if early.size else swing):.3f} s before heel strike "
          f"({100 * (swing - (early.min() if early.size else swing)) / swing:.1f} %)")
    ankle_x = feet[:, [0, 2], 0]  # heel sphere x of each foot
    at = lambda tt: np.abs(ankle_x[np.argmin(np.abs(t - tt))][0] - ankle_x[np.argmin(
        np.abs(t - tt))][1])
    print(f"feet apart at toe-off {at(2 * g.step_time):.4f} m, at heel strike "
          f"{at(2 * g.step_time + swing):.4f} m (nominal step {g.step_length} m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
