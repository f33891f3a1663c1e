"""Native MuJoCo backend: ``mujoco.rollout`` on all CPU threads.

The servo targets and the initial state come from the same JAX functions as the MJX backend
(:mod:`edagait_jax.sim.controls`); the rollout runs in double precision in MuJoCo's C engine, one
thread per core; the recorded states and sensors are cut down to the sample poses and handed to
the shared JAX trajectory and metrics code (:class:`NativeSimulator`).

Divergence: MuJoCo resets a simulation whose accelerations blow up ("Nan, Inf or huge value in
QACC") and carries on from the reset state, which would look like a robot standing still. A reset
sets the simulation time back to 0, so a rollout whose recorded time does not advance by exactly
one timestep per step (or holds a non-finite value) is flagged ``unstable`` and scored as failed.
(``mujoco.rollout`` also stops advancing a rollout once it diverges, so its recorded time stalls.)
``NativeRollout.last_unstable`` counts those rollouts. MuJoCo's own per-``MjData`` warning
counters are no use here: the rollout resets each ``MjData`` before every rollout it runs on it
(clearing ``warning``), so after a batch they reflect at most the last rollout of each thread.
"""

from __future__ import annotations

import os
import weakref
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.robots import (
    Robots,
    perturbed_model,
    push_schedule,
    push_xfrc,
    servo_targets,
)
from edagait_jax.sim.base import Simulator, pad_rows
from edagait_jax.sim.controls import make_controls_fn
from edagait_jax.sim.trajectory import Samples, Trajectory, make_trajectory_fn, with_push

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
# The control vector of a rollout with external forces: ctrl, then every body's xfrc_applied
# (mj_setState writes the components of a spec in this order).
CONTROL_XFRC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)


def default_threads() -> int:
    """Threads of the native rollouts: ``$EDAGAIT_THREADS`` when set (e.g. several runs side by
    side on one machine, each with its share of the cores), else every CPU core."""
    text = os.environ.get("EDAGAIT_THREADS", "").strip()
    if text:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"EDAGAIT_THREADS must be an integer >= 1, got {text!r}")
        return n
    return os.cpu_count() or 1


