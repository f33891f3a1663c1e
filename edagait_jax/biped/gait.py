"""Key-pose gait parameterization: C2 periodic cubic splines through the transition poses.

One step cycle is ``[0, T]`` with ``T = Ta + Tb + Tc``: swing phase ``[0, Ta + Tb)`` (toe-off at 0,
highest swing foot at ``Ta``, heel strike at ``Ta + Tb``), then double support until ``T``.
The key poses are at ``0, Ta, Ta + Tb`` and ``T`` (N_kp = 4); the pose at ``T`` is the pose at 0
with the legs' roles swapped (the swing leg becomes the stance leg), which is what makes the gait
repeat step after step. So the free key poses are the three at ``0, Ta, Ta + Tb``.

Decision vector ``x [D]`` with ``D = 18``: for key pose k in (0, 1, 2) (times 0, Ta, Ta + Tb),
role r in (swing, stance), joint j in (hip, knee, ankle): ``x[6 k + 3 r + j]`` in radians
(see :data:`DECISION_NAMES`). The left leg swings in even steps (0, 2, ...), the right leg in odd.

Each leg's joint targets over the two-step period ``[0, 2T)`` pass through six knots,
``t = 0, Ta, Ta+Tb, T, T+Ta, T+Ta+Tb`` with values (swing role at 0, Ta, Ta+Tb, then stance role
at 0, Ta, Ta+Tb), joined by a C2 periodic cubic spline of period 2T; the right leg follows the
same curve shifted by T. :func:`periodic_cubic_spline` is the JAX spline (checked against
``scipy.interpolate.CubicSpline(..., bc_type='periodic')``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.kinematics import leg_ik, make_forward_kinematics
from edagait_jax.biped.spec import BipedSpec

KEY_POSES = ("toe_off", "apex", "heel_strike")  # at 0, Ta, Ta+Tb
ROLES = ("swing", "stance")
LEG_JOINTS = ("hip", "knee", "ankle")
DECISION_NAMES = tuple(f"{k}.{r}.{j}" for k in KEY_POSES for r in ROLES for j in LEG_JOINTS)
"""The D = 18 names of the decision vector, in its order: ``x[6 k + 3 r + j]`` is
``f"{KEY_POSES[k]}.{ROLES[r]}.{LEG_JOINTS[j]}"`` (``toe_off.swing.hip``, ...,
``heel_strike.stance.ankle``), in radians."""
NUM_DIMS = len(DECISION_NAMES)  # 18


@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Timing and nominal geometry of the gait (seconds, metres).

    The paper gives none of these numbers; the defaults are a slow, short-stepped walk suited to
    a 20 cm leg: 0.5 s per step (80 % single support), 5 cm steps (0.1 m/s), hip at 18.5 cm.
    """

    t_a: float = 0.20  # Ta: toe-off -> swing apex
    t_b: float = 0.20  # Tb: apex -> heel strike
    t_c: float = 0.10  # Tc: double support
    step_length: float = 0.05  # distance between the feet at heel strike
    hip_height: float = 0.185  # nominal hip axis height
    clearance: float = 0.02  # nominal swing-foot sole height at Ta
    max_clearance: float = 0.03  # D_h of GC1: the swing foot stays below this
    num_steps: int = 4  # steps simulated per evaluation
    samples_per_step: int = 10  # s_n of eq. 12; ``0`` means every control step

    def __post_init__(self):
        for name in ("t_a", "t_b", "t_c", "step_length", "hip_height", "clearance",
                     "max_clearance"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"GaitConfig.{name} must be a finite number > 0, got {v!r}")
        if self.clearance > self.max_clearance:
            raise ValueError(
                f"GaitConfig.clearance ({self.clearance}) must not exceed max_clearance "
                f"({self.max_clearance})"
            )
        if not (isinstance(self.num_steps, int) and self.num_steps >= 1):
            raise ValueError(f"GaitConfig.num_steps must be an int >= 1, got {self.num_steps!r}")
        if not (isinstance(self.samples_per_step, int) and self.samples_per_step >= 0):
            raise ValueError(
                f"GaitConfig.samples_per_step must be an int >= 0, got {self.samples_per_step!r}"
            )

    @property
    def step_time(self) -> float:
        return self.t_a + self.t_b + self.t_c

    @property
    def knot_times(self) -> np.ndarray:
        """The six knots of a leg's two-step period."""
        t = self.step_time
        one = [0.0, self.t_a, self.t_a + self.t_b]
        return np.array(one + [t + x for x in one])

    def control_steps_per_step(self, dt: float) -> int:
        n = self.step_time / dt
        if abs(n - round(n)) > 1e-6:
            raise ValueError(
                f"step time {self.step_time} s is not a whole number of timesteps of {dt} s"
            )
        return int(round(n))

    def sample_stride(self, dt: float) -> int:
        """Control steps between two sample poses."""
        n = self.control_steps_per_step(dt)
        if self.samples_per_step == 0:
            return 1
        if n % self.samples_per_step:
            raise ValueError(
                f"samples_per_step={self.samples_per_step} must divide the {n} control steps of "
                "one step (or be 0 for every control step)"
            )
        return n // self.samples_per_step

    def replace(self, **changes) -> GaitConfig:
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------------------------
# The spline.


