"""What a rollout records at the sample poses, shared by every simulator backend.

A backend produces :class:`Samples` (raw simulator quantities at the sample poses); the pure JAX
function built by :func:`make_trajectory_fn` turns them into a :class:`Trajectory` (link frames,
link accelerations, world-frame contact forces), so that the ZMP, constraints and cost of
eq. 12 are one piece of JAX code whatever simulated the robot.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco

from edagait_jax.biped.kinematics import make_forward_kinematics
from edagait_jax.biped.model import CONTACT_FIELDS, CONTACT_SENSOR_DIM, FOOT_POINTS, sensor_layout
from edagait_jax.biped.spec import JOINT_NAMES, BipedSpec


class Samples(NamedTuple):
    """Raw simulator state at S sample poses of one rollout (a leading [P] axis when batched).

    ``qacc`` is the acceleration the integrator realized over the step that starts at the
    sample, ``(qvel[k+1] - qvel[k]) / dt`` (exactly MuJoCo's ``qacc`` with the Euler integrator
    and ``eulerdamp`` off), and ``sensordata`` the sensors computed at the sample state.
    """

    time: jax.Array  # [S]
    qpos: jax.Array  # [S, 9]
    qvel: jax.Array  # [S, 9]
    qacc: jax.Array  # [S, 9]
    sensordata: jax.Array  # [S, nsensordata]
    unstable: jax.Array  # [] bool: the simulator diverged (NaN/inf, or MuJoCo's BADQACC reset)


class Trajectory(NamedTuple):
    """A rollout at its S sample poses. Planar quantities are (x, z) pairs."""

    time: jax.Array  # [S] seconds since the start
    qpos: jax.Array  # [S, 9] root x, z, pitch, then joints in actuator order
    qvel: jax.Array  # [S, 9]
    qacc: jax.Array  # [S, 9]
    torque: jax.Array  # [S, 6] actuator torques (N*m)
    com: jax.Array  # [S, 7, 2] link centres of mass, LINK_NAMES order
    theta: jax.Array  # [S, 7] link orientation (rotation about +y)
    com_acc: jax.Array  # [S, 7, 2] link centre-of-mass accelerations
    theta_acc: jax.Array  # [S, 7] link angular accelerations
    foot_points: jax.Array  # [S, 4, 2] heel_l, toe_l, heel_r, toe_r sphere centres
    contact_found: jax.Array  # [S, 4] 1 where that sphere touches the floor
    contact_force: jax.Array  # [S, 4, 3] world-frame force of the floor on that sphere
    contact_pos: jax.Array  # [S, 4, 3] world-frame contact point
    torso_height: jax.Array  # [S] hip-axis height
    torso_pitch: jax.Array  # [S]
    unstable: jax.Array  # [] bool
    # [S] world-x external force on the torso's centre of mass over the step from each sample
    # (N): a robot's push (with_push); None for a rollout that no one pushed
    push_force: jax.Array | None = None


def with_push(traj: Trajectory, start, stop, force) -> Trajectory:
    """``traj`` with the push it was simulated under: ``force`` on the torso over the steps
    whose start time lies in ``(start, stop)`` (:func:`edagait_jax.robots.push_schedule`, the
    rule both backends apply), read at the sample times. ``traj`` may carry leading batch axes;
    ``start, stop, force`` then carry the same axes (one value a rollout)."""
    t = traj.time
    start, stop, force = (jnp.asarray(v, t.dtype)[..., None] for v in (start, stop, force))
    return traj._replace(push_force=jnp.where((t > start) & (t < stop), force, 0.0))


def make_trajectory_fn(spec: BipedSpec, model: mujoco.MjModel):
    """Return ``to_trajectory(samples: Samples) -> Trajectory`` for one rollout (vmap for P)."""
    fk = make_forward_kinematics(spec)
    layout = sensor_layout(model)
    contact = [layout[p] for p in FOOT_POINTS]
    if any(sl.stop - sl.start != CONTACT_SENSOR_DIM for sl in contact):
        raise ValueError(f"contact sensors must report {CONTACT_SENSOR_DIM} numbers each")
    torque = [layout[f"tau_{j}"] for j in JOINT_NAMES]

    def link_state(q, v, a):
        def frames(q):
            k = fk(q)
            return k.com, k.theta

        (com, theta), (com_v, theta_v) = jax.jvp(frames, (q,), (v,))

        def vel(q, v):
            return jax.jvp(frames, (q,), (v,))[1]

        _, (com_a, theta_a) = jax.jvp(vel, (q, v), (v, a))
        return com, theta, com_a, theta_a, fk(q).foot_points

    def to_trajectory(s: Samples) -> Trajectory:
        com, theta, com_acc, theta_acc, feet = jax.vmap(link_state)(s.qpos, s.qvel, s.qacc)
        sd = s.sensordata
        blocks = jnp.stack([sd[:, sl] for sl in contact], axis=1)  # [S, 4, CONTACT_SENSOR_DIM]
        c = CONTACT_FIELDS
        found = blocks[..., c["found"].start]
        f_local, pos = blocks[..., c["force"]], blocks[..., c["pos"]]
        normal, tangent = blocks[..., c["normal"]], blocks[..., c["tangent"]]
        bitangent = jnp.cross(normal, tangent)
        # Contact frame (normal, tangent, bitangent) -> world. The sensor reports the force that
        # the sphere (geom1) exerts on the floor (geom2); the floor's force on the robot is its
        # opposite (checked: a standing robot's normal forces sum to +m g).
        force = -(f_local[..., 0:1] * normal + f_local[..., 1:2] * tangent
                 + f_local[..., 2:3] * bitangent)
        has = (found > 0)[..., None]
        force = jnp.where(has, force, 0.0)
        tau = jnp.stack([sd[:, sl][:, 0] for sl in torque], axis=1)
        return Trajectory(
            time=s.time, qpos=s.qpos, qvel=s.qvel, qacc=s.qacc, torque=tau, com=com,
            theta=theta, com_acc=com_acc, theta_acc=theta_acc, foot_points=feet,
            contact_found=(found > 0).astype(s.qpos.dtype), contact_force=force,
            contact_pos=jnp.where(has, pos, 0.0), torso_height=s.qpos[:, 1],
            torso_pitch=s.qpos[:, 2], unstable=s.unstable,
        )

    return to_trajectory
