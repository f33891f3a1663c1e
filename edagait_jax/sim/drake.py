"""A second physics engine: the robot of a compiled ``MjModel`` rebuilt in Drake, and the long
replay (:class:`~edagait_jax.sim.replay.Replay`) run on it.

The Drake ``MultibodyPlant`` is built programmatically from the ``mujoco.MjModel`` (never from
the spec or the MJCF), so that the two engines cannot drift: every body's mass, centre of mass
and inertia, every body's offset in its parent, every joint's axis, anchor, range and damping,
and every joint's armature (as the reflected rotor inertia of its actuator, gear ratio 1) are
read off the model. The floating base is MuJoCo's own chain of two slides and a hinge (two
massless intermediate bodies). The foot spheres touch a half-space floor through Drake's
compliant point contact (Hunt-Crossley) on a discrete plant of the model's time step, solved by
SAP (the ``lagged`` contact approximation); only the geometry pairs MuJoCo's ``contype`` /
``conaffinity`` let collide are left to collide.

The servo is MuJoCo's position actuator, explicit as in the model (``integrator="Euler"``,
``eulerdamp`` off): the actuator force ``gain * ctrl + b0 + b1 * q + b2 * qdot`` from the
state at the start of the step, clipped to ``forcerange``, applied through the plant's
actuation input, and the joint damping ``-D qdot`` of that state as an applied generalized
force. Without contact a Drake step is then MuJoCo's step to round-off
(``tests/test_transfer.py``); ``DrakeContact(damping="implicit")`` gives the damping to Drake's
joints instead, which its discrete solver takes at the end of the step (MuJoCo's Euler with
``eulerdamp`` on, also checked there). Everything else of the replay is the native one's: the
targets, the servo filters and pushes of robots, the fall test, the steps walked and the
distance (:class:`DrakeReplay` is a :class:`Replay` whose rollouts are Drake's).

Drake is the optional ``drake`` extra (``pip install 'edagait_jax[drake]'``): this module
imports ``pydrake`` only when a plant is built, and :func:`require_drake` says in one line what
to install where it is missing.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import math
from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np

from edagait_jax._extras import ExtraMissing
from edagait_jax.sim.native import CONTROL_XFRC
from edagait_jax.sim.replay import Replay

__all__ = ["DRAKE_INSTALL", "DrakeContact", "DrakePlant", "DrakeReplay", "DrakeRollout",
           "build_plant", "drake_missing", "require_drake"]

DRAKE_INSTALL = "pip install 'edagait_jax[drake]'"


def drake_missing() -> str | None:
    """None where ``pydrake`` can be imported, else the one line that names the extra.
    Imports nothing."""
    try:
        found = importlib.util.find_spec("pydrake") is not None
    except (ImportError, ValueError):
        found = False
    return None if found else f"the Drake engine needs the drake extra: {DRAKE_INSTALL}"


def require_drake() -> None:
    """Raises :class:`~edagait_jax._extras.ExtraMissing` (one line) without ``pydrake``."""
    if why := drake_missing():
        raise ExtraMissing(why)


DAMPING = ("explicit", "implicit")


class DrakeContact(NamedTuple):
    """Drake's contact of a foot sphere with the floor (the combined pair's values) and its
    time stepping.

    Attributes:
      stiffness: point-contact stiffness, N/m (Hunt-Crossley ``k``: the static normal force is
        ``k x`` at a penetration ``x``).
      dissipation: Hunt-Crossley dissipation, s/m (the normal force ``k x (1 + d xdot)``).
      friction: Coulomb friction of the pair (static = dynamic); None: the model's, as MuJoCo
        combines it (the larger of the two geoms').
      substeps: Drake steps per MuJoCo step (time step ``model.opt.timestep / substeps``; the
        servo targets are held over the substeps, the servo force recomputed at each).
      damping: ``"explicit"`` (default): the joint damping ``-D qdot`` of the state at the start
        of the step, an applied force, as MuJoCo's model has it (``eulerdamp`` off);
        ``"implicit"``: Drake's own joint damping, which its discrete solver takes at the end of
        the step (MuJoCo's Euler with ``eulerdamp`` on).
    """

    stiffness: float
    dissipation: float
    friction: float | None = None
    substeps: int = 1
    damping: str = "explicit"

    def validated(self) -> DrakeContact:
        """Itself, or a ``ValueError`` naming the field that is out of range."""
        for name in ("stiffness", "dissipation"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"DrakeContact.{name} must be a finite number >= 0, got {v!r}")
        if self.stiffness <= 0:
            raise ValueError(f"DrakeContact.stiffness must be > 0, got {self.stiffness!r}")
        if self.friction is not None and not (math.isfinite(self.friction)
                                              and self.friction >= 0):
            raise ValueError(f"DrakeContact.friction must be None or >= 0, got "
                             f"{self.friction!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"DrakeContact.substeps must be an int >= 1, got "
                             f"{self.substeps!r}")
        if self.damping not in DAMPING:
            raise ValueError(f"DrakeContact.damping must be one of {DAMPING}, got "
                             f"{self.damping!r}")
        return self


# MuJoCo's types this builder translates.
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_SPHERE, _PLANE = int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_PLANE)


def _rigid_transform(pos, quat):
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RigidTransform

    q = np.asarray(quat, np.float64)
    return RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(pos, np.float64))


def _spatial_inertia(model: mujoco.MjModel, b: int):
    """Body ``b``'s mass, centre of mass and inertia (principal axes ``body_iquat``) as a Drake
    spatial inertia about the body frame's origin."""
    from pydrake.multibody.tree import RotationalInertia, SpatialInertia

    if model.body_mass[b] == 0:
        return SpatialInertia.Zero()
    r = _rigid_transform(model.body_ipos[b], model.body_iquat[b]).rotation()
    central = RotationalInertia(*model.body_inertia[b]).ReExpress(r)
    return SpatialInertia.MakeFromCentralInertia(float(model.body_mass[b]),
                                                 np.asarray(model.body_ipos[b], np.float64),
                                                 central)


def _mj_name(model, kind, i) -> str:
    return mujoco.mj_id2name(model, kind, i) or f"{kind.name}_{i}"


def _check_supported(model: mujoco.MjModel) -> None:
    """A ``ValueError`` (one line) for what this translation does not cover."""
    for j in range(model.njnt):
        if model.jnt_type[j] not in (_HINGE, _SLIDE):
            raise ValueError(f"Drake engine: joint {_mj_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}"
                             " is not a hinge or a slide")
    for a in range(model.nu):
        ok = (int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
              and int(model.actuator_dyntype[a]) == int(mujoco.mjtDyn.mjDYN_NONE)
              and int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
              and int(model.actuator_biastype[a]) in (int(mujoco.mjtBias.mjBIAS_NONE),
                                                      int(mujoco.mjtBias.mjBIAS_AFFINE)))
        if not ok:
            raise ValueError("Drake engine: only joint actuators of fixed gain and affine bias "
                             f"(position servos) are translated, not actuator {a}")
    driven = set(int(j) for j in model.actuator_trnid[:, 0])
    for j in range(model.njnt):
        if model.dof_armature[model.jnt_dofadr[j]] > 0 and j not in driven:
            raise ValueError(f"Drake engine: joint {_mj_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}"
                             " has armature but no actuator to carry it as rotor inertia")
    for g in range(model.ngeom):
        if (model.geom_contype[g] or model.geom_conaffinity[g]) and model.geom_type[g] not in (
                _SPHERE, _PLANE):
            raise ValueError("Drake engine: only sphere and plane collision geoms are "
                             f"translated, not geom {_mj_name(model, mujoco.mjtObj.mjOBJ_GEOM, g)}")


def _collides(model: mujoco.MjModel, g1: int, g2: int) -> bool:
    """MuJoCo's contype / conaffinity rule (and no contact within one body)."""
    if model.geom_bodyid[g1] == model.geom_bodyid[g2]:
        return False
    return bool((model.geom_contype[g1] & model.geom_conaffinity[g2])
                or (model.geom_contype[g2] & model.geom_conaffinity[g1]))


def _pair_friction(model: mujoco.MjModel, pairs) -> float:
    """The sliding friction of the colliding pairs as MuJoCo combines it (the larger), which
    must be one value: Drake combines per geometry (``2 a b / (a + b)``), so one value for
    every geometry gives every pair that value."""
    mus = {float(max(model.geom_friction[a, 0], model.geom_friction[b, 0])) for a, b in pairs}
    if len(mus) != 1:
        raise ValueError(f"Drake engine: the contact pairs have several frictions {sorted(mus)}; "
                         "one value is translated")
    return mus.pop()


class DrakePlant:
    """The Drake plant of one ``MjModel`` and what a rollout needs of it.

    Attributes:
      diagram: the built diagram (the plant and its scene graph).
      plant: the ``MultibodyPlant``.
      simulator: the diagram's ``Simulator`` (one discrete step per :meth:`step`).
      context: the diagram's context (the simulator's).
      plant_context: the plant's subcontext.
      q_index: ``[nq]``: Drake's index of each MuJoCo qpos entry.
      v_index: ``[nv]``: Drake's index of each MuJoCo qvel entry.
      act_q: ``[nu]``: the MuJoCo qpos index of each actuator's joint.
      act_v: ``[nu]``: the MuJoCo qvel index of each actuator's joint.
      gain: ``[nu]``: MuJoCo's actuator gains (``gainprm[:, 0]``).
      bias: ``[nu, 3]``: MuJoCo's affine bias (``biasprm[:, :3]``).
      gear: ``[nu]``: the actuators' gears.
      force_lo: ``[nu]``: the lower force limits (``-inf`` where not limited).
      force_hi: ``[nu]``: the upper force limits.
      ctrl_lo: ``[nu]``: the lower control limits.
      ctrl_hi: ``[nu]``: the upper control limits.
      damping: ``[nv]``: the explicit joint damping, in Drake's velocity order (zeros with
        ``damping="implicit"``, where the plant's joints carry it).
      body_index: MuJoCo body id -> Drake ``BodyIndex`` (world: 0).
      body_com: ``[nbody, 3]``: each body's centre of mass in its frame (where MuJoCo applies
        ``xfrc_applied``).
      timestep: Drake's time step (s).
      contact: the plant's :class:`DrakeContact`.
    """

    def __init__(self, model: mujoco.MjModel, contact: DrakeContact):
        require_drake()
        from pydrake.geometry import (
            AddContactMaterial,
            CollisionFilterDeclaration,
            GeometrySet,
            HalfSpace,
            ProximityProperties,
            Sphere,
        )
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import (
            AddMultibodyPlantSceneGraph,
            CoulombFriction,
            DiscreteContactApproximation,
        )
        from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder

        contact = contact.validated()
        _check_supported(model)
        self.contact = contact
        self.timestep = float(model.opt.timestep) / contact.substeps
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, self.timestep)
        plant.set_discrete_contact_approximation(DiscreteContactApproximation.kLagged)
        bodies = {0: plant.world_body()}
        joints = {}
        for b in range(1, model.nbody):
            name = _mj_name(model, mujoco.mjtObj.mjOBJ_BODY, b)
            body = plant.AddRigidBody(name, _spatial_inertia(model, b))
            parent = bodies[int(model.body_parentid[b])]
            x_pc = _rigid_transform(model.body_pos[b], model.body_quat[b])
            adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
            if num == 0:
                plant.WeldFrames(parent.body_frame(), body.body_frame(), x_pc)
            # A body of several joints: MuJoCo applies them in order in the body's frame, the
            # chain parent -> massless link -> ... -> body, every link's frame the body's at
            # zero joint angles.
            for k, j in enumerate(range(adr, adr + num)):
                child = body if k == num - 1 else plant.AddRigidBody(
                    f"{name}__link{k}", SpatialInertia.Zero())
                anchor = RigidTransform(np.asarray(model.jnt_pos[j], np.float64))
                frame_p = plant.AddFrame(_fixed_frame(f"{name}__jp{k}", parent.body_frame(),
                                                      (x_pc if k == 0 else RigidTransform())
                                                      .multiply(anchor)))
                frame_c = plant.AddFrame(_fixed_frame(f"{name}__jc{k}", child.body_frame(),
                                                      anchor))
                jname = _mj_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                lo, hi = (model.jnt_range[j] if model.jnt_limited[j] else (-np.inf, np.inf))
                damping = (float(model.dof_damping[model.jnt_dofadr[j]])
                           if contact.damping == "implicit" else 0.0)
                axis = np.asarray(model.jnt_axis[j], np.float64)
                kind = RevoluteJoint if model.jnt_type[j] == _HINGE else PrismaticJoint
                joints[j] = plant.AddJoint(kind(jname, frame_p, frame_c, axis, float(lo),
                                                float(hi), damping))
                parent = child
            bodies[b] = body
        for a in range(model.nu):
            j = int(model.actuator_trnid[a, 0])
            act = plant.AddJointActuator(_mj_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a),
                                         joints[j], np.inf)
            act.set_default_gear_ratio(1.0)
            act.set_default_rotor_inertia(float(model.dof_armature[model.jnt_dofadr[j]]))

        geoms = [g for g in range(model.ngeom)
                 if model.geom_contype[g] or model.geom_conaffinity[g]]
        pairs = [(a, b) for i, a in enumerate(geoms) for b in geoms[i + 1:]
                 if _collides(model, a, b)]
        mu = _pair_friction(model, pairs) if contact.friction is None else contact.friction
        ids = {}
        for g in geoms:
            props = ProximityProperties()
            # Drake combines two geometries' stiffnesses in series and their dissipations
            # weighted by them: 2k and d on both sides give the pair k and d.
            AddContactMaterial(dissipation=contact.dissipation,
                               point_stiffness=2.0 * contact.stiffness,
                               friction=CoulombFriction(mu, mu), properties=props)
            x = _rigid_transform(model.geom_pos[g], model.geom_quat[g])
            shape = (Sphere(float(model.geom_size[g, 0])) if model.geom_type[g] == _SPHERE
                     else HalfSpace())
            ids[g] = plant.RegisterCollisionGeometry(
                bodies[int(model.geom_bodyid[g])], x, shape,
                _mj_name(model, mujoco.mjtObj.mjOBJ_GEOM, g), props)
        plant.mutable_gravity_field().set_gravity_vector(np.asarray(model.opt.gravity,
                                                                    np.float64))
        plant.Finalize()
        allowed = set(pairs)
        manager = scene_graph.collision_filter_manager()
        for i, a in enumerate(geoms):
            for b in geoms[i + 1:]:
                if (a, b) not in allowed:
                    manager.Apply(CollisionFilterDeclaration().ExcludeBetween(
                        GeometrySet(ids[a]), GeometrySet(ids[b])))
        self.diagram = builder.Build()
        self.plant = plant
        with _quiet_drake():  # "half spaces are not supported for deformable contact"
            self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self._steps = 0
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.q_index = np.zeros(model.nq, int)
        self.v_index = np.zeros(model.nv, int)
        for j, joint in joints.items():
            self.q_index[model.jnt_qposadr[j]] = joint.position_start()
            self.v_index[model.jnt_dofadr[j]] = joint.velocity_start()
        trn = model.actuator_trnid[:, 0]
        self.act_q = np.asarray(model.jnt_qposadr[trn], int)
        self.act_v = np.asarray(model.jnt_dofadr[trn], int)
        self.gain = np.asarray(model.actuator_gainprm[:, 0], np.float64).copy()
        self.bias = np.asarray(model.actuator_biasprm[:, :3], np.float64).copy()
        self.gear = np.asarray(model.actuator_gear[:, 0], np.float64).copy()
        big = np.full(model.nu, np.inf)
        limited = np.asarray(model.actuator_forcelimited, bool)
        self.force_lo = np.where(limited, model.actuator_forcerange[:, 0], -big)
        self.force_hi = np.where(limited, model.actuator_forcerange[:, 1], big)
        climited = np.asarray(model.actuator_ctrllimited, bool)
        self.ctrl_lo = np.where(climited, model.actuator_ctrlrange[:, 0], -big)
        self.ctrl_hi = np.where(climited, model.actuator_ctrlrange[:, 1], big)
        self.body_index = np.array([int(bodies[b].index()) for b in range(model.nbody)])
        self.body_com = np.asarray(model.body_ipos, np.float64).copy()
        self.nq, self.nv, self.nu, self.nbody = model.nq, model.nv, model.nu, model.nbody
        # Explicit damping: -D qdot in Drake's velocity order, an applied generalized force.
        self.damping = np.zeros(model.nv)
        if contact.damping == "explicit":
            self.damping[self.v_index] = model.dof_damping
        self._actuation = plant.get_actuation_input_port().FixValue(self.plant_context,
                                                                    np.zeros(model.nu))
        self._generalized = plant.get_applied_generalized_force_input_port().FixValue(
            self.plant_context, np.zeros(model.nv))
        self._pushing = False

    def set_state(self, qpos, qvel) -> None:
        """Sets the plant's state from MuJoCo's ``qpos [nq]``, ``qvel [nv]``."""
        q = np.empty(self.nq)
        v = np.empty(self.nv)
        q[self.q_index] = qpos
        v[self.v_index] = qvel
        self.context.SetTime(0.0)
        self.plant.SetPositions(self.plant_context, q)
        self.plant.SetVelocities(self.plant_context, v)
        self._steps = 0
        self.simulator.Initialize()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's ``(qpos [nq], qvel [nv])`` of the plant's state."""
        x = self.plant.GetPositionsAndVelocities(self.plant_context)
        return x[:self.nq][self.q_index], x[self.nq:][self.v_index]

    def servo_force(self, ctrl, qpos, qvel) -> np.ndarray:
        """MuJoCo's position actuators' joint forces ``[nu]`` at ``ctrl [nu]`` and the state
        (``gear * clip(gain * ctrl + b0 + b1 * q + b2 * qdot, forcerange)``, the controls
        clipped to ``ctrlrange``; ``q = gear * qpos`` of the actuator's joint)."""
        c = np.clip(np.asarray(ctrl, np.float64), self.ctrl_lo, self.ctrl_hi)
        length = self.gear * qpos[self.act_q]
        rate = self.gear * qvel[self.act_v]
        f = self.gain * c + self.bias[:, 0] + self.bias[:, 1] * length + self.bias[:, 2] * rate
        return self.gear * np.clip(f, self.force_lo, self.force_hi)

    def set_xfrc(self, xfrc) -> None:
        """MuJoCo's ``xfrc_applied [nbody, 6]`` (force, torque; world frame, at each body's
        centre of mass) as the plant's applied spatial forces (none where all are zero)."""
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        xfrc = np.asarray(xfrc, np.float64).reshape(self.nbody, 6)
        rows = np.flatnonzero(np.any(xfrc[1:] != 0, axis=1)) + 1
        if rows.size == 0 and not self._pushing:
            return
        forces = []
        for b in rows:
            f = ExternallyAppliedSpatialForce()
            f.body_index = _body_index(self.body_index[b])
            f.p_BoBq_B = self.body_com[b]
            f.F_Bq_W = SpatialForce(xfrc[b, 3:], xfrc[b, :3])
            forces.append(f)
        self.plant.get_applied_spatial_force_input_port().FixValue(self.plant_context, forces)
        self._pushing = rows.size > 0

    def step(self, ctrl, substeps: int) -> None:
        """``substeps`` discrete steps of the plant under servo controls ``ctrl [nu]`` (the
        servo force recomputed from the state at the start of each)."""
        for _ in range(substeps):
            x = self.plant.GetPositionsAndVelocities(self.plant_context)
            qpos, qvel = x[:self.nq][self.q_index], x[self.nq:][self.v_index]
            self._actuation.GetMutableData().get_mutable_value().SetFromVector(
                self.servo_force(ctrl, qpos, qvel))
            if self.damping.any():
                self._generalized.GetMutableData().get_mutable_value().SetFromVector(
                    -self.damping * x[self.nq:])
            self._steps += 1
            self.simulator.AdvanceTo(self._steps * self.timestep)


@contextlib.contextmanager
def _quiet_drake():
    """Drake's warnings (its ``drake`` logger) off for a block: the half-space floor warns that
    deformable bodies would not touch it, and this plant has none."""
    log = logging.getLogger("drake")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def _body_index(i: int):
    from pydrake.multibody.tree import BodyIndex

    return BodyIndex(int(i))


def _fixed_frame(name, frame, x):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, frame, x)