class NativeRollout:
    """Batched native rollouts of servo-target sequences.

    Args:
      spec: the biped (its model is compiled once here).
      gait: gives the number of control steps and the sample stride.
      num_threads: worker threads (default: :func:`default_threads`, every CPU core).
    """

    def __init__(self, spec: BipedSpec, gait: GaitConfig, num_threads: int | None = None):
        self.model = load_model(spec)
        self.dt = spec.timestep
        self.stride = gait.sample_stride(self.dt)
        self.num_threads = num_threads or default_threads()
        self.datas = [mujoco.MjData(self.model) for _ in range(self.num_threads)]
        # A thread pool kept for this instance's life (mujoco.rollout.Rollout): the same
        # rollouts, bit for bit, as a pool made per call, and cheaper (docs/benchmarks.md).
        self._pool = mj_rollout.Rollout(nthread=self.num_threads)
        weakref.finalize(self, self._pool.close)
        self.nstate = mujoco.mj_stateSize(self.model, STATE_SPEC)
        d = mujoco.MjData(self.model)
        self._qpos_adr = self._field_offset(d, "qpos")
        self._qvel_adr = self._field_offset(d, "qvel")
        mujoco.mj_resetData(self.model, d)
        self._reset_state = np.empty(self.nstate)
        mujoco.mj_getState(self.model, d, self._reset_state, STATE_SPEC)
        self.last_unstable = 0

    def _field_offset(self, d, field):
        # FULLPHYSICS = time, qpos, qvel, act, ...: locate the field by probing.
        d.time, d.qpos[:], d.qvel[:] = 0.0, 0.0, 0.0
        getattr(d, field)[0] = 1.0
        s = np.empty(self.nstate)
        mujoco.mj_getState(self.model, d, s, STATE_SPEC)
        getattr(d, field)[0] = 0.0
        return int(np.flatnonzero(s == 1.0)[0])

    def initial_states(self, qpos, qvel) -> np.ndarray:
        """``qpos, qvel [P, nq], [P, nv]`` -> full physics states ``[P, nstate]`` (float64).

        The state of ``mj_resetData`` tiled P times with the qpos and qvel columns written in:
        the same array as resetting an ``MjData``, setting qpos/qvel and ``mj_getState`` for each
        individual, without the Python loop.
        """
        qpos = np.asarray(qpos, np.float64)
        qvel = np.asarray(qvel, np.float64)
        nq, nv = self.model.nq, self.model.nv
        if qpos.ndim != 2 or qpos.shape[1] != nq or qvel.shape != (qpos.shape[0], nv):
            raise ValueError(f"qpos, qvel must have shapes [P, {nq}], [P, {nv}], got "
                             f"{qpos.shape}, {qvel.shape}")
        out = np.tile(self._reset_state, (qpos.shape[0], 1))
        out[:, self._qpos_adr:self._qpos_adr + nq] = qpos
        out[:, self._qvel_adr:self._qvel_adr + nv] = qvel
        return out

    def run(self, state0, ctrl, models=None, control_spec=None):
        """``mujoco.rollout`` of full physics states ``state0 [R, nstate]`` under controls
        ``ctrl [R, n, nctrl]`` on this model (or one ``MjModel`` per rollout, ``models``), on
        the rollout threads: ``(state [R, n, nstate], sensordata [R, n, nsensordata])``."""
        kw = {} if control_spec is None else dict(control_spec=control_spec)
        return self._pool.rollout(self.model if models is None else list(models), self.datas,
                                  state0, ctrl, **kw)

    def __call__(self, ctrl, qpos0, qvel0, models=None, xfrc=None) -> Samples:
        """Roll out ``ctrl [P, N, 6]`` from ``qpos0, qvel0 [P, 9]``; return batched Samples.
        ``models``: optionally one ``MjModel`` per rollout (of this model's sizes), e.g.
        perturbed robots (:func:`edagait_jax.robots.perturbed_model`). ``xfrc``: optionally
        external forces ``[P, N, nbody * 6]``, each step's ``xfrc_applied`` (per body ``[fx,
        fy, fz, tx, ty, tz]`` at its centre of mass, world frame), e.g. the pushes of
        :func:`edagait_jax.robots.push_xfrc`."""
        ctrl = np.asarray(ctrl, dtype=np.float64)
        qpos0 = np.asarray(qpos0, dtype=np.float64)
        qvel0 = np.asarray(qvel0, dtype=np.float64)
        p, n, _ = ctrl.shape
        if models is not None and len(models) != p:
            raise ValueError(f"models: one per rollout ({p}), got {len(models)}")
        spec = None
        if xfrc is not None:
            xfrc = np.asarray(xfrc, dtype=np.float64)
            if xfrc.shape != (p, n, self.model.nbody * 6):
                raise ValueError(f"xfrc must have shape [{p}, {n}, {self.model.nbody * 6}], "
                                 f"got {xfrc.shape}")
            ctrl = np.concatenate([ctrl, xfrc], -1)
            spec = CONTROL_XFRC
        state, sensordata = self.run(self.initial_states(qpos0, qvel0), ctrl, models, spec)
        nq, nv = self.model.nq, self.model.nv
        qpos = np.concatenate([qpos0[:, None], state[:, :, self._qpos_adr:self._qpos_adr + nq]], 1)
        qvel = np.concatenate([qvel0[:, None], state[:, :, self._qvel_adr:self._qvel_adr + nv]], 1)
        unstable = ~stable_steps(state, 0, self.dt).all(axis=1)
        self.last_unstable = int(np.count_nonzero(unstable))
        idx = np.arange(0, n, self.stride)
        qacc = (qvel[:, idx + 1] - qvel[:, idx]) / self.dt
        return Samples(
            time=np.broadcast_to(idx * self.dt, (p, idx.size)).astype(np.float32),
            qpos=qpos[:, idx].astype(np.float32), qvel=qvel[:, idx].astype(np.float32),
            qacc=qacc.astype(np.float32), sensordata=sensordata[:, idx].astype(np.float32),
            unstable=unstable,
        )

    def qpos_of(self, state) -> np.ndarray:
        """The qpos columns of full physics states ``[..., nstate]``."""
        return state[..., self._qpos_adr:self._qpos_adr + self.model.nq]


def stable_steps(state, t0: int, dt: float) -> np.ndarray:
    """``[R, n]``: whether each recorded step of rollouts ``state [R, n, nstate]`` (full physics
    states; the first recorded step is control step ``t0 + 1``) is finite and at its expected
    time. MuJoCo's divergence reset sets the time back to 0, and ``mujoco.rollout`` stops
    advancing a diverged rollout, so a step off its time has diverged."""
    n = state.shape[1]
    expected = dt * np.arange(t0 + 1, t0 + n + 1)
    with np.errstate(invalid="ignore"):
        return (np.isfinite(state).all(axis=2)
                & (np.abs(state[:, :, 0] - expected[None]) <= 0.25 * dt))


