"""Zero moment point (eqs. 9-10), centre of pressure, and the stable region of each sample.

Planar model: only the x coordinate of eq. 9 is non-trivial (eq. 10, the y coordinate, is zero
by symmetry of the sagittal model). With link masses ``m_i``, centres of mass ``(x_i, z_i)``,
their accelerations, and link rotations ``theta_i`` about +y with inertia ``I_i``::

    x_zmp = sum_i [ m_i (zdd_i + g) x_i - m_i xdd_i z_i - I_i thetadd_i ] / sum_i m_i (zdd_i + g)

(the moment balance about the y axis through the point (x_zmp, 0): the gravity-inertia wrench
has no horizontal moment there). In simulation this point equals the centre of pressure of the
floor's normal forces whenever the feet are the only contacts, which the tests check. An
external horizontal force ``F`` on the torso's centre of mass (a push) at height ``z_t`` adds
``F z_t`` to the numerator: the floor then need not supply that part of ``sum m_i xdd_i``, and
without the term the ZMP of a pushed robot misses its centre of pressure by
``F z_t / sum m_i (zdd_i + g)`` (about 4 cm for 4 N on the 2 kg model).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import link_geometry
from edagait_jax.biped.spec import LINK_NAMES, BipedSpec

GRAVITY = 9.81


def link_mass_inertia(spec: BipedSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(masses [7], inertias about y [7])`` in LINK_NAMES order."""
    geo = link_geometry(spec)
    kinds = [n.split("_")[0] for n in LINK_NAMES]
    return (np.array([geo[k]["mass"] for k in kinds]), np.array([geo[k]["iyy"] for k in kinds]))


def zmp_x(masses, inertias, com, com_acc, theta_acc, gravity: float = GRAVITY, push=None):
    """Eq. 9 for one sample: ``com [7, 2]``, ``com_acc [7, 2]``, ``theta_acc [7]`` -> (x, den).

    Returns the ZMP x and the denominator ``sum m_i (zdd_i + g)`` (the total vertical ground
    reaction; near zero in flight, where the ZMP is undefined). ``push``: the world-x force on
    the torso's centre of mass (LINK_NAMES[0]) at this sample, if any (module docstring).
    """
    x, z = com[..., 0], com[..., 1]
    xdd, zdd = com_acc[..., 0], com_acc[..., 1]
    den = jnp.sum(masses * (zdd + gravity), axis=-1)
    num = jnp.sum(masses * (zdd + gravity) * x - masses * xdd * z - inertias * theta_acc, axis=-1)
    if push is not None:
        num = num + push * z[..., LINK_NAMES.index("torso")]
    safe = jnp.where(jnp.abs(den) > 1e-6, den, 1e-6)
    return num / safe, den


def centre_of_pressure(contact_force, contact_pos):
    """CoP x of the floor's normal forces: ``sum f_z x / sum f_z`` (``[..., 4, 3]`` inputs)."""
    fz = jnp.maximum(contact_force[..., 2], 0.0)
    total = jnp.sum(fz, axis=-1)
    x = jnp.sum(fz * contact_pos[..., 0], axis=-1) / jnp.where(total > 1e-9, total, 1.0)
    return x, total


class SupportSchedule(NamedTuple):
    """Which feet bear the robot at each sample, by the gait's phase schedule."""

    single: np.ndarray  # [S] bool: single support (swing phase)
    stance_right: np.ndarray  # [S] bool: the right leg is the stance leg of this step
    step_index: np.ndarray  # [S] int


def support_schedule(gait: GaitConfig, times: np.ndarray) -> SupportSchedule:
    """Phase of every sample time. The left leg swings in even steps.

    The swing phase is the open interval (0, Ta + Tb) of each step; double support is the
    closed interval [Ta + Tb, T], whose end T is the key pose at 0 of the next step, so the
    sample at each step's t = 0 (both feet down, toe-off about to start) counts as double support.
    """
    t = np.asarray(times, dtype=np.float64)
    step = np.floor(t / gait.step_time + 1e-9).astype(int)
    tau = t - step * gait.step_time
    single = (tau > 1e-9) & (tau < gait.t_a + gait.t_b - 1e-9)
    return SupportSchedule(single=single, stance_right=(step % 2 == 0), step_index=step)


def stable_region(foot_points, radius: float, single, stance_right):
    """``[lower, upper]`` x bounds of the support region (eq. 11) at one sample.

    ``foot_points [4, 2]`` are sphere centres (heel_l, toe_l, heel_r, toe_r); the sole extends
    one sphere radius beyond them. Single support: the stance foot; double support: the hull of
    both feet.
    """
    xs = foot_points[..., 0]
    left_lo, left_hi = jnp.minimum(xs[0], xs[1]), jnp.maximum(xs[0], xs[1])
    right_lo, right_hi = jnp.minimum(xs[2], xs[3]), jnp.maximum(xs[2], xs[3])
    st_lo = jnp.where(stance_right, right_lo, left_lo)
    st_hi = jnp.where(stance_right, right_hi, left_hi)
    lo = jnp.where(single, st_lo, jnp.minimum(left_lo, right_lo)) - radius
    hi = jnp.where(single, st_hi, jnp.maximum(left_hi, right_hi)) + radius
    return lo, hi


def contact_support(foot_points, contact_found, radius: float):
    """Support region (eq. 11) of the feet actually on the floor at one sample.

    ``foot_points [4, 2]`` sphere centres, ``contact_found [4]`` (1 where the sphere touches):
    ``(lower, upper, valid)``, the x hull of the touching spheres widened by their radius;
    ``valid`` is False when no sphere touches (the ZMP is undefined in flight).
    """
    xs = foot_points[..., 0]
    on = contact_found > 0
    lo = jnp.min(jnp.where(on, xs, jnp.inf)) - radius
    hi = jnp.max(jnp.where(on, xs, -jnp.inf)) + radius
    valid = jnp.any(on)
    return jnp.where(valid, lo, 0.0), jnp.where(valid, hi, 0.0), valid


def zmp_series(masses, inertias, radius: float, traj, single, stance_right) -> dict:
    """Per sample of one gait's trajectory ``[S]``: ZMP x (eq. 9) and its denominator, CoP x and
    the total normal force, the planned stable region (eq. 11) and the desired ZMP, its middle.

    ``traj``: a :class:`~edagait_jax.sim.trajectory.Trajectory` without the P axis; ``single``,
    ``stance_right [S]``: the phase schedule at its sample times (:func:`support_schedule`).
    The same numbers the metrics are computed from and Fig. 6 draws.
    """
    if getattr(traj, "push_force", None) is None:
        zmp, den = jax.vmap(lambda c, a, th: zmp_x(masses, inertias, c, a, th))(
            traj.com, traj.com_acc, traj.theta_acc)
    else:  # a pushed robot: the push's moment about the floor (module docstring)
        zmp, den = jax.vmap(lambda c, a, th, f: zmp_x(masses, inertias, c, a, th, push=f))(
            traj.com, traj.com_acc, traj.theta_acc, traj.push_force)
    cop, fz = centre_of_pressure(traj.contact_force, traj.contact_pos)
    lo, hi = jax.vmap(lambda p, s, sr: stable_region(p, radius, s, sr))(
        traj.foot_points, single, stance_right)
    return dict(zmp=zmp, den=den, cop=cop, fz=fz, lo=lo, hi=hi, desired=0.5 * (lo + hi))
