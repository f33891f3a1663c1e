"""The Drake contact that matches MuJoCo's: measured on the robot standing in MuJoCo.

MuJoCo's contact is a soft constraint (``solref``, ``solimp``: a spring-damper in acceleration
units, scaled by the effective mass the contact sees), Drake's a compliant point contact with
a stiffness ``k`` (N/m) and a Hunt-Crossley dissipation ``d`` (s/m): normal force ``k x (1 + d
xdot)`` at a penetration ``x`` closing at ``xdot``. The two are matched on the robot itself,
where the effective masses are the ones a gait meets (:func:`matched_contact`):

1. **Stiffness, from the static penetration.** The robot is set in its standing pose (the
   nominal gait's initial state, its first servo targets held) and simulated in MuJoCo until it
   is at rest (``settle_s``, 1 s). Each foot sphere then sinks ``x_i`` into the floor under a
   normal force ``f_i`` (``mj_contactForce``). ``k`` is the least-squares fit of ``f = k x``
   through the origin, ``sum f_i x_i / sum x_i^2``: the Drake stiffness under which the same
   loads give the same penetrations (Drake's static point contact force is ``k x``).
2. **Dissipation, from the damping at rest.** At that state the robot is given a vertical
   velocity ``+-dv`` (its vertical slide) and MuJoCo's total normal force is recomputed
   (``mj_forward``): the damping the contacts put on a vertical motion is ``c = -dF/dv_z``
   (central difference). Hunt-Crossley's total force ``sum k x_i (1 + d xdot)`` has
   ``dF/dxdot = d k sum x_i``, so ``d = c / (k sum x_i)``.

``experiments/studies/contact_calibration.py`` runs the procedure, checks that Drake standing
with the matched values sinks as deep as MuJoCo, and writes ``docs/data/contact_calibration.json``;
docs/transfer.md has the numbers.
"""

from __future__ import annotations

import copy
import functools
from typing import NamedTuple

import mujoco
import numpy as np

from edagait_jax.biped.gait import GaitConfig, nominal_decision
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec

__all__ = ["ContactMatch", "matched_contact", "nominal_contact", "standing_state",
           "vertical_dof"]


class ContactMatch(NamedTuple):
    """What :func:`matched_contact` measured on the robot at rest in MuJoCo.

    Attributes:
      stiffness: the matched Drake point-contact stiffness of a foot sphere, N/m.
      dissipation: the matched Hunt-Crossley dissipation, s/m.
      penetration: ``[C]`` each touching sphere's penetration, m.
      force: ``[C]`` each one's normal force, N.
      damping: ``c``, MuJoCo's contact damping of a vertical motion of the robot, N*s/m.
      speed: the largest joint speed left at the end of the settling (m/s or rad/s): how
        close to rest the measurement is.
    """

    stiffness: float
    dissipation: float
    penetration: np.ndarray
    force: np.ndarray
    damping: float
    speed: float


def vertical_dof(model: mujoco.MjModel) -> int:
    """The dof of the root's vertical slide (a slide along world z on a child of the world);
    a ``ValueError`` where there is none."""
    for j in range(model.njnt):
        b = int(model.jnt_bodyid[j])
        if (int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE)
                and int(model.body_parentid[b]) == 0
                and np.allclose(model.jnt_axis[j], (0.0, 0.0, 1.0))):
            return int(model.jnt_dofadr[j])
    raise ValueError("the model has no vertical root slide to measure the contact damping on")


def standing_state(model: mujoco.MjModel, qpos, ctrl, settle_s: float = 1.0) -> mujoco.MjData:
    """An ``MjData`` of ``model`` simulated from ``qpos`` at rest with the servo targets
    ``ctrl`` held for ``settle_s`` seconds, then ``mj_forward``-ed."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    d.qvel[:] = 0.0
    d.ctrl[:] = ctrl
    for _ in range(round(settle_s / model.opt.timestep)):
        mujoco.mj_step(model, d)
    mujoco.mj_forward(model, d)
    return d


def _floor_contacts(model: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """``(penetration [C], normal force [C])`` of the active contacts of ``d``."""
    pen, force = [], []
    f6 = np.zeros(6)
    for i in range(d.ncon):
        mujoco.mj_contactForce(model, d, i, f6)
        pen.append(-float(d.contact[i].dist))
        force.append(float(f6[0]))
    return np.asarray(pen), np.asarray(force)


def _total_force_at(model, d, dof: int, v: float) -> float:
    e = copy.copy(d)
    e.qvel[dof] = v
    mujoco.mj_forward(model, e)
    return float(_floor_contacts(model, e)[1].sum())


def matched_contact(model: mujoco.MjModel, qpos, ctrl, settle_s: float = 1.0,
                    dv: float = 1e-3) -> ContactMatch:
    """The Drake contact matching ``model``'s on the robot standing at ``qpos`` with the servo
    targets ``ctrl`` held (the procedure of this module's docstring): stiffness from the static
    penetrations, dissipation from the damping of a vertical motion (``dv`` m/s, central
    difference)."""
    d = standing_state(model, qpos, ctrl, settle_s)
    pen, force = _floor_contacts(model, d)
    if pen.size == 0 or not np.all(pen > 0):
        raise ValueError("the robot is not standing on the floor at the end of the settling: "
                         "no contact to match")
    k = float(np.dot(force, pen) / np.dot(pen, pen))
    dof = vertical_dof(model)
    c = (_total_force_at(model, d, dof, -dv) - _total_force_at(model, d, dof, dv)) / (2 * dv)
    return ContactMatch(stiffness=k, dissipation=float(c / (k * pen.sum())), penetration=pen,
                        force=force, damping=float(c), speed=float(np.abs(d.qvel).max()))


@functools.lru_cache(maxsize=8)
def nominal_contact(spec: BipedSpec = BipedSpec(), gait: GaitConfig = GaitConfig()
                    ) -> ContactMatch:
    """:func:`matched_contact` of the spec's model standing in the nominal gait's initial
    state with its first servo targets held (cached per robot and gait timing)."""
    from edagait_jax.sim.controls import make_cycle_fn

    targets, qpos, _ = make_cycle_fn(spec, gait)(nominal_decision(spec, gait))
    return matched_contact(load_model(spec), qpos, targets[0])
