"""The biped gait problem: decision vectors ``[P, D]`` -> simulated trajectories -> eq. 12.

>>> problem = BipedProblem()                      # paper's robot, MJX backend
>>> fitness, metrics = problem.evaluate(x)        # x [P, 18]; fitness [P], metrics: dict of [P]

The metrics function (ZMP, constraints, eq. 12) is one piece of JAX code; only the rollout
(:mod:`edagait_jax.sim`) depends on the backend.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import (
    DECISION_NAMES,
    NUM_DIMS,
    GaitConfig,
    decision_bounds,
    nominal_decision,
)
from edagait_jax.biped.model import build_mjcf, load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.config import ConfigError
from edagait_jax.objective import constraints as C
from edagait_jax.objective.cost import UNSTABLE_VIOLATION, ObjectiveConfig, combine
from edagait_jax.objective.zmp import (
    GRAVITY,
    centre_of_pressure,
    contact_support,
    link_mass_inertia,
    stable_region,
    support_schedule,
    zmp_x,
)
from edagait_jax.sim.mjx import control_times, make_controls_fn, make_mjx_rollout
from edagait_jax.sim.native import NativeRollout
from edagait_jax.sim.precision import check_precision, resolve_precision, x64_scope
from edagait_jax.sim.trajectory import Trajectory, make_trajectory_fn

BACKENDS = ("auto", "mjx", "mujoco")
# The violation measures that add up to ``violation`` (each >= 0; 0 = satisfied).
CONSTRAINT_NAMES = ("gc1", "gc2", "vc", "zc", "scuff", "fall", "progress", "unstable")
METRIC_NAMES = (
    "cost_raw", "zmp_dev", "torque", "violation", "gc1", "gc2", "vc", "zc", "scuff", "fall",
    "progress",
    "steps_walked", "distance", "fc1", "fc2", "zmp_cop_gap", "unstable",
)


class NominalGaitError(ConfigError):
    """The nominal gait cannot serve as the normalization reference (it is infeasible)."""


def sample_times(spec: BipedSpec, gait: GaitConfig) -> np.ndarray:
    return control_times(spec, gait)[:: gait.sample_stride(spec.timestep)]


def make_metrics_fn(spec: BipedSpec, gait: GaitConfig, objective: ObjectiveConfig):
    """``metrics(decision [D], traj: Trajectory) -> dict[str, scalar]`` for one gait."""
    masses, inertias = (jnp.asarray(a, jnp.float32) for a in link_mass_inertia(spec))
    times = sample_times(spec, gait)
    sched = support_schedule(gait, times)
    single = jnp.asarray(sched.single)
    stance_right = jnp.asarray(sched.stance_right)
    step_index = jnp.asarray(sched.step_index)
    lower, upper = (jnp.asarray(b, jnp.float32) for b in decision_bounds(spec))
    gc1_fn = C.make_key_pose_gc1(spec, gait, objective.min_step_ratio, objective.gc1_floor_slack)
    # Mid-swing samples (scheduled single support, away from toe-off and touch-down by
    # scuff_guard of the swing phase) and which leg swings (the left one in even steps).
    swing_time = gait.t_a + gait.t_b
    tau = times - sched.step_index * gait.step_time
    guard = objective.scuff_guard * swing_time
    mid_swing = jnp.asarray(sched.single & (tau >= guard - 1e-9)
                            & (tau <= swing_time - guard + 1e-9))
    swing_left = stance_right
    nominal_distance = gait.num_steps * gait.step_length
    r = spec.contact_radius
    weight = float(np.sum(masses)) * GRAVITY
    n = times.shape[0]
    o = objective

    def metrics(decision, traj: Trajectory):
        zmp, den = jax.vmap(lambda c, a, th: zmp_x(masses, inertias, c, a, th))(
            traj.com, traj.com_acc, traj.theta_acc)
        cop, fz = centre_of_pressure(traj.contact_force, traj.contact_pos)
        lo, hi = jax.vmap(lambda p, s, sr: stable_region(p, r, s, sr))(
            traj.foot_points, single, stance_right)
        zmp = jnp.clip(jnp.where(jnp.isfinite(zmp), zmp, 1e3), -1e3, 1e3)
        desired = 0.5 * (lo + hi)
        dev = jnp.clip(zmp - desired, -1.0, 1.0)
        f = 0.5 * dev**2  # f_i of eq. 12
        g = jnp.sum(jnp.abs(traj.torque), axis=-1)  # g_i of eq. 12
        if o.zc_support == "contact":  # eq. 11 against the feet actually on the floor
            s_lo, s_hi, s_ok = jax.vmap(lambda p, c: contact_support(p, c, r))(
                traj.foot_points, traj.contact_found)
        else:  # the support the phase schedule plans
            s_lo, s_hi, s_ok = lo, hi, jnp.ones_like(single)
        zc = C.zc_violation(zmp, s_lo, s_hi, s_ok, o.zc_margin)
        scuff = C.scuff_share(traj.contact_found, swing_left, mid_swing)
        h0 = traj.torso_height[0]
        down = ((traj.torso_height < o.fall_height_ratio * h0)
                | (jnp.abs(traj.torso_pitch) > o.fall_pitch)
                | ~jnp.isfinite(traj.torso_height))
        first = jnp.where(jnp.any(down), jnp.argmax(down), n)
        fall = (n - first) / n  # share of the rollout spent fallen
        steps_walked = jnp.where(jnp.any(down), step_index[jnp.minimum(first, n - 1)],
                                 gait.num_steps)
        vc = C.vc_violation(traj.qvel[:, 3:], spec.max_joint_speed)
        clipped = jnp.clip(jnp.nan_to_num(decision), lower, upper)
        gc1 = gc1_fn(clipped)
        gc2 = C.gc2_violation(decision, lower, upper)
        distance = traj.qpos[-1, 0] - traj.qpos[0, 0]
        progress = jnp.maximum(0.0, o.min_progress_ratio * nominal_distance - distance) / (
            gait.step_length)
        violation = (o.w_gc1 * gc1 + o.w_gc2 * gc2 + o.w_vc * vc + o.w_zc * zc
                     + o.w_fall * fall + o.w_progress * progress + o.w_scuff * scuff
                     + UNSTABLE_VIOLATION * traj.unstable)
        violation = jnp.where(jnp.isfinite(violation), violation, UNSTABLE_VIOLATION)
        fc1 = jnp.mean(C.fc1_residual(masses, traj.com_acc, traj.contact_force, GRAVITY)) / weight
        ds = ~single
        fc2 = jnp.sum(jnp.where(ds, C.fc2_internal_force(traj.contact_force), 0.0)) / jnp.maximum(
            jnp.sum(ds), 1)
        loaded = fz > 0.2 * weight
        gap = jnp.sum(jnp.where(loaded, jnp.abs(zmp - cop), 0.0)) / jnp.maximum(jnp.sum(loaded), 1)
        out = dict(
            zmp_dev=jnp.mean(f), torque=jnp.mean(g), violation=violation, gc1=gc1, gc2=gc2,
            vc=vc, zc=zc, scuff=scuff, fall=fall, steps_walked=steps_walked.astype(jnp.float32),
            progress=progress, distance=distance, fc1=fc1, fc2=fc2, zmp_cop_gap=gap,
            unstable=traj.unstable.astype(jnp.float32),
        )
        return {k: jnp.where(jnp.isfinite(v), v, 1e3).astype(jnp.float32) for k, v in out.items()}

    return metrics


@dataclasses.dataclass
class BipedProblem:
    """Gait optimization of the sagittal Robo-Erectus biped.

    Args:
      spec: robot dimensions, masses, servo and simulator settings.
      gait: timing, nominal geometry, number of steps simulated, sample poses s_n.
      objective: eq. 12 weights and constraint tolerances.
      backend: ``"mjx"`` (MJX, vmap + ``lax.scan``; the choice on GPUs), ``"mujoco"`` (native
        MuJoCo through ``mujoco.rollout`` on every CPU thread; the choice on CPUs) or ``"auto"``
        (``"mujoco"`` when JAX's default device is a CPU, else ``"mjx"``).
      reference: ``(f_ref, g_ref)`` of the normalization N; ``None`` computes them from the
        nominal gait on first use, so that the nominal gait costs ``beta_f + beta_g = 1``.
      chunk_size: MJX evaluates at most this many gaits at once and loops (``lax.map``) over
        chunks, so memory stays bounded whatever P (about 40 kB of device memory per gait in a
        chunk); ``None`` evaluates the whole population in one vmap.
      shard: with several devices (all of every process under ``jax.distributed``), split the
        population over all of them (a 1-D ``Mesh`` named ``"pop"``; decisions and metrics
        sharded, everything else replicated).
      precision: MJX numerics, scoped to the evaluation (:mod:`edagait_jax.sim.precision`):
        ``"auto"`` (default: ``"float64"`` on a GPU, ``"highest"`` on a CPU, the settings
        measured to rank gaits like native MuJoCo there; resolved here), ``"highest"`` (float32,
        full-precision matmuls; no TF32 on GPUs), ``"default"`` (JAX's default matmul precision:
        TF32 on Ampere/Hopper, faster, ranks gaits less like native MuJoCo) or ``"float64"`` (MJX
        in double precision). The native backend ignores it.
    """

    spec: BipedSpec = dataclasses.field(default_factory=BipedSpec)
    gait: GaitConfig = dataclasses.field(default_factory=GaitConfig)
    objective: ObjectiveConfig = dataclasses.field(default_factory=ObjectiveConfig)
    backend: str = "auto"
    reference: tuple[float, float] | None = None
    chunk_size: int | None = 32768
    shard: bool = True
    precision: str = "auto"

    def __post_init__(self):
        self.precision = resolve_precision(check_precision(self.precision))
        if self.chunk_size is not None and not (
            isinstance(self.chunk_size, int) and self.chunk_size >= 1
        ):
            raise ValueError(f"chunk_size must be None or an int >= 1, got {self.chunk_size!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend == "auto":
            self.backend = "mujoco" if jax.default_backend() == "cpu" else "mjx"
        self.lower, self.upper = decision_bounds(self.spec)
        self._metrics = make_metrics_fn(self.spec, self.gait, self.objective)
        self._batched: Callable | None = None
        self._native = None

    # Static facts (class constants, not constructor arguments) -------------------------------
    num_dims: ClassVar[int] = NUM_DIMS
    decision_names: ClassVar[tuple[str, ...]] = DECISION_NAMES

    @property
    def mjcf(self) -> str:
        return build_mjcf(self.spec)

    def nominal(self) -> np.ndarray:
        """The IK nominal gait ``[D]``."""
        return nominal_decision(self.spec, self.gait)

    def _clip(self, decision):
        lower, upper = jnp.asarray(self.lower), jnp.asarray(self.upper)
        return jnp.clip(jnp.nan_to_num(decision, nan=0.0), lower, upper).astype(jnp.float32)

    # Evaluation -----------------------------------------------------------------------------
    def trajectory_fn(self) -> Callable:
        """``trajectory(decision [D]) -> Trajectory`` simulated by MJX (JAX; vmap-able)."""
        rollout = make_mjx_rollout(self.spec, self.gait, self.precision)
        to_traj = make_trajectory_fn(self.spec, load_model(self.spec))
        return lambda decision: to_traj(rollout(self._clip(decision)))

    def metrics_fn(self) -> Callable:
        """``metrics(decisions [P, D]) -> dict of [P]``: pure JAX through MJX (un-jitted)."""
        trajectory = self.trajectory_fn()
        return jax.vmap(lambda d: self._metrics(d, trajectory(d)))

    def native_trajectories(self, decisions):
        """Simulate ``decisions [P, D]`` with native MuJoCo; return a batched Trajectory."""
        _, _, traj, p = self._native_pipeline(decisions)
        return jax.tree.map(lambda a: a[:p], traj)

    def _native_pipeline(self, decisions):
        if self._native is None:
            controls = make_controls_fn(self.spec, self.gait)
            to_traj = make_trajectory_fn(self.spec, load_model(self.spec))
            self._native = dict(
                rollout=NativeRollout(self.spec, self.gait),
                prepare=jax.jit(jax.vmap(lambda d: controls(self._clip(d)))),
                to_traj=jax.jit(jax.vmap(to_traj)),
                metrics=jax.jit(jax.vmap(self._metrics)),
            )
        nat = self._native
        x = jnp.asarray(decisions, jnp.float32)
        # A smaller batch than one already compiled is padded up to it (a few extra rollouts
        # cost far less than compiling the JAX pre/post-processing again for a new shape).
        p = x.shape[0]
        batch = max(p, nat.get("batch", 0))
        nat["batch"] = batch
        if batch > p:
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (batch - p, x.shape[1]))])
        ctrl, qpos, qvel = nat["prepare"](x)
        samples = nat["rollout"](np.asarray(ctrl), np.asarray(qpos), np.asarray(qvel))
        traj = nat["to_traj"](samples)
        return nat, x, traj, p

    def raw_metrics(self, decisions) -> dict[str, jax.Array]:
        """Simulate ``decisions [P, D]``; return the un-normalized metrics, dict of ``[P]``."""
        x = jnp.asarray(decisions, jnp.float32)
        if x.ndim != 2 or x.shape[1] != self.num_dims:
            raise ValueError(f"decisions must have shape [P, {self.num_dims}], got {x.shape}")
        if self.backend == "mujoco":
            nat, x, traj, p = self._native_pipeline(x)
            return {k: v[:p] for k, v in nat["metrics"](x, traj).items()}
        return self._mjx_metrics(x)

    def reset_compiled(self):
        """Forget compiled evaluators and padded shapes (the next call compiles for its P)."""
        self._batched = None
        self._native = None
        self._chunk_compiled = 0

    def _devices(self):
        # All devices of all processes (jax.distributed): the same list as local_devices() on
        # one host.
        devices = jax.devices() if self.shard else jax.local_devices()
        return devices if (self.shard and len(devices) > 1) else devices[:1]

    def _mjx_metrics(self, x):
        """Chunked (``lax.map``) and, with several devices, sharded MJX evaluation."""
        p, d = x.shape
        devices = self._devices()
        ndev = len(devices)
        chunk = p if self.chunk_size is None else min(self.chunk_size, p)
        chunk = -(-chunk // ndev) * ndev  # a multiple of the device count
        # Reuse the compiled chunk shape for smaller populations (pad instead of recompiling).
        chunk = max(chunk, min(getattr(self, "_chunk_compiled", 0), self.chunk_size or 1 << 62))
        self._chunk_compiled = chunk
        n = -(-p // chunk)
        pad = n * chunk - p
        if pad:  # pad with copies of the last gait; their results are dropped
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad, d))])
        xs = x.reshape(n, chunk, d)
        if ndev > 1:
            mesh = jax.sharding.Mesh(np.asarray(devices), ("pop",))
            xs = jax.device_put(xs, jax.sharding.NamedSharding(
                mesh, jax.sharding.PartitionSpec(None, "pop")))
        if self._batched is None:
            batched = self.metrics_fn()
            kwargs = {}
            if jax.process_count() > 1:  # gather the few kB of metrics onto every host
                mesh = jax.sharding.Mesh(np.asarray(devices), ("pop",))
                kwargs["out_shardings"] = jax.sharding.NamedSharding(
                    mesh, jax.sharding.PartitionSpec())
            self._batched = jax.jit(lambda xs: jax.lax.map(batched, xs), **kwargs)
        with x64_scope(self.precision):  # float64: traced and run with 64-bit types, then reset
            out = self._batched(xs)
        return {k: v.reshape(n * chunk)[:p] for k, v in out.items()}

    def ensure_reference(self, population_size: int = 1) -> tuple[float, float]:
        """``(f_ref, g_ref)``: the nominal gait's mean ZMP deviation and torque (cached)."""
        if self.reference is None:
            x = np.tile(self.nominal(), (population_size, 1))
            m = self.raw_metrics(x)
            f_ref, g_ref = float(m["zmp_dev"][0]), float(m["torque"][0])
            violation = float(m["violation"][0])
            if not violation <= 0.0:
                parts = ", ".join(f"{k} {float(m[k][0]):.3g}" for k in CONSTRAINT_NAMES
                                  if float(m[k][0]) > 0)
                raise NominalGaitError(
                    f"the nominal gait of this robot is infeasible (violation {violation:.3g}: "
                    f"{parts}; it walks {float(m['steps_walked'][0]):.0f} of "
                    f"{self.gait.num_steps} steps), so it cannot be the reference that eq. 12 "
                    f"is normalized by; change the robot or the gait (e.g. spec.kp, "
                    f"gait.hip_height) until it walks")
            if not (f_ref > 0 and g_ref > 0):
                raise NominalGaitError(
                    f"nominal gait gave degenerate references {f_ref}, {g_ref}")
            self.reference = (f_ref, g_ref)
        return self.reference

    def cost(self, metrics, beta_f=None):
        """Eq. 12 with the feasibility-first rule from raw metrics (traced ``beta_f`` allowed)."""
        f_ref, g_ref = self.ensure_reference()
        bf = self.objective.beta_f if beta_f is None else beta_f
        fitness, c = jax.vmap(lambda z, t, v: combine(z, t, v, bf, f_ref, g_ref))(
            metrics["zmp_dev"], metrics["torque"], metrics["violation"])
        return fitness, c

    def evaluate(self, decisions, beta_f=None):
        """``decisions [P, D]`` -> ``(fitness [P], metrics dict of [P])``; lower is better."""
        x = jnp.asarray(decisions, jnp.float32)
        if self.reference is None and x.ndim == 2:
            self.ensure_reference(x.shape[0])
        m = self.raw_metrics(x)
        fitness, c = self.cost(m, beta_f)
        m = dict(m, cost_raw=c)
        return fitness, m
