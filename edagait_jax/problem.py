"""The biped gait problem: decision vectors ``[P, D]`` -> simulated trajectories -> eq. 12.

>>> problem = BipedProblem()                      # backend "auto": native on CPU, MJX on GPU
>>> fitness, metrics = problem.evaluate(x)        # x [P, 18]; fitness [P], metrics: dict of [P]

A problem is a simulator, the per-gait metrics and the normalization reference:

* ``problem.simulator``: a :class:`~edagait_jax.sim.base.Simulator` (MJX or native MuJoCo), which
  owns padding, chunking and devices;
* ``problem.gait_metrics``: ``metrics(decision [D], traj) -> dict`` of one gait
  (:func:`edagait_jax.objective.metrics.make_metrics_fn`), the same JAX code for both backends,
  handed to the simulator, so that MJX runs rollout, trajectory and metrics as one jitted
  program;
* ``problem.reference``: ``(f_ref, g_ref)`` of eq. 12's normalization, the nominal gait's.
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
from edagait_jax.objective.cost import ObjectiveConfig, combine
from edagait_jax.objective.metrics import (
    CONSTRAINT_NAMES,
    METRIC_NAMES,
    make_fallen_fn,
    make_metrics_fn,
)
from edagait_jax.sim import backends
from edagait_jax.sim.base import Simulator
from edagait_jax.sim.controls import sample_times
from edagait_jax.sim.mjx import make_mjx_rollout
from edagait_jax.sim.native import NativeSimulator
from edagait_jax.sim.precision import check_precision, resolve_precision
from edagait_jax.sim.trajectory import Trajectory, make_trajectory_fn

__all__ = [
    "CONSTRAINT_NAMES", "METRIC_NAMES", "BipedProblem", "NominalGaitError",
    "make_metrics_fn", "make_simulator", "sample_times",
]



class NominalGaitError(ConfigError):
    """The nominal gait cannot serve as the normalization reference (it is infeasible)."""


def resolve_backend(backend: str) -> str:
    """The registered backend's name of ``backend``; ``"auto"`` -> ``"mujoco"`` (native) on a
    CPU, ``"mjx"`` on an accelerator (:func:`edagait_jax.sim.backends.resolve`)."""
    return backends.resolve(backend).name


def make_simulator(backend: str, spec: BipedSpec, gait: GaitConfig, *, precision: str = "auto",
                   chunk_size: int | None = 32768, shard: bool = True, segments: int = 1,
                   objective: ObjectiveConfig | None = None) -> Simulator:
    """The :class:`~edagait_jax.sim.base.Simulator` of a registered backend
    (:data:`edagait_jax.sim.backends.REGISTRY`), built from these options as one
    :class:`~edagait_jax.sim.backends.SimOptions`.

    ``segments > 1`` (a backend with the segmented evaluation: MJX) drops the gaits that fell by
    ``objective``'s fall test (:class:`~edagait_jax.sim.segmented.SegmentedMjxSimulator`).
    """
    if not (isinstance(segments, int) and segments >= 1):
        raise ValueError(f"segments must be an int >= 1, got {segments!r}")
    down = make_fallen_fn(objective or ObjectiveConfig())
    fallen = lambda qpos, h0: jnp.any(down(qpos[:, 1], qpos[:, 2], h0))
    options = backends.SimOptions(precision=precision, chunk_size=chunk_size, shard=shard,
                                  segments=segments, fallen=fallen)
    return backends.resolve(backend).make(spec, gait, options)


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
      segments: MJX only: simulate the horizon in this many pieces and carry on only the gaits
        still standing after each (:mod:`edagait_jax.sim.segmented`; ``1``, the default, is one
        lockstep rollout). Costs of gaits that never fall are unchanged; a gait that fell keeps
        an infeasible cost led by its exact fall time. One device.
    """

    spec: BipedSpec = dataclasses.field(default_factory=BipedSpec)
    gait: GaitConfig = dataclasses.field(default_factory=GaitConfig)
    objective: ObjectiveConfig = dataclasses.field(default_factory=ObjectiveConfig)
    backend: str = "auto"
    reference: tuple[float, float] | None = None
    chunk_size: int | None = 32768
    shard: bool = True
    precision: str = "auto"
    segments: int = 1

    def __post_init__(self):
        self.precision = resolve_precision(check_precision(self.precision), self.spec.mjx_impl)
        if self.chunk_size is not None and not (
            isinstance(self.chunk_size, int) and self.chunk_size >= 1
        ):
            raise ValueError(f"chunk_size must be None or an int >= 1, got {self.chunk_size!r}")
        self.backend = resolve_backend(self.backend)  # ValueError naming the registered ones
        self.lower, self.upper = decision_bounds(self.spec)
        # metrics(decision [D], traj) of one gait (objective/metrics.py), the same JAX code for
        # both backends, handed to the simulator as its per_gait function.
        self.gait_metrics: Callable = make_metrics_fn(self.spec, self.gait, self.objective)
        self.simulator: Simulator = make_simulator(
            self.backend, self.spec, self.gait, precision=self.precision,
            chunk_size=self.chunk_size, shard=self.shard, segments=self.segments,
            objective=self.objective)

    # Static facts (class constants, not constructor arguments) -------------------------------
    num_dims: ClassVar[int] = NUM_DIMS
    decision_names: ClassVar[tuple[str, ...]] = DECISION_NAMES
    takes_best_so_far: ClassVar[bool] = False

    # The objective contract of the loop (edagait_jax.loop.DeclaredObjective) ------------
    @property
    def host(self) -> bool:
        """Whether :meth:`evaluate` runs on the host (native MuJoCo) rather than traced (MJX):
        the backend's own fact (:class:`~edagait_jax.sim.backends.Backend`)."""
        return backends.resolve(self.backend).host

    def prepare(self, population_size: int = 1) -> None:
        """Computes the normalization reference of eq. 12 (:meth:`ensure_reference`) now, with
        a batch of ``population_size`` (the compiled shape the search will use)."""
        self.ensure_reference(population_size)

    def __call__(self, decisions, beta_f=None):
        """:meth:`evaluate`: a problem is itself an objective of :func:`edagait_jax.optimize`."""
        return self.evaluate(decisions, beta_f)

    @property
    def mjcf(self) -> str:
        return build_mjcf(self.spec)

    def nominal(self) -> np.ndarray:
        """The IK nominal gait ``[D]``."""
        return nominal_decision(self.spec, self.gait)

    # Evaluation -----------------------------------------------------------------------------
    def trajectory_fn(self) -> Callable:
        """``trajectory(decision [D]) -> Trajectory`` simulated by MJX (JAX; vmap-able).

        With precision ``"float64"``, jit and call it inside
        :func:`edagait_jax.sim.precision.x64_scope`.
        """
        traced = self.simulator.traced_trajectory()
        if traced is not None:  # MJX's own lockstep rollout
            return traced
        rollout = make_mjx_rollout(self.spec, self.gait, self.precision)
        to_traj = make_trajectory_fn(self.spec, load_model(self.spec))
        return lambda decision: to_traj(rollout(decision))

    def metrics_fn(self) -> Callable:
        """``metrics(decisions [P, D]) -> dict of [P]``: pure JAX through MJX (un-jitted)."""
        trajectory = self.trajectory_fn()
        return jax.vmap(lambda d: self.gait_metrics(d, trajectory(d)))

    def trajectories(self, decisions) -> Trajectory:
        """Simulate ``decisions [P, D]`` with this problem's backend; a batched Trajectory."""
        return self.simulator.trajectories(decisions)

    def native_trajectories(self, decisions) -> Trajectory:
        """Simulate ``decisions [P, D]`` with native MuJoCo; return a batched Trajectory.

        :meth:`trajectories` on a ``backend="mujoco"`` problem; on another backend a native
        simulator is built for this call.
        """
        sim = self.simulator
        if not sim.native_mujoco:
            sim = NativeSimulator(self.spec, self.gait)
        return sim.trajectories(decisions)

    def raw_metrics(self, decisions, robots=None) -> dict[str, jax.Array]:
        """Simulate ``decisions [P, D]``; return the un-normalized metrics, dict of ``[P]``
        (``[P, M]`` on M ``robots``, :class:`~edagait_jax.robots.Robots`)."""
        x = jnp.asarray(decisions, jnp.float32)
        if x.ndim != 2 or x.shape[1] != self.num_dims:
            raise ValueError(f"decisions must have shape [P, {self.num_dims}], got {x.shape}")
        if robots is not None:
            return self.simulator.evaluate(np.asarray(x), self.gait_metrics, robots)
        return self.simulator.evaluate(x, self.gait_metrics)

    def reset_compiled(self):
        """Forget compiled evaluators and padded shapes (the next call compiles for its P)."""
        self.simulator.reset()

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
