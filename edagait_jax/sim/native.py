"""Native MuJoCo backend: ``mujoco.rollout`` on all CPU threads.

The servo targets and the initial state come from the same JAX functions as the MJX backend;
the rollout runs in double precision in MuJoCo's C engine, one thread per core; the recorded
states and sensors are cut down to the sample poses and handed to the shared JAX trajectory and
metrics code.

Divergence: MuJoCo resets a simulation whose accelerations blow up ("Nan, Inf or huge value in
QACC") and carries on from the reset state, which would look like a robot standing still. A reset
sets the simulation time back to 0, so a rollout whose recorded time does not advance by exactly
one timestep per step (or holds a non-finite value) is flagged ``unstable`` and scored as failed.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim.trajectory import Samples

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class NativeRollout:
    """Batched native rollouts of servo-target sequences.

    Args:
      spec: the biped (its model is compiled once here).
      gait: gives the number of control steps and the sample stride.
      num_threads: worker threads (default: every CPU core).
    """

    def __init__(self, spec: BipedSpec, gait: GaitConfig, num_threads: int | None = None):
        self.model = load_model(spec)
        self.dt = spec.timestep
        self.stride = gait.sample_stride(self.dt)
        self.num_threads = num_threads or os.cpu_count() or 1
        self._datas = [mujoco.MjData(self.model) for _ in range(self.num_threads)]
        self.nstate = mujoco.mj_stateSize(self.model, STATE_SPEC)
        d = mujoco.MjData(self.model)
        self._qpos_adr = self._field_offset(d, "qpos")
        self._qvel_adr = self._field_offset(d, "qvel")
        self.last_warnings = 0

    def _field_offset(self, d, field):
        # FULLPHYSICS = time, qpos, qvel, act, ...: locate the field by probing.
        d.time, d.qpos[:], d.qvel[:] = 0.0, 0.0, 0.0
        getattr(d, field)[0] = 1.0
        s = np.empty(self.nstate)
        mujoco.mj_getState(self.model, d, s, STATE_SPEC)
        getattr(d, field)[0] = 0.0
        return int(np.flatnonzero(s == 1.0)[0])

    def initial_states(self, qpos, qvel) -> np.ndarray:
        """``qpos, qvel [P, 9]`` -> full physics states ``[P, nstate]``."""
        d = mujoco.MjData(self.model)
        out = np.empty((qpos.shape[0], self.nstate))
        for i in range(qpos.shape[0]):
            mujoco.mj_resetData(self.model, d)
            d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
            mujoco.mj_getState(self.model, d, out[i], STATE_SPEC)
        return out

    def __call__(self, ctrl, qpos0, qvel0) -> Samples:
        """Roll out ``ctrl [P, N, 6]`` from ``qpos0, qvel0 [P, 9]``; return batched Samples."""
        ctrl = np.asarray(ctrl, dtype=np.float64)
        qpos0 = np.asarray(qpos0, dtype=np.float64)
        qvel0 = np.asarray(qvel0, dtype=np.float64)
        p, n, _ = ctrl.shape
        before = sum(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number for d in self._datas)
        state, sensordata = mj_rollout.rollout(
            self.model, self._datas, self.initial_states(qpos0, qvel0), ctrl,
            persistent_pool=False,
        )
        after = sum(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number for d in self._datas)
        self.last_warnings = after - before
        nq, nv = self.model.nq, self.model.nv
        qpos = np.concatenate([qpos0[:, None], state[:, :, self._qpos_adr:self._qpos_adr + nq]], 1)
        qvel = np.concatenate([qvel0[:, None], state[:, :, self._qvel_adr:self._qvel_adr + nv]], 1)
        time = state[:, :, 0]
        expected = self.dt * np.arange(1, n + 1)
        unstable = (np.any(np.abs(time - expected[None]) > 0.25 * self.dt, axis=1)
                    | ~np.all(np.isfinite(state), axis=(1, 2)))
        idx = np.arange(0, n, self.stride)
        qacc = (qvel[:, idx + 1] - qvel[:, idx]) / self.dt
        return Samples(
            time=np.broadcast_to(idx * self.dt, (p, idx.size)).astype(np.float32),
            qpos=qpos[:, idx].astype(np.float32), qvel=qvel[:, idx].astype(np.float32),
            qacc=qacc.astype(np.float32), sensordata=sensordata[:, idx].astype(np.float32),
            unstable=unstable,
        )
