"""MJCF of the 7-link sagittal biped, generated from a :class:`BipedSpec`.

Kinematic tree (x forward, z up, every hinge about the y axis)::

    world --(slide x, slide z, hinge pitch)--> torso (frame at the hip axis)
        thigh_l --hip_l--> shank_l --knee_l--> foot_l --ankle_l
        thigh_r --hip_r--> shank_r --knee_r--> foot_r --ankle_r

Only the heel and toe spheres of each foot collide, and only with the floor: 4 sphere-plane
contacts at most, the fewest that still give a foot a support polygon (heel to toe). Each sphere
has a contact sensor (found, force, pos, normal, tangent; one contact each, so the MJX-supported
``reduce="maxforce"`` is exact), and each actuator an ``actuatorfrc`` sensor, so the native and MJX
backends read the same ``sensordata``.
"""

from __future__ import annotations

import functools

import mujoco

from edagait_jax.biped.spec import JOINT_NAMES, LINK_NAMES, BipedSpec

FOOT_POINTS = ("heel_l", "toe_l", "heel_r", "toe_r")
CONTACT_DATA = "found force pos normal tangent"
# Where each datum sits in one contact sensor's block of sensordata (CONTACT_DATA's order): the
# contact count, the force in the contact frame, the contact point, the frame's normal and tangent.
CONTACT_FIELDS = {"found": slice(0, 1), "force": slice(1, 4), "pos": slice(4, 7),
                  "normal": slice(7, 10), "tangent": slice(10, 13)}
CONTACT_SENSOR_DIM = 13