def build_plant(model: mujoco.MjModel, contact: DrakeContact) -> DrakePlant:
    """The Drake plant of ``model`` with ``contact`` (:class:`DrakePlant`)."""
    return DrakePlant(model, contact)


class DrakeRollout:
    """Rollouts in Drake with the interface of :class:`~edagait_jax.sim.native.NativeRollout`
    that :class:`~edagait_jax.sim.replay.Replay` uses: ``run``, ``qpos_of``,
    ``initial_states`` (MuJoCo's full physics states, through the native rollout's layout).

    Args:
      native: the native rollout whose model and state layout these rollouts take.
      contact: Drake's contact and time stepping.
      contact_of: optionally ``contact_of(model) -> DrakeContact``, the contact of each model's
        plant (default: ``contact`` for every model).

    One plant per distinct ``MjModel`` (e.g. each perturbed robot), built on first use and kept
    while the model is (at most ``cache`` of them). The rollouts run one after another on one
    thread: Drake's step is the cost (about 0.25 ms on the 2-core EPYC, against MuJoCo's
    threaded rollouts).
    """

    def __init__(self, native, contact: DrakeContact, cache: int = 256,
                 contact_of: Callable[[mujoco.MjModel], DrakeContact] | None = None):
        require_drake()
        self.native = native
        self.model = native.model
        self.contact = contact.validated()
        self.contact_of = contact_of or (lambda model: self.contact)
        self.dt = float(self.model.opt.timestep)
        self._plants: dict[int, tuple[mujoco.MjModel, DrakePlant]] = {}
        self._cache = cache
        self.last_unstable = 0
        # Where qvel sits in a full physics state: probed through the layout's own writer.
        nq, nv = self.model.nq, self.model.nv
        probe = native.initial_states(np.zeros((1, nq)), np.arange(1.0, nv + 1)[None])[0]
        self._qvel_start = int(np.flatnonzero(probe == 1.0)[0])

    def plant(self, model: mujoco.MjModel) -> DrakePlant:
        """The Drake plant of ``model`` (built once while the model lives in the cache)."""
        key = id(model)
        if key not in self._plants:
            if len(self._plants) >= self._cache:
                self._plants.pop(next(iter(self._plants)))
            self._plants[key] = (model, build_plant(model, self.contact_of(model)))
        return self._plants[key][1]

    def plants(self) -> list[tuple[mujoco.MjModel, DrakePlant]]:
        """The ``(model, plant)`` pairs built so far and still cached, oldest first."""
        return list(self._plants.values())

    def initial_states(self, qpos, qvel) -> np.ndarray:
        """The native rollout's ``initial_states`` (``[P, nstate]`` full physics states)."""
        return self.native.initial_states(qpos, qvel)

    def qpos_of(self, state) -> np.ndarray:
        """The qpos columns of full physics states ``[..., nstate]``."""
        return self.native.qpos_of(state)

    def run(self, state0, ctrl, models=None, control_spec=None):
        """Drake rollouts of full physics states ``state0 [R, nstate]`` under controls ``ctrl
        [R, n, nctrl]`` (``control_spec``: None, the servo targets, or
        :data:`~edagait_jax.sim.native.CONTROL_XFRC`, the targets then every body's
        ``xfrc_applied``), on this model or one ``MjModel`` per rollout (``models``):
        ``(state [R, n, nstate], sensordata [R, n, 0])``, the recorded states as MuJoCo's
        (time, qpos, qvel; the rest the reset state's). Drake records no MuJoCo sensors. A
        step Drake's solver fails on, and every step after it, is NaN: a diverged rollout, as
        the fall test reads it."""
        state0 = np.asarray(state0, np.float64)
        ctrl = np.asarray(ctrl, np.float64)
        r, n = ctrl.shape[:2]
        nq, nv, nu = self.model.nq, self.model.nv, self.model.nu
        if control_spec not in (None, CONTROL_XFRC):
            raise ValueError(f"Drake rollouts take the servo targets and xfrc_applied, not "
                             f"control spec {control_spec!r}")
        pushed = control_spec == CONTROL_XFRC
        qpos = np.full((r, n, nq), np.nan)
        qvel = np.full((r, n, nv), np.nan)
        q0 = self.native.qpos_of(state0)
        v0 = state0[:, self._qvel_start:self._qvel_start + nv]
        substeps = self.contact.substeps
        for i in range(r):
            plant = self.plant(self.model if models is None else models[i])
            plant.set_state(q0[i], v0[i])
            try:
                for k in range(n):
                    if pushed:
                        plant.set_xfrc(ctrl[i, k, nu:])
                    plant.step(ctrl[i, k, :nu], substeps)
                    qpos[i, k], qvel[i, k] = plant.state()
            except RuntimeError:  # SAP did not converge: the rest stays NaN
                pass
            if pushed:
                plant.set_xfrc(np.zeros(self.model.nbody * 6))
        out = self.native.initial_states(qpos.reshape(r * n, nq), qvel.reshape(r * n, nv))
        out = out.reshape(r, n, -1)
        out[:, :, 0] = state0[:, :1] + self.dt * np.arange(1, n + 1)
        out[np.isnan(qpos).any(axis=2)] = np.nan
        self.last_unstable = int(np.isnan(out).any(axis=(1, 2)).sum())
        return out, np.zeros((r, n, 0))