class PeriodicSpline(NamedTuple):
    """Piecewise cubic ``y = a + b u + c u^2 + d u^3`` on ``[t_k, t_{k+1})``, ``u = t - t_k``."""

    knots: jax.Array  # [n] increasing, within one period
    period: float
    a: jax.Array  # [n, ...]
    b: jax.Array  # [n, ...]
    c: jax.Array  # [n, ...]
    d: jax.Array  # [n, ...]


def periodic_cubic_spline(knots, values, period) -> PeriodicSpline:
    """C2 periodic interpolating cubic spline (jit/vmap-able in ``values``).

    Solves the cyclic system ``h_{k-1} M_{k-1} + 2 (h_{k-1} + h_k) M_k + h_k M_{k+1}
    = 6 (s_k - s_{k-1})`` for the second derivatives ``M`` (indices mod n, ``s_k`` the slope of
    interval k), the same conditions as ``CubicSpline(bc_type='periodic')``.

    Args:
      knots: ``[n]`` increasing knot times (static, numpy), ``knots[-1] - knots[0] < period``.
      values: ``[n, ...]`` values at the knots (the value at ``knots[0] + period`` repeats
        ``values[0]``).
      period: the period.
    """
    t = np.asarray(knots, dtype=np.float64)
    n = t.shape[0]
    h = np.diff(np.append(t, t[0] + period))  # [n]
    if np.any(h <= 0):
        raise ValueError("knots must increase strictly within one period")
    A = np.zeros((n, n))
    for k in range(n):
        A[k, (k - 1) % n] += h[k - 1]
        A[k, k] += 2 * (h[k - 1] + h[k])
        A[k, (k + 1) % n] += h[k]
    a_inv = jnp.asarray(np.linalg.inv(A), dtype=jnp.result_type(float))
    hj = jnp.asarray(h, dtype=a_inv.dtype).reshape((n,) + (1,) * (jnp.ndim(values) - 1))
    y = jnp.asarray(values)
    y_next = jnp.roll(y, -1, axis=0)
    slope = (y_next - y) / hj
    rhs = 6.0 * (slope - jnp.roll(slope, 1, axis=0))
    m = jnp.tensordot(a_inv, rhs, axes=1)
    m_next = jnp.roll(m, -1, axis=0)
    b = slope - hj * (2 * m + m_next) / 6.0
    return PeriodicSpline(knots=jnp.asarray(t, a_inv.dtype), period=float(period), a=y, b=b,
                          c=m / 2.0, d=(m_next - m) / (6.0 * hj))


def spline_eval(s: PeriodicSpline, t, derivative: int = 0):
    """Evaluate the spline (or its 1st / 2nd derivative) at times ``t`` (any shape)."""
    t = jnp.asarray(t)
    tt = jnp.mod(t - s.knots[0], s.period) + s.knots[0]
    k = jnp.clip(jnp.searchsorted(s.knots, tt, side="right") - 1, 0, s.knots.shape[0] - 1)
    u = tt - s.knots[k]
    u = u.reshape(u.shape + (1,) * (s.a.ndim - 1))
    a, b, c, d = s.a[k], s.b[k], s.c[k], s.d[k]
    if derivative == 0:
        return a + u * (b + u * (c + u * d))
    if derivative == 1:
        return b + u * (2 * c + 3 * d * u)
    if derivative == 2:
        return 2 * c + 6 * d * u
    raise ValueError("derivative must be 0, 1 or 2")


# --------------------------------------------------------------------------------------------
# Decision vector <-> joint targets.


