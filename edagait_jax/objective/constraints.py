"""Constraints of section III as non-negative violation measures (0 = satisfied).

* GC1 (eq. 4), link positions at the key poses, checked kinematically as the paper does (stance
  foot flat on the floor at the origin): the swing foot's lowest point is not below the floor at
  any key pose and not above D_h at the apex; every link centre of mass is above the floor and
  within ``L0 + L1 + L2`` of the stance ankle along x; and the swing ankle is at least
  ``min_step_ratio * step_length`` behind the stance ankle at toe-off and that far ahead of it at
  heel strike (the bounds ``A_p6``/``B_p6`` that make the key poses a step, not a stance: without
  them, standing still is the cheapest "gait").
* Progress: the simulated robot covers at least ``min_progress_ratio`` of its nominal distance.
* GC2 (eq. 5), joint limits of the decision vector (the simulator is given clipped targets).
* VC (eq. 8), joint speeds of the simulated motion at the sample poses.
* ZC (eq. 11), the ZMP of eq. 9 inside the stable region at the sample poses.
* Falls: torso (hip axis) height below a fraction of its standing height, or |pitch| too large.
* FC1 (eq. 6) and FC2 (eq. 7) are reported, not constrained: the simulator enforces Newton's law,
  so the FC1 residual measures the consistency of our own bookkeeping (tests check it is small),
  and FC2's internal force of the closed chain in double support is reported as
  ``min(|f_R,x|, |f_L,x|)`` when the two horizontal foot forces push against each other.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.kinematics import make_forward_kinematics
from edagait_jax.biped.spec import BipedSpec


def make_key_pose_gc1(spec: BipedSpec, gait: GaitConfig, min_step_ratio: float = 0.8,
                      floor_slack: float = 0.003):
    """GC1, eq. 4 (``A_p <= p <= B_p`` at the key poses): ``gc1(decision [D]) -> violation``.

    Metres, summed over the three key poses. ``floor_slack``: how far the swing foot's lowest
    point may lie below the floor at a key pose before it counts (see ObjectiveConfig).
    """
    fk = make_forward_kinematics(spec)
    min_step = min_step_ratio * gait.step_length
    r = spec.contact_radius
    reach = spec.leg_length

    def pose_violation(angles, apex, direction):
        # angles [6] = swing (hip, knee, ankle), stance (hip, knee, ankle); the swing leg is put
        # in the left slots, the stance leg in the right ones.
        pitch = angles[3] - angles[4] + angles[5]  # stance foot flat
        q = jnp.concatenate([jnp.zeros(2), pitch[None], angles])
        k = fk(q)
        base = jnp.min(k.foot_points[2:, 1]) - r  # stance sole
        ankle_x = k.foot_points[2, 0] + spec.heel_length - r
        swing_low = jnp.min(k.foot_points[:2, 1]) - r - base
        below = jnp.maximum(0.0, -swing_low - floor_slack)
        above = jnp.where(apex, jnp.maximum(0.0, swing_low - gait.max_clearance), 0.0)
        com_z = k.com[:, 1] - base
        com_x = k.com[:, 0] - ankle_x
        links = jnp.sum(jnp.maximum(0.0, -com_z))
        links += jnp.sum(jnp.maximum(0.0, jnp.abs(com_x) - reach))
        # Step geometry: direction -1 at toe-off (swing foot behind), +1 at heel strike.
        swing_ankle_x = k.foot_points[0, 0] + spec.heel_length - r
        ahead = direction * (swing_ankle_x - ankle_x)
        step = jnp.where(direction != 0, jnp.maximum(0.0, min_step - ahead), 0.0)
        return below + above + links + step

    apex = jnp.array([False, True, False])
    direction = jnp.array([-1.0, 0.0, 1.0])

    def gc1(decision):
        poses = decision.reshape(3, 6)
        return jnp.sum(jax.vmap(pose_violation)(poses, apex, direction))

    return gc1


def gc2_violation(decision, lower, upper):
    """GC2, eq. 5 (``A_q <= q <= B_q``): summed excess of the decision over the joint limits
    (rad)."""
    excess = jnp.maximum(0.0, decision - upper) + jnp.maximum(0.0, lower - decision)
    return jnp.sum(jnp.where(jnp.isfinite(excess), excess, 1e6))


def vc_violation(qvel_joints, max_speed: float):
    """VC, eq. 8 (``A_qv <= qdot <= B_qv``, symmetric bounds): largest joint speed beyond the
    limit over the samples (rad/s)."""
    return jnp.maximum(0.0, jnp.max(jnp.abs(qvel_joints)) - max_speed)


def fc1_residual(masses, com_acc, contact_force, gravity: float):
    """Eq. 6 per sample: ``|sum m_i a_i - (f_R + f_L + sum m_i g)|`` in newtons (planar x, z).

    ``com_acc [S, 7, 2]``, ``contact_force [S, 4, 3]`` -> ``[S]``.
    """
    ma = jnp.sum(masses[None, :, None] * com_acc, axis=1)  # [S, 2]
    f = jnp.sum(contact_force[..., [0, 2]], axis=1)  # [S, 2]
    weight = jnp.array([0.0, -gravity]) * np.sum(masses)
    return jnp.linalg.norm(ma - f - weight, axis=-1)


def fc2_internal_force(contact_force):
    """FC2, eq. 7 (the internal force f_d of the closed chain): the squeezing horizontal force
    between the feet per sample ``[S]`` (newtons)."""
    fl = contact_force[:, 0, 0] + contact_force[:, 1, 0]
    fr = contact_force[:, 2, 0] + contact_force[:, 3, 0]
    opposed = fl * fr < 0
    return jnp.where(opposed, jnp.minimum(jnp.abs(fl), jnp.abs(fr)), 0.0)


def zc_violation(zmp, lower, upper, valid, margin: float = 0.0):
    """ZC, eq. 11 (``A_zmp <= p_zmp <= B_zmp``): mean over the valid samples of how far (m,
    capped at 1 m a sample) the ZMP lies outside ``[lower, upper]`` beyond ``margin``.

    ``zmp, lower, upper, valid`` are ``[S]``; ``valid`` masks samples without a support region
    (no foot on the floor, where the ZMP is undefined).
    """
    outside = jnp.maximum(0.0, lower - zmp) + jnp.maximum(0.0, zmp - upper)
    excess = jnp.minimum(jnp.maximum(0.0, outside - margin), 1.0)
    return jnp.sum(jnp.where(valid, excess, 0.0)) / jnp.maximum(jnp.sum(valid), 1)


def scuff_share(contact_found, swing_left, mid_swing):
    """Scuffing: share of the mid-swing samples in which the swing foot touches the floor.

    ``contact_found [S, 4]`` (heel_l, toe_l, heel_r, toe_r), ``swing_left [S]`` (the left leg
    swings), ``mid_swing [S]`` (scheduled single support away from toe-off and touch-down).
    """
    touch_l = jnp.any(contact_found[:, :2] > 0, axis=-1)
    touch_r = jnp.any(contact_found[:, 2:] > 0, axis=-1)
    swing_touch = jnp.where(swing_left, touch_l, touch_r)
    return jnp.sum(jnp.where(mid_swing, swing_touch, False)) / jnp.maximum(jnp.sum(mid_swing), 1)