class DrakeReplay(Replay):
    """:class:`~edagait_jax.sim.replay.Replay` in Drake: the same targets, initial states,
    servo filters and pushes of robots, fall test, steps walked and distance, each rollout
    simulated by the Drake plant of its ``MjModel`` (:class:`DrakeRollout`).

    A robot whose MuJoCo contact differs from the model's (the ``contact`` perturbation:
    another ``solref`` / ``solimp`` of the colliding geoms) gets its own Drake contact: the
    stiffness and dissipation times the ratio of its matched values to the model's
    (:func:`~edagait_jax.sim.contact_match.matched_contact` on both, the nominal gait's
    standing pose), so a floor f times as stiff in MuJoCo is about f times as stiff in Drake.
    The other perturbations leave the floor as it is (a heavier robot stands on the same floor).

    Args:
      spec: the robot (its model is compiled once, and rebuilt in Drake per robot).
      gait: the gait timing.
      num_steps: steps to replay.
      contact: Drake's contact and time stepping (:class:`DrakeContact`; the stiffness and
        dissipation matched to MuJoCo's: :func:`edagait_jax.sim.contact_match.nominal_contact`).
      height_ratio: a fall: the hip below this share of its start height (as :class:`Replay`).
      max_pitch: a fall: the torso pitch beyond this (rad).
    """

    def __init__(self, spec, gait, num_steps: int = 100, *, contact: DrakeContact,
                 height_ratio: float = 0.7, max_pitch: float = math.pi / 4):
        super().__init__(spec, gait, num_steps, height_ratio=height_ratio,
                         max_pitch=max_pitch, num_threads=1)
        self.native = DrakeRollout(self.native, contact, contact_of=self.contact_of)
        self.contact = self.native.contact

    def contact_of(self, model: mujoco.MjModel) -> DrakeContact:
        """The Drake contact of ``model``: :attr:`contact`, or for a model of another MuJoCo
        contact than the spec's, :attr:`contact` scaled by its matched values' ratio."""
        if not _contact_differs(self.model, model):
            return self.contact
        from edagait_jax.biped.gait import nominal_decision
        from edagait_jax.sim.contact_match import matched_contact, nominal_contact

        base = nominal_contact(self.spec, self.gait)
        targets, qpos, _ = self.cycle(nominal_decision(self.spec, self.gait))
        mine = matched_contact(model, qpos, targets[0])
        return self.contact._replace(
            stiffness=self.contact.stiffness * mine.stiffness / base.stiffness,
            dissipation=self.contact.dissipation * mine.dissipation / base.dissipation)


def _contact_differs(base: mujoco.MjModel, model: mujoco.MjModel) -> bool:
    """Whether the colliding geoms of ``model`` have other contact parameters (``solref``,
    ``solimp``, ``margin``) than ``base``'s."""
    g = np.flatnonzero((base.geom_contype != 0) | (base.geom_conaffinity != 0))
    return any(not np.array_equal(getattr(base, f)[g], getattr(model, f)[g])
               for f in ("geom_solref", "geom_solimp", "geom_margin"))