def _f(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def link_geometry(spec: BipedSpec) -> dict[str, dict]:
    """Per-link mass, centre of mass in the body frame (x, z) and inertia about y.

    The centre-of-mass offsets are what the kinematics module uses; the MJCF is built from the
    same numbers so the two cannot disagree.
    """
    s = spec.mass_scale
    l3, l1, l2, l0 = spec.torso_length, spec.thigh_length, spec.shank_length, spec.ankle_height
    fl, hl = spec.foot_length, spec.heel_length
    foot_com_x = fl / 2 - hl

    def rod(m, length, width):
        return m * (length**2 + width**2) / 12.0

    geo = {
        "torso": dict(mass=spec.torso_mass * s, com=(0.0, l3 / 2),
                      iyy=rod(spec.torso_mass * s, l3, spec.torso_depth)),
        "thigh": dict(mass=spec.thigh_mass * s, com=(0.0, -l1 / 2),
                      iyy=rod(spec.thigh_mass * s, l1, 0.02)),
        "shank": dict(mass=spec.shank_mass * s, com=(0.0, -l2 / 2),
                      iyy=rod(spec.shank_mass * s, l2, 0.02)),
        "foot": dict(mass=spec.foot_mass * s, com=(foot_com_x, -l0 / 2),
                     iyy=rod(spec.foot_mass * s, fl, l0)),
    }
    return geo


def foot_contact_points(spec: BipedSpec) -> tuple[tuple[float, float], tuple[float, float]]:
    """Centres (x, z) of the heel and toe spheres in the foot (ankle) frame."""
    r = spec.contact_radius
    z = -spec.ankle_height + r
    return (-spec.heel_length + r, z), (spec.foot_length - spec.heel_length - r, z)


def build_mjcf(spec: BipedSpec = BipedSpec()) -> str:
    """Return the MJCF XML string of the biped described by ``spec``."""
    geo = link_geometry(spec)
    l3, l1, l2 = spec.torso_length, spec.thigh_length, spec.shank_length
    l0, fw = spec.ankle_height, spec.foot_width
    r = spec.contact_radius
    (hx, hz), (tx, tz) = foot_contact_points(spec)
    ranges = dict(hip=spec.hip_range, knee=spec.knee_range, ankle=spec.ankle_range)
    # Hip and ankle about -y so that flexion / dorsiflexion are positive; knee about +y.
    axes = dict(hip="0 -1 0", knee="0 1 0", ankle="0 -1 0")

    def inertial(name):
        g = geo[name]
        iyy = g["iyy"]
        # Planar model: only Iyy matters; Ixx, Izz are set to the same order to stay valid.
        return (f'<inertial pos="{_f(g["com"][0], 0, g["com"][1])}" mass="{g["mass"]:.6g}" '
                f'diaginertia="{_f(iyy, iyy, iyy)}"/>')

    legs = []
    for side, y in (("l", spec.hip_width / 2), ("r", -spec.hip_width / 2)):
        rgba = "0.2 0.5 0.9 1" if side == "l" else "0.9 0.4 0.2 1"
        foot_box_x = spec.foot_length / 2 - spec.heel_length
        legs.append(f"""
      <body name="thigh_{side}" pos="0 {y:.6g} 0">
        <joint name="hip_{side}" axis="{axes['hip']}" range="{_f(*ranges['hip'])}"/>
        {inertial('thigh')}
        <geom class="visual" type="capsule" fromto="0 0 0 0 0 {-l1:.6g}" size="0.01" rgba="{rgba}"/>
        <body name="shank_{side}" pos="0 0 {-l1:.6g}">
          <joint name="knee_{side}" axis="{axes['knee']}" range="{_f(*ranges['knee'])}"/>
          {inertial('shank')}
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 {-l2:.6g}" size="0.009"
                rgba="{rgba}"/>
          <body name="foot_{side}" pos="0 0 {-l2:.6g}">
            <joint name="ankle_{side}" axis="{axes['ankle']}" range="{_f(*ranges['ankle'])}"/>
            {inertial('foot')}
            <geom class="visual" type="box" pos="{_f(foot_box_x, 0, -l0 + 0.004)}"
                  size="{_f(spec.foot_length / 2, fw / 2, 0.004)}" rgba="{rgba}"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 {-l0 + 0.008:.6g}"
                  size="0.006" rgba="{rgba}"/>
            <geom name="heel_{side}" class="contact" pos="{_f(hx, 0, hz)}" size="{r:.6g}"/>
            <geom name="toe_{side}" class="contact" pos="{_f(tx, 0, tz)}" size="{r:.6g}"/>
          </body>
        </body>
      </body>""")

    actuators = "\n".join(
        f'    <position name="{j}" joint="{j}" kp="{spec.servo_kp:.6g}" '
        f'forcerange="{_f(-spec.max_torque, spec.max_torque)}" '
        f'ctrlrange="{_f(*ranges[j[:-2]])}"/>'
        for j in JOINT_NAMES
    )
    contact_sensors = "\n".join(
        f'    <contact name="{p}" geom1="{p}" geom2="floor" num="1" data="{CONTACT_DATA}" '
        f'reduce="maxforce"/>'
        for p in FOOT_POINTS
    )
    torque_sensors = "\n".join(f'    <actuatorfrc name="tau_{j}" actuator="{j}"/>'
                               for j in JOINT_NAMES)
    return f"""<mujoco model="robo_erectus_sagittal">
  <!-- Generated by edagait_jax.biped.model from BipedSpec; angles in radians. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{spec.timestep:.6g}" solver="{spec.solver}" iterations="{spec.iterations}"
          ls_iterations="{spec.ls_iterations}" cone="pyramidal" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <joint type="hinge" damping="{spec.servo_damping:.6g}" armature="{spec.armature:.6g}"
           limited="{'true' if spec.joint_limits else 'false'}"/>
    <geom contype="0" conaffinity="0" condim="3" friction="{spec.friction:.6g} 0.005 0.0001"/>
    <default class="visual"><geom contype="0" conaffinity="0" group="1" mass="0"/></default>
    <default class="contact"><geom type="sphere" contype="1" conaffinity="0" group="3"
                                   rgba="0.1 0.1 0.1 1" mass="0"/></default>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -2"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="0" conaffinity="1"
          rgba="0.85 0.85 0.8 1"/>
    <body name="torso" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false" damping="0" armature="0"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false" damping="0" armature="0"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" limited="false" damping="0"
             armature="0"/>
      {inertial('torso')}
      <geom class="visual" type="box" pos="{_f(0, 0, l3 / 2)}"
            size="{_f(spec.torso_depth / 2, spec.hip_width / 2, l3 / 2)}" rgba="0.6 0.6 0.65 1"/>
      <site name="imu" pos="0 0 {l3 / 2:.6g}"/>{''.join(legs)}
    </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>
  <sensor>
{contact_sensors}
{torque_sensors}
  </sensor>
</mujoco>
"""


@functools.lru_cache(maxsize=16)
def load_model(spec: BipedSpec = BipedSpec()) -> mujoco.MjModel:
    """Compile the spec's MJCF into a native ``MjModel`` (cached per spec)."""
    return mujoco.MjModel.from_xml_string(build_mjcf(spec))


def sensor_layout(model: mujoco.MjModel) -> dict[str, slice]:
    """Name -> slice of ``sensordata`` for every sensor of the model."""
    out = {}
    for i in range(model.nsensor):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)
        adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
        out[name] = slice(adr, adr + dim)
    return out


def check_model(model: mujoco.MjModel) -> None:
    """Sanity checks that catch a mis-generated model (raise ``ValueError``)."""
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu)]
    if tuple(names) != JOINT_NAMES:
        raise ValueError(f"actuator order {names} != {JOINT_NAMES}")
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, model.nbody)]
    if model.nq != 9 or model.nv != 9:
        raise ValueError(f"expected nq = nv = 9, got {model.nq}, {model.nv}")
    if tuple(bodies) != LINK_NAMES:
        raise ValueError(f"body order {bodies} != {LINK_NAMES}")
