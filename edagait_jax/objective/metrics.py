"""Per-gait metrics from a simulated trajectory: ZMP (eqs. 9-10), constraints (eqs. 4-11), eq. 12.

:func:`make_metrics_fn` builds one pure JAX function of ``(decision [D], traj: Trajectory)``, the
same for every simulator backend (a backend only produces
:class:`~edagait_jax.sim.trajectory.Samples`; :mod:`edagait_jax.sim.trajectory` turns them into a
:class:`~edagait_jax.sim.trajectory.Trajectory`). vmap it for a population.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig, decision_bounds
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.objective import constraints as C
from edagait_jax.objective.cost import (
    UNSTABLE_VIOLATION,
    ObjectiveConfig,
    joint_torque,
    zmp_deviation,
)
from edagait_jax.objective.zmp import (
    GRAVITY,
    contact_support,
    link_mass_inertia,
    support_schedule,
    zmp_series,
)
from edagait_jax.sim.controls import clip_decision, sample_times
from edagait_jax.sim.falls import fallen
from edagait_jax.sim.trajectory import Trajectory

# The violation measures that add up to ``violation`` (each >= 0; 0 = satisfied).
CONSTRAINT_NAMES = ("gc1", "gc2", "vc", "zc", "scuff", "fall", "progress", "unstable")
METRIC_NAMES = (
    "cost_raw", "zmp_dev", "torque", "violation", "gc1", "gc2", "vc", "zc", "scuff", "fall",
    "progress",
    "steps_walked", "distance", "fc1", "fc2", "zmp_cop_gap", "unstable",
)


def make_fallen_fn(objective: ObjectiveConfig):
    """``down(torso_height [S], torso_pitch [S], h0 []) -> bool [S]``: the fall test of each
    sample (the hip axis below ``fall_height_ratio`` of its start height ``h0``, the torso
    pitched beyond ``fall_pitch``, or a non-finite state: :func:`edagait_jax.sim.falls.fallen`,
    the long replay's test too), shared by the metrics and the segmented evaluation
    (:mod:`edagait_jax.sim.segmented`)."""
    ratio, pitch = objective.fall_height_ratio, objective.fall_pitch
    return lambda torso_height, torso_pitch, h0: fallen(torso_height, torso_pitch, h0, ratio,
                                                        pitch, jnp)


def _pushed_or_recovering(time, push_force, recovery: float):
    """``[S]`` True on the samples a push acts on and ``recovery`` seconds after its last one
    (``ObjectiveConfig.zc_push_recovery``)."""
    on = push_force != 0
    last = jnp.max(jnp.where(on, time, -jnp.inf))
    first = jnp.min(jnp.where(on, time, jnp.inf))
    return (time >= first) & (time <= last + recovery)


def make_metrics_fn(spec: BipedSpec, gait: GaitConfig, objective: ObjectiveConfig):
    """``metrics(decision [D], traj: Trajectory) -> dict[str, scalar]`` for one gait.

    The keys are :data:`METRIC_NAMES` but ``cost_raw`` (eq. 12 needs the normalization, applied
    by :func:`~edagait_jax.objective.cost.combine`): the means of ``f_i`` and ``g_i`` of eq. 12
    (``zmp_dev``, ``torque``), the weighted ``violation`` and its parts
    (:data:`CONSTRAINT_NAMES`), and the reported measures. Every value is finite float32
    (a non-finite one becomes 1e3). ``decision`` is the unclipped decision (GC2 measures how far
    it leaves the joint limits; the simulator was driven with it clipped).
    """
    masses, inertias = (jnp.asarray(a, jnp.float32) for a in link_mass_inertia(spec))
    times = sample_times(spec, gait)
    sched = support_schedule(gait, times)
    single = jnp.asarray(sched.single)
    stance_right = jnp.asarray(sched.stance_right)
    step_index = jnp.asarray(sched.step_index)
    lower, upper = (jnp.asarray(b, jnp.float32) for b in decision_bounds(spec))
    gc1_fn = C.make_key_pose_gc1(spec, gait, objective.min_step_ratio, objective.gc1_floor_slack)
    # Mid-swing samples (scheduled single support, away from toe-off and touch-down by
    # scuff_guard of the swing phase) and which leg swings (the left one in even steps).
    swing_time = gait.t_a + gait.t_b
    tau = times - sched.step_index * gait.step_time
    guard = objective.scuff_guard * swing_time
    mid_swing = jnp.asarray(sched.single & (tau >= guard - 1e-9)
                            & (tau <= swing_time - guard + 1e-9))
    swing_left = stance_right
    nominal_distance = gait.num_steps * gait.step_length
    r = spec.contact_radius
    weight = float(np.sum(masses)) * GRAVITY
    n = times.shape[0]
    o = objective
    fall_test = make_fallen_fn(objective)

    def metrics(decision, traj: Trajectory):
        z = zmp_series(masses, inertias, r, traj, single, stance_right)
        cop, fz, lo, hi = z["cop"], z["fz"], z["lo"], z["hi"]
        zmp = jnp.clip(jnp.where(jnp.isfinite(z["zmp"]), z["zmp"], 1e3), -1e3, 1e3)
        desired = z["desired"]  # the middle of the planned stable region (section VI)
        f = zmp_deviation(zmp, desired)  # f_i of eq. 12
        g = joint_torque(traj.torque)  # g_i of eq. 12
        if o.zc_support == "contact":  # eq. 11 against the feet actually on the floor
            s_lo, s_hi, s_ok = jax.vmap(lambda p, c: contact_support(p, c, r))(
                traj.foot_points, traj.contact_found)
        else:  # the support the phase schedule plans
            s_lo, s_hi, s_ok = lo, hi, jnp.ones_like(single)
        if o.zc_push_recovery is not None and traj.push_force is not None:
            s_ok = s_ok & ~_pushed_or_recovering(traj.time, traj.push_force,
                                                 o.zc_push_recovery)
        zc = C.zc_violation(zmp, s_lo, s_hi, s_ok, o.zc_margin)
        scuff = C.scuff_share(traj.contact_found, swing_left, mid_swing)
        down = fall_test(traj.torso_height, traj.torso_pitch, traj.torso_height[0])
        first = jnp.where(jnp.any(down), jnp.argmax(down), n)
        fall = (n - first) / n  # share of the rollout spent fallen
        steps_walked = jnp.where(jnp.any(down), step_index[jnp.minimum(first, n - 1)],
                                 gait.num_steps)
        vc = C.vc_violation(traj.qvel[:, 3:], spec.max_joint_speed)
        gc1 = gc1_fn(clip_decision(decision, lower, upper))  # at the key poses simulated
        gc2 = C.gc2_violation(decision, lower, upper)
        distance = traj.qpos[-1, 0] - traj.qpos[0, 0]
        progress = jnp.maximum(0.0, o.min_progress_ratio * nominal_distance - distance) / (
            gait.step_length)
        violation = (o.w_gc1 * gc1 + o.w_gc2 * gc2 + o.w_vc * vc + o.w_zc * zc
                     + o.w_fall * fall + o.w_progress * progress + o.w_scuff * scuff
                     + UNSTABLE_VIOLATION * traj.unstable)
        violation = jnp.where(jnp.isfinite(violation), violation, UNSTABLE_VIOLATION)
        fc1 = jnp.mean(C.fc1_residual(masses, traj.com_acc, traj.contact_force, GRAVITY)) / weight
        ds = ~single
        fc2 = jnp.sum(jnp.where(ds, C.fc2_internal_force(traj.contact_force), 0.0)) / jnp.maximum(
            jnp.sum(ds), 1)
        loaded = fz > 0.2 * weight
        gap = jnp.sum(jnp.where(loaded, jnp.abs(zmp - cop), 0.0)) / jnp.maximum(jnp.sum(loaded), 1)
        out = dict(
            zmp_dev=jnp.mean(f), torque=jnp.mean(g), violation=violation, gc1=gc1, gc2=gc2,
            vc=vc, zc=zc, scuff=scuff, fall=fall, steps_walked=steps_walked.astype(jnp.float32),
            progress=progress, distance=distance, fc1=fc1, fc2=fc2, zmp_cop_gap=gap,
            unstable=traj.unstable.astype(jnp.float32),
        )
        return {k: jnp.where(jnp.isfinite(v), v, 1e3).astype(jnp.float32) for k, v in out.items()}

    return metrics
