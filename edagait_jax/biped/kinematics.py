"""Planar forward and inverse kinematics of the biped in JAX.

Generalized coordinates ``qpos [9]`` = (root_x, root_z, root_pitch, hip_l, knee_l, ankle_l,
hip_r, knee_r, ankle_r), the MuJoCo model's order. Angles are rotations about +y; a body with
rotation ``theta`` maps a body-frame point (x, z) to ``o + R(theta) (x, z)`` with
``R(theta) = [[cos, sin], [-sin, cos]]``. With hip and ankle hinged about -y and the knee about +y,
the absolute link rotations are::

    torso  theta_0 = pitch
    thigh  theta_t = pitch - hip
    shank  theta_s = pitch - hip + knee
    foot   theta_f = pitch - hip + knee - ankle          (flat foot: theta_f = 0)

Tested against MuJoCo's own ``xipos`` in ``tests/test_model_gait.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.model import foot_contact_points, link_geometry
from edagait_jax.biped.spec import BipedSpec


class Kinematics(NamedTuple):
    """Link frames of one configuration (all arrays over the 7 links or 4 foot points)."""

    com: jax.Array  # [7, 2] link centres of mass (x, z), order of LINK_NAMES
    theta: jax.Array  # [7] link rotation about +y
    foot_points: jax.Array  # [4, 2] heel_l, toe_l, heel_r, toe_r sphere centres (x, z)


def _rot(theta, p):
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([c * p[0] + s * p[1], -s * p[0] + c * p[1]])


def _legs(spec: BipedSpec, qpos):
    """Per leg (left, right): ``(theta_t, theta_s, theta_f, knee, ankle)`` of ``qpos [9]``."""
    root, pitch = qpos[0:2], qpos[2]
    out = []
    for leg in (0, 1):
        hip, knee, ankle = qpos[3 + 3 * leg], qpos[4 + 3 * leg], qpos[5 + 3 * leg]
        th_t = pitch - hip
        th_s = th_t + knee
        th_f = th_s - ankle
        knee_pos = root + _rot(th_t, jnp.array([0.0, -spec.thigh_length]))
        ankle_pos = knee_pos + _rot(th_s, jnp.array([0.0, -spec.shank_length]))
        out.append((th_t, th_s, th_f, knee_pos, ankle_pos))
    return out


def make_forward_kinematics(spec: BipedSpec):
    """Return ``fk(qpos [9]) -> Kinematics``, a pure JAX function closed over the spec."""
    geo = link_geometry(spec)
    heel, toe = (np.asarray(p) for p in foot_contact_points(spec))
    com = {k: np.asarray(v["com"]) for k, v in geo.items()}

    def fk(qpos):
        root = qpos[0:2]
        pitch = qpos[2]
        coms = [root + _rot(pitch, com["torso"])]
        thetas = [pitch]
        points = []
        for th_t, th_s, th_f, knee_pos, ankle_pos in _legs(spec, qpos):
            coms += [root + _rot(th_t, com["thigh"]), knee_pos + _rot(th_s, com["shank"]),
                     ankle_pos + _rot(th_f, com["foot"])]
            thetas += [th_t, th_s, th_f]
            points += [ankle_pos + _rot(th_f, heel), ankle_pos + _rot(th_f, toe)]
        return Kinematics(com=jnp.stack(coms), theta=jnp.stack(thetas),
                          foot_points=jnp.stack(points))

    return fk


SKELETON_POINTS = ("hip", "head", "knee_l", "ankle_l", "heel_l", "toe_l", "knee_r", "ankle_r",
                   "heel_r", "toe_r")


def make_skeleton(spec: BipedSpec):
    """Return ``skeleton(qpos [9]) -> dict[name, (x, z)]`` of :data:`SKELETON_POINTS`.

    The hip axis, the top of the torso, the knees, the ankles and the sole's heel and toe
    corners (the contact spheres' outer bottom edges): the points a stick figure joins. Pure JAX
    (vmap it over poses); the same chain as :func:`make_forward_kinematics`.
    """
    heel, toe = (np.asarray(p) for p in foot_contact_points(spec))
    r = spec.contact_radius

    def skeleton(qpos):
        root, pitch = qpos[0:2], qpos[2]
        out = {"hip": root, "head": root + _rot(pitch, jnp.array([0.0, spec.torso_length]))}
        for (_, _, th_f, knee_pos, ankle_pos), side in zip(_legs(spec, qpos), "lr",
                                                            strict=True):
            out[f"knee_{side}"] = knee_pos
            out[f"ankle_{side}"] = ankle_pos
            out[f"heel_{side}"] = ankle_pos + _rot(th_f, heel + np.array([-r, -r]))
            out[f"toe_{side}"] = ankle_pos + _rot(th_f, toe + np.array([r, -r]))
        return out

    return skeleton


def leg_ik(spec: BipedSpec, hip_xz, ankle_xz, pitch=0.0, foot_theta=0.0):
    """Two-link inverse kinematics of one leg (numpy; used to build the nominal gait).

    Args:
      spec: the biped.
      hip_xz: hip axis position (x, z).
      ankle_xz: ankle axis position (x, z).
      pitch: torso rotation about +y.
      foot_theta: wanted absolute foot rotation (0 = sole parallel to the floor).

    Returns:
      (hip, knee, ankle) joint angles, knee bent forward (knee >= 0).

    Raises:
      ValueError: if the ankle is out of reach.
    """
    l1, l2 = spec.thigh_length, spec.shank_length
    d = np.asarray(ankle_xz, float) - np.asarray(hip_xz, float)
    r = float(np.hypot(*d))
    if not abs(l1 - l2) <= r <= l1 + l2:
        raise ValueError(f"ankle out of reach: hip-ankle distance {r:.4f} m, legs {l1}+{l2} m")
    knee = np.arccos(np.clip((r**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0))
    gamma = np.arctan2(d[0], -d[1])  # direction hip->ankle from the downward vertical, + forward
    beta = np.arccos(np.clip((l1**2 + r**2 - l2**2) / (2 * l1 * r), -1.0, 1.0))
    alpha_t = gamma + beta  # thigh direction from vertical, forward positive
    hip = alpha_t + pitch  # theta_t = pitch - hip = -alpha_t
    ankle = pitch - hip + knee - foot_theta
    return float(hip), float(knee), float(ankle)