def decision_bounds(spec: BipedSpec) -> tuple[np.ndarray, np.ndarray]:
    """GC2 joint limits as per-dimension (lower, upper) of the decision vector ``[D]``."""
    lo = np.array([r[0] for r in spec.joint_ranges] * 6)
    hi = np.array([r[1] for r in spec.joint_ranges] * 6)
    return lo, hi


def leg_knot_values(decision):
    """``decision [D]`` -> ``[6 knots, 3 joints]`` of the leg that swings first (left)."""
    x = decision.reshape(3, 2, 3)  # key pose, role, joint
    return jnp.concatenate([x[:, 0, :], x[:, 1, :]], axis=0)


def make_target_fn(gait: GaitConfig):
    """Return ``targets(decision [D], t [N]) -> ([N, 6] angles, [N, 6] rates)``.

    Columns in actuator order (hip_l, knee_l, ankle_l, hip_r, knee_r, ankle_r).
    """
    knots, period, half = gait.knot_times, 2 * gait.step_time, gait.step_time

    def targets(decision, t):
        spline = periodic_cubic_spline(knots, leg_knot_values(decision), period)
        q = jnp.concatenate([spline_eval(spline, t), spline_eval(spline, t + half)], axis=-1)
        qd = jnp.concatenate([spline_eval(spline, t, 1), spline_eval(spline, t + half, 1)], axis=-1)
        return q, qd

    return targets


def make_initial_state(spec: BipedSpec, gait: GaitConfig):
    """Return ``init(decision [D]) -> (qpos [9], qvel [9])``: the first key pose, feet down.

    The stance (right) foot is flat on the floor with its ankle at x = 0; the torso pitch
    follows from that (``pitch = hip_r - knee_r + ankle_r``); the root height puts the lowest
    contact sphere ``spec.initial_penetration`` (10 um) into the floor, so that every contact
    of the first pose starts active in every backend. Joint rates are the splines' at t = 0
    and the root velocity is the one that keeps the stance foot still (a consistent start, not
    a robot thrown forward).
    """
    fk = make_forward_kinematics(spec)
    targets = make_target_fn(gait)
    r = spec.contact_radius

    def init(decision):
        q_j, qd_j = targets(decision, jnp.zeros((1,)))
        q_j, qd_j = q_j[0], qd_j[0]
        pitch = q_j[3] - q_j[4] + q_j[5]
        q0 = jnp.concatenate([jnp.zeros(2), pitch[None], q_j])
        kin = fk(q0)
        ankle_r_x = kin.foot_points[2, 0] + spec.heel_length - r  # flat foot: heel + offset
        lowest = jnp.min(kin.foot_points[:, 1])
        qpos = q0.at[0].set(-ankle_r_x).at[1].set(r - lowest - spec.initial_penetration)
        pitch_rate = qd_j[3] - qd_j[4] + qd_j[5]
        v_rel = jnp.concatenate([jnp.zeros(2), pitch_rate[None], qd_j])
        _, heel_vel = jax.jvp(lambda q: fk(q).foot_points[2], (qpos,), (v_rel,))
        qvel = v_rel.at[0].set(-heel_vel[0]).at[1].set(-heel_vel[1])
        return qpos, qvel

    return init


def nominal_decision(spec: BipedSpec = BipedSpec(), gait: GaitConfig = GaitConfig()) -> np.ndarray:
    """The nominal gait ``[D]`` by inverse kinematics of a simple hip and swing-foot path.

    Torso upright, both soles parallel to the floor, the hip at constant height
    ``gait.hip_height`` moving at constant speed ``step_length / T`` from midway between the
    feet at toe-off to midway at the end of double support; the stance ankle at x = 0; the swing
    ankle from ``-step_length`` to ``+step_length``, at height ``clearance`` at ``Ta`` (halfway in
    time, so halfway in x).
    """
    s, h, l0 = gait.step_length, gait.hip_height, spec.ankle_height
    t = gait.step_time
    times = (0.0, gait.t_a, gait.t_a + gait.t_b)
    swing_x = (-s, -s + 2 * s * gait.t_a / (gait.t_a + gait.t_b), s)
    swing_z = (l0, l0 + gait.clearance, l0)
    x = []
    for tk, sx, sz in zip(times, swing_x, swing_z, strict=True):
        hip = (-s / 2 + s * tk / t, h)
        x += leg_ik(spec, hip, (sx, sz))
        x += leg_ik(spec, hip, (0.0, l0))
    return np.asarray(x)
