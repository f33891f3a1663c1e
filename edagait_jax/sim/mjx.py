"""MJX backend: a ``lax.scan`` rollout of one gait, vmapped over the population.

The scan is nested: the outer scan runs over the S sample poses and records one
:class:`~edagait_jax.sim.trajectory.Samples` row each; the inner scan advances the physics the
``stride`` control steps between two samples, keeping only the first step's record in its carry
(so ``mjx.step`` is traced once, which halves compile time against a separate first step).
Memory grows with S, not with the number of physics steps, which keeps large populations cheap.

Precision (:mod:`edagait_jax.sim.precision`): the rollout is traced under the matmul precision
of its ``precision`` option (``"highest"`` by default); ``"float64"`` puts the model and data in
double precision and must be called under ``jax.enable_x64(True)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from edagait_jax.biped.gait import GaitConfig, make_initial_state, make_target_fn
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim import precision as P
from edagait_jax.sim.trajectory import Samples


def control_times(spec: BipedSpec, gait: GaitConfig) -> np.ndarray:
    """Start times of every control step of a rollout ``[N]`` (N = steps * steps per step)."""
    n = gait.control_steps_per_step(spec.timestep) * gait.num_steps
    return np.arange(n) * spec.timestep


def make_controls_fn(spec: BipedSpec, gait: GaitConfig):
    """``controls(decision [D]) -> [N, 6]`` servo targets at every control step (clipped to the
    actuators' ctrlrange, i.e. the GC2 joint limits), and the consistent initial state."""
    t = jnp.asarray(control_times(spec, gait))
    targets = make_target_fn(gait)
    init = make_initial_state(spec, gait)
    lo = np.array([r[0] for r in spec.joint_ranges] * 2)
    hi = np.array([r[1] for r in spec.joint_ranges] * 2)

    def controls(decision):
        # The spline's two small matmuls at full float32 on every device (no TF32): the servo
        # targets of a decision vector must not depend on where they are computed.
        with jax.default_matmul_precision("highest"):
            q, _ = targets(decision, t)
            qpos, qvel = init(decision)
            return jnp.clip(q, lo, hi), qpos, qvel

    return controls


def make_mjx_rollout(spec: BipedSpec, gait: GaitConfig, precision: str = "highest"):
    """Return ``rollout(decision [D]) -> Samples`` (jit/vmap-able) simulated by MJX.

    Args:
      spec, gait: the robot and the gait timing.
      precision: one of :data:`~edagait_jax.sim.precision.PRECISIONS`. The rollout's ops are
        traced under its matmul precision; with ``"float64"`` the model and data are float64 and
        the rollout must be traced and called under ``jax.enable_x64(True)``.
    """
    P.check_precision(precision)
    mjm = load_model(spec)
    device = jax.local_devices()[0]  # this process's device (multi-host: not jax.devices()[0])
    with P.x64_scope(precision):  # float64: model and data arrays in double precision
        m = mjx.put_model(mjm, device=device)
        d0 = mjx.make_data(m, device=device)
    dt = spec.timestep
    stride = gait.sample_stride(dt)
    controls = make_controls_fn(spec, gait)
    n_total = len(control_times(spec, gait))
    n_samples = n_total // stride

    def step(d, ctrl):
        return mjx.step(m, d.replace(ctrl=ctrl))

    def rollout(decision) -> Samples:
        P.require_x64(precision)
        with P.matmul_scope(precision):  # scoped to the ops traced here
            return _rollout(decision)

    def _rollout(decision) -> Samples:
        ctrl, qpos, qvel = controls(decision)
        ctrl = ctrl.astype(d0.ctrl.dtype)
        d = d0.replace(qpos=qpos.astype(d0.qpos.dtype), qvel=qvel.astype(d0.qvel.dtype))

        def interval(d, ctrl_k):
            # One scan over the stride's control steps; the first step's state, realized
            # acceleration and sensors are kept in the carry (mjx.step is traced only once).
            def body(carry, inp):
                d, rec = carry
                i, c = inp
                d1 = step(d, c)
                new = (d.time, d.qpos, d.qvel, (d1.qvel - d.qvel) / dt, d1.sensordata)
                rec = jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), new, rec)
                return (d1, rec), None

            blank = (d.time, d.qpos, d.qvel, d.qvel, d.sensordata)
            (d2, rec), _ = jax.lax.scan(body, (d, blank), (jnp.arange(stride), ctrl_k))
            return d2, rec

        _, (time, qp, qv, qa, sd) = jax.lax.scan(
            interval, d, ctrl.reshape(n_samples, stride, ctrl.shape[-1]))
        finite = jnp.all(jnp.isfinite(qp)) & jnp.all(jnp.isfinite(qv)) & jnp.all(jnp.isfinite(qa))
        return Samples(time=time, qpos=qp, qvel=qv, qacc=qa, sensordata=sd, unstable=~finite)

    return rollout
