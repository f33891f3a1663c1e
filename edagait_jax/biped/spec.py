"""Dimensions, masses, limits and simulation settings of the Robo-Erectus sagittal biped.

Defaults are the paper's section VI: N_l = 7 links, L_h = 10 cm, L_0 = 4 cm, L_1 = L_2 = 8 cm,
L_3 = 20 cm, M_0 = 0.1 kg, M_1 = M_2 = 0.2 kg, M_3 = 1 kg, servos of 30 kg*cm = 2.94 N*m.

Choices the paper leaves open are fields here, each documented beside its default:

* ``total_mass``: the paper's link masses sum to 2.0 kg while it reports the robot weighing
  4.6 kg. ``None`` (default) keeps the paper's link masses; a number scales every link mass
  (and inertia) by ``total_mass / 2.0`` so that the model weighs that much.
  ``BipedSpec(total_mass=4.6)`` is the real robot's weight.
* ``foot_length`` / ``heel_length``: not given in the paper; 10 cm long with the ankle 4 cm in
  front of the heel, about the proportions of the Robo-Erectus foot.
* servo model: a MuJoCo ``position`` actuator, ``kp = 20 N*m/rad`` with the torque clipped to
  +-2.94 N*m, armature 2e-3 kg*m^2 (reflected rotor inertia of a hobby servo gearbox; it also keeps
  the explicit servo stable at 5 ms since the links themselves weigh only 1e-4 kg*m^2), joint
  damping 0.05 N*m*s/rad. ``kp`` and ``damping`` are given for the paper's 2.0 kg of links; with
  ``total_mass`` they scale by the same factor as the masses and inertias
  (``servo_scales_with_mass``, default on), so the servo loop keeps its stiffness relative to the
  load (the same natural frequency ``sqrt(kp / I)`` and tracking error under gravity) while the
  torque cap stays the real servo's 2.94 N*m. Measured: at 4.6 kg with the unscaled kp = 20 the
  nominal gait sags and falls within 2 steps; with kp = 46 it walks 100 steps (5.1 m), like the
  2.0 kg robot.
* simulation: timestep 5 ms, Newton solver with 2 iterations and 4 line-search steps, pyramidal
  friction cone, mu = 1.0. A native MuJoCo study of an open-loop gait with these dimensions walked
  with Newton 2/4 and CG 2/4 at 2 or 5 ms, fell with Newton 1/2 and degraded at 10 ms.
"""

from __future__ import annotations

import dataclasses
import math

ROBOT_WEIGHT = 4.6  # kg: Robo-Erectus as reported in section VI.
SERVO_TORQUE = 30.0 * 9.80665 / 100.0  # 30 kg*cm -> 2.942 N*m
# Implementations of the MJX API (BipedSpec.mjx_impl).
MJX_IMPLS = ("jax", "warp")


