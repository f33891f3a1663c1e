"""What a decision vector drives the simulator with, the same for every backend and the gait file.

A decision ``x [D]`` (the key-pose joint angles, :mod:`edagait_jax.biped.gait`) becomes

1. the decision clipped into the GC2 joint limits (:func:`clip_decision`; NaN -> 0);
2. servo targets: the periodic spline through the key poses at the control times, clipped into
   the actuators' range (:func:`actuator_limits`, the same joint limits in actuator order);
3. the consistent initial state ``(qpos, qvel)`` of the first key pose
   (:func:`~edagait_jax.biped.gait.make_initial_state`).

:func:`make_controls_fn` gives these for a whole rollout (both simulators: MJX traces it inside
its rollout, native MuJoCo runs it jitted before ``mujoco.rollout``); :func:`make_cycle_fn` gives
one two-step cycle of targets as float64 numpy, what ``best_gait.json`` holds and the long replay
plays. The spline's two small matmuls always run at full float32 precision (``"highest"``, no
TF32 on GPUs), whatever the simulator's precision: the gait a decision means must not depend on
the device.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import (
    GaitConfig,
    decision_bounds,
    make_initial_state,
    make_target_fn,
)
from edagait_jax.biped.spec import BipedSpec

SPLINE_PRECISION = "highest"  # jax.default_matmul_precision of the servo-target spline


def control_times(spec: BipedSpec, gait: GaitConfig) -> np.ndarray:
    """Start times of every control step of a rollout ``[N]`` (N = steps * steps per step)."""
    n = gait.control_steps_per_step(spec.timestep) * gait.num_steps
    return np.arange(n) * spec.timestep


def sample_times(spec: BipedSpec, gait: GaitConfig) -> np.ndarray:
    """Times of the S sample poses of a rollout ``[S]`` (every ``sample_stride`` control step)."""
    return control_times(spec, gait)[:: gait.sample_stride(spec.timestep)]


def actuator_limits(spec: BipedSpec) -> tuple[np.ndarray, np.ndarray]:
    """Joint limits in actuator order ``[6]`` (hip, knee, ankle of the left leg, then the right),
    float64: the servo targets' clipping range, equal to the actuators' ``ctrlrange``.

    The decision vector's bounds repeat the (hip, knee, ankle) limits for each key pose and role,
    so its first key pose (swing leg, stance leg) carries the six actuator limits.
    """
    lower, upper = decision_bounds(spec)
    return lower[:6], upper[:6]


def clip_decision(decision, lower, upper):
    """``decision [..., D]`` -> float32 inside ``[lower, upper]`` (GC2 limits), NaN -> 0."""
    return jnp.clip(jnp.nan_to_num(decision, nan=0.0), lower, upper).astype(jnp.float32)


def _make_drive_fn(spec: BipedSpec, gait: GaitConfig, t):
    """``drive(decision [D]) -> (targets [N, 6] unclipped, qpos [9], qvel [9])`` at times ``t``."""
    lower, upper = decision_bounds(spec)
    targets = make_target_fn(gait)
    init = make_initial_state(spec, gait)

    def drive(decision):
        d = clip_decision(decision, lower, upper)
        with jax.default_matmul_precision(SPLINE_PRECISION):
            q, _ = targets(d, t)
            qpos, qvel = init(d)
        return q, qpos, qvel

    return drive


def make_controls_fn(spec: BipedSpec, gait: GaitConfig):
    """``controls(decision [D]) -> (ctrl [N, 6], qpos [9], qvel [9])`` (JAX; jit/vmap-able).

    The servo targets at every control step (:func:`control_times`) of the decision clipped into
    the joint limits, themselves clipped into the actuators' range, and the initial state.
    """
    t = jnp.asarray(control_times(spec, gait))
    lo, hi = actuator_limits(spec)
    drive = _make_drive_fn(spec, gait, t)

    def controls(decision):
        q, qpos, qvel = drive(decision)
        return jnp.clip(q, lo, hi), qpos, qvel

    return controls


@functools.lru_cache(maxsize=8)
def make_cycle_fn(spec: BipedSpec, gait: GaitConfig):
    """``cycle(decision [D]) -> (targets [2 T / dt, 6], qpos [9], qvel [9])``, float64 numpy.

    What a gait file holds and the long replay plays: the targets of one two-step cycle (the gait
    repeats with it), clipped into the actuators' range in float64, and the initial state.

    Where it departs from :func:`make_controls_fn`, kept so that gait files stay the numbers
    they have been: its times are ``k * dt`` computed in float32 (at some k one float32 ulp from
    the rounded float64 times the simulators use), and the targets are clipped after the cast to
    float64 (a clipped target is the float64 limit, not its float32 rounding).

    Cached per (spec, gait): the gait-file writer and every long replay of a process share one
    compiled function, so what a file holds and what was replayed are the same numbers.
    """
    n = 2 * gait.control_steps_per_step(spec.timestep)
    t = jnp.arange(n) * spec.timestep
    lo, hi = actuator_limits(spec)
    drive = jax.jit(_make_drive_fn(spec, gait, t))

    def cycle(decision):
        q, qpos, qvel = jax.device_get(drive(jnp.asarray(decision, jnp.float32)))
        return (np.clip(np.asarray(q, np.float64), lo, hi), np.asarray(qpos, np.float64),
                np.asarray(qvel, np.float64))

    return cycle