class NativeSimulator(Simulator):
    """Batched native simulation: the JAX controls (jitted, vmapped), ``mujoco.rollout`` on every
    CPU thread in float64, then ``per_gait`` jitted and vmapped over the batch.

    Args:
      spec, gait: the robot and the gait timing.
      num_threads: rollout threads (default: every CPU core).

    Padding: P gaits are padded (copies of the last gait, results dropped) to the largest batch
    simulated so far: a few extra rollouts cost far less than compiling the JAX controls and
    post-processing again for a new shape.

    Attributes:
      rollout: the :class:`NativeRollout` that runs the C rollouts (``ctrl, qpos0, qvel0 ->
        Samples``).
      batch: the largest batch simulated so far (0 before the first call).
    """

    native_mujoco = True

    def __init__(self, spec: BipedSpec, gait: GaitConfig, num_threads: int | None = None):
        self.spec, self.gait = spec, gait
        self.rollout = NativeRollout(spec, gait, num_threads)
        self._controls = jax.jit(jax.vmap(make_controls_fn(spec, gait)))
        self._to_trajectory = jax.jit(jax.vmap(make_trajectory_fn(spec, self.rollout.model)))
        self.batch = 0
        self._programs: dict[Callable, Callable] = {}  # per_gait -> jit(vmap(per_gait))
        self._robots = None  # (robots, num_steps, models, pushes) of the last robot set

    def reset(self) -> None:
        self.batch = 0
        self._programs.clear()

    def controls(self, decisions):
        """``decisions [P, D]`` -> ``ctrl [P, N, 6], qpos [P, 9], qvel [P, 9]`` (float64 numpy):
        what the rollout is driven with (:func:`~edagait_jax.sim.controls.make_controls_fn`)."""
        ctrl, qpos, qvel = self._controls(jnp.asarray(decisions, jnp.float32))
        return tuple(np.asarray(a, np.float64) for a in (ctrl, qpos, qvel))

    def _padded(self, decisions):
        """The padded decisions ``[batch, D]``, their Samples, and P."""
        x = jnp.asarray(decisions, jnp.float32)
        p = x.shape[0]
        self.batch = max(p, self.batch)
        x = pad_rows(x, self.batch)
        return x, self.rollout(*self.controls(x)), p

    def simulate(self, decisions) -> Samples:
        _, samples, p = self._padded(decisions)
        return jax.tree.map(lambda a: a[:p], samples)

    def trajectories(self, decisions) -> Trajectory:
        _, samples, p = self._padded(decisions)
        return jax.tree.map(lambda a: a[:p], self._to_trajectory(samples))

    def evaluate(self, decisions, per_gait, robots: Robots | None = None):
        """``per_gait`` of every gait (``[P]`` leaves), or with ``robots`` (M of them) of every
        gait on every robot (``[P, M]`` leaves; rollout ``a * M + j`` is gait a on robot j,
        one ``MjModel`` per rollout, the servo targets through the robots' servos, pushes as
        ``xfrc_applied``). The robot batch is not padded: P x M rollouts exactly."""
        if robots is not None:
            return self._evaluate_robots(decisions, per_gait, robots)
        x, samples, p = self._padded(decisions)
        traj = self._to_trajectory(samples)  # its own program: the numbers of a lone trajectory
        out = self._program(per_gait)(x, traj)
        return jax.tree.map(lambda a: a[:p], out)

    def _program(self, per_gait):
        if per_gait not in self._programs:
            self._programs[per_gait] = jax.jit(jax.vmap(per_gait))
        return self._programs[per_gait]

    def _robot_inputs(self, robots: Robots, num_steps: int):
        """The robots' models and pushes ``[M, N, nbody * 6]`` (or None), built once per set."""
        cached = self._robots
        if cached is None or cached[0] is not robots or cached[1] != num_steps:
            base = self.rollout.model
            models = [perturbed_model(base, robots, i) for i in range(robots.num)]
            xfrc = (push_xfrc(base, robots, num_steps, self.spec.timestep) if robots.pushes
                    else None)
            self._robots = cached = (robots, num_steps, models, xfrc)
        return cached[2], cached[3]

    def _evaluate_robots(self, decisions, per_gait, robots: Robots):
        x = np.asarray(decisions, np.float32)
        p, k = x.shape[0], robots.num
        ctrl, qpos, qvel = self.controls(x)
        models, xfrc = self._robot_inputs(robots, ctrl.shape[1])
        ctrl_k = np.concatenate([servo_targets(c, robots, self.spec.timestep) for c in ctrl])
        samples = self.rollout(ctrl_k, np.repeat(qpos, k, 0), np.repeat(qvel, k, 0),
                               models=models * p,
                               xfrc=None if xfrc is None else np.tile(xfrc, (p, 1, 1)))
        traj = self._to_trajectory(samples)
        if xfrc is not None:  # the push enters eq. 9 (objective/zmp.py)
            start, stop, force = push_schedule(robots, ctrl.shape[1], self.spec.timestep)
            traj = with_push(traj, *(np.tile(v, p) for v in (start, stop, force)))
        out = self._program(per_gait)(jnp.asarray(np.repeat(x, k, 0)), traj)
        return jax.tree.map(lambda v: np.asarray(v).reshape((p, k) + v.shape[1:]), out)