@dataclasses.dataclass(frozen=True)
class BipedSpec:
    """Geometry, inertia, limits and simulator settings of the 7-link planar biped.

    Lengths in metres, masses in kilograms, angles in radians, times in seconds.
    Joint angle conventions (all rotations in the sagittal x-z plane, x forward, z up):
    hip > 0 is flexion (thigh swings forward), knee > 0 is flexion (shank folds back),
    ankle > 0 is dorsiflexion (toes up). The torso pitch > 0 leans forward.
    """

    # Section VI dimensions.
    torso_length: float = 0.20  # L3
    thigh_length: float = 0.08  # L1
    shank_length: float = 0.08  # L2
    ankle_height: float = 0.04  # L0: ankle axis above the sole
    hip_width: float = 0.10  # Lh (only lateral placement; the model is planar)
    torso_mass: float = 1.0  # M3
    thigh_mass: float = 0.2  # M1
    shank_mass: float = 0.2  # M2
    foot_mass: float = 0.1  # M0
    total_mass: float | None = None  # None: paper's link masses (2.0 kg); else scale to this

    # Our choices (not in the paper).
    foot_length: float = 0.10
    heel_length: float = 0.04  # ankle axis to heel, along x
    foot_width: float = 0.06  # visual only
    torso_depth: float = 0.06  # torso extent along x, for its inertia
    contact_radius: float = 0.005  # heel and toe contact spheres
    # How deep the feet start in the floor (m). The first key pose is placed with its lowest
    # contact sphere this far below the floor, not exactly on it: at exactly zero the four
    # contact distances come out near +-1e-17 m and their sign is the rounding of each
    # backend's forward kinematics (native MuJoCo had all four active, MJX two), so the first
    # step's contact forces and the first ZMP sample differed between the backends. 10 um is
    # far inside the contacts' own penetration under load (about 0.36 mm with the first pose held
    # for 1 s) and makes the initial contact set defined: every foot contact starts active.
    initial_penetration: float = 1e-5

    # GC2: joint limits (lower, upper) in radians, for hip, knee, ankle.
    hip_range: tuple[float, float] = (-1.2, 1.2)
    knee_range: tuple[float, float] = (0.0, 2.2)
    ankle_range: tuple[float, float] = (-0.9, 0.9)
    # VC: joint speed limit, hobby servo 0.16 s / 60 deg.
    max_joint_speed: float = (math.pi / 3.0) / 0.16  # 6.54 rad/s

    # Servo.
    max_torque: float = SERVO_TORQUE  # 2.94 N*m
    kp: float = 20.0  # N*m/rad
    armature: float = 2e-3  # kg*m^2
    damping: float = 0.05  # N*m*s/rad
    servo_scales_with_mass: bool = True  # kp and damping scale with total_mass / 2.0

    # Simulator.
    timestep: float = 0.005
    solver: str = "Newton"  # "Newton" or "CG"
    iterations: int = 2
    ls_iterations: int = 4
    friction: float = 1.0
    # Joint-limit constraints in the simulator. The servo targets are always clipped to the
    # ranges (GC2 on the decision vector); False drops the limit rows from the constraint solver
    # (a faster MJX step) and relies on the servos to stay in range.
    joint_limits: bool = True
    # MJX only: the child-to-parent body sums of MJX's kinematic-tree scans (jax.ops.segment_sum,
    # a scatter-add) done as fixed-order sums of static rows (edagait_jax.sim.mjx.
    # fixed_order_sums). The scatter-add is what made repeated GPU evaluations differ; measured
    # on one H100 at P = 32,768, float64: repeats bit-identical at 1.02x the speed of the
    # scatter (the XLA flag --xla_gpu_deterministic_ops costs 0.49x). The same physics to
    # rounding. None (default): on a GPU only; a CPU's scatter-add is sequential, hence
    # deterministic already, and there MJX's own keeps a split rollout bit-identical to the
    # whole one (tests/test_segmented.py). True / False force it on / off.
    mjx_fixed_order_sums: bool | None = None
    # MJX only: which implementation runs the physics behind the MJX API. "jax" (default): MJX's
    # own JAX code (any precision). "warp": MuJoCo Warp (mujoco-mjx's impl="warp"; the optional
    # extra ``edagait_jax[warp]``, warp-lang): one kernel per pipeline stage over all rollouts of
    # a batch, on a CUDA GPU or Warp's CPU backend; float32 only (precision "auto" means
    # "highest" there; "float64" is refused). Native MuJoCo ignores it.
    mjx_impl: str = "jax"

    def __post_init__(self):
        positive = (
            "torso_length", "thigh_length", "shank_length", "ankle_height", "hip_width",
            "torso_mass", "thigh_mass", "shank_mass", "foot_mass", "foot_length",
            "foot_width", "torso_depth", "contact_radius", "max_joint_speed", "max_torque",
            "kp", "timestep",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"BipedSpec.{name} must be a finite number > 0, got {value!r}")
        for name in ("armature", "damping", "initial_penetration"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"BipedSpec.{name} must be >= 0, got {value!r}")
        if self.total_mass is not None and not (
            math.isfinite(self.total_mass) and self.total_mass > 0
        ):
            raise ValueError(f"BipedSpec.total_mass must be None or > 0, got {self.total_mass!r}")
        if not 0 < self.heel_length < self.foot_length:
            raise ValueError(
                f"BipedSpec.heel_length must lie in (0, foot_length={self.foot_length}), "
                f"got {self.heel_length!r}"
            )
        for name in ("hip_range", "knee_range", "ankle_range"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"BipedSpec.{name} must satisfy lower < upper, got {(lo, hi)}")
        if self.solver not in ("Newton", "CG"):
            raise ValueError(f"BipedSpec.solver must be 'Newton' or 'CG', got {self.solver!r}")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise ValueError("BipedSpec.iterations and ls_iterations must be >= 1")
        if self.mjx_impl not in MJX_IMPLS:
            raise ValueError(f"BipedSpec.mjx_impl must be one of {MJX_IMPLS}, got "
                             f"{self.mjx_impl!r}")
        if self.mjx_fixed_order_sums is not None and not isinstance(self.mjx_fixed_order_sums,
                                                                     bool):
            raise ValueError("BipedSpec.mjx_fixed_order_sums must be None, True or False, got "
                             f"{self.mjx_fixed_order_sums!r}")

    # Derived quantities.
    @property
    def mass_scale(self) -> float:
        """Factor applied to every link mass and inertia (1 with the paper's masses)."""
        paper = self.torso_mass + 2 * (self.thigh_mass + self.shank_mass + self.foot_mass)
        return 1.0 if self.total_mass is None else self.total_mass / paper

    @property
    def servo_kp(self) -> float:
        """Position gain of the servo model (N*m/rad): ``kp``, scaled with the masses."""
        return self.kp * (self.mass_scale if self.servo_scales_with_mass else 1.0)

    @property
    def servo_damping(self) -> float:
        """Joint damping of the servo model (N*m*s/rad), scaled like :attr:`servo_kp`."""
        return self.damping * (self.mass_scale if self.servo_scales_with_mass else 1.0)

    @property
    def link_masses(self) -> tuple[float, ...]:
        """Masses in link order: torso, thigh_l, shank_l, foot_l, thigh_r, shank_r, foot_r."""
        s = self.mass_scale
        leg = (self.thigh_mass * s, self.shank_mass * s, self.foot_mass * s)
        return (self.torso_mass * s, *leg, *leg)

    @property
    def mass(self) -> float:
        return sum(self.link_masses)

    @property
    def leg_length(self) -> float:
        """Hip axis to sole with the leg straight: L1 + L2 + L0."""
        return self.thigh_length + self.shank_length + self.ankle_height

    @property
    def joint_ranges(self) -> tuple[tuple[float, float], ...]:
        """Per-leg (hip, knee, ankle) ranges."""
        return (self.hip_range, self.knee_range, self.ankle_range)

    def replace(self, **changes) -> BipedSpec:
        return dataclasses.replace(self, **changes)


# Actuated joints in actuator order (left leg, then right leg).
JOINT_NAMES = ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")
# Link bodies in the order used for the ZMP sums (eqs. 9-10).
LINK_NAMES = ("torso", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")
