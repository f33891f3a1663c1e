"""The long replay: a gait played exactly as its ``best_gait.json`` plays it, in native MuJoCo.

A gait file holds one two-step cycle of servo targets and the initial state; a player (plain
``mujoco``, no edagait code) sets ``ctrl = targets[k % num_targets]`` at control step k. The cycle
comes from :func:`edagait_jax.sim.controls.make_cycle_fn`, shared with the gait file writer, so
the two are the same numbers; :class:`LongReplay` replays many gaits at once through
``mujoco.rollout`` for a long horizon, reporting how many steps each walks before it falls.

Falling, as in the acceptance replay of the product: the hip (root) height drops below
``height_ratio`` of its starting value, the torso pitch leaves ``+-max_pitch``, or the state
stops being finite (MuJoCo's divergence reset is caught by the time stamps, as in
:mod:`edagait_jax.sim.native`).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim.controls import make_cycle_fn

__all__ = ["LongReplay", "ReplayResult", "long_replay", "make_cycle_fn"]

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class ReplayResult(NamedTuple):
    """Per gait ``[P]``: whole steps walked before a fall (``num_steps`` if none), the distance
    covered by then (m), and whether it walked all ``num_steps``."""

    steps_walked: np.ndarray
    distance: np.ndarray
    walks: np.ndarray


class LongReplay:
    """Replays gaits for ``num_steps`` steps in native MuJoCo, as their gait files play.

    Args:
      spec, gait: the robot and the gait timing (the model is compiled once here).
      num_steps: steps to replay (the product's check: 100).
      height_ratio, max_pitch: the fall thresholds (ObjectiveConfig's ``fall_height_ratio`` and
        ``fall_pitch``).
      num_threads: rollout threads (default: every CPU core).
    """

    def __init__(self, spec: BipedSpec, gait: GaitConfig, num_steps: int = 100, *,
                 height_ratio: float = 0.7, max_pitch: float = math.pi / 4,
                 num_threads: int | None = None):
        if not (isinstance(num_steps, int) and num_steps >= 1):
            raise ValueError(f"num_steps must be an int >= 1, got {num_steps!r}")
        self.model = load_model(spec)
        self.spec, self.gait = spec, gait
        self.num_steps = num_steps
        self.height_ratio = height_ratio
        self.max_pitch = max_pitch
        self.dt = spec.timestep
        self.per_step = gait.control_steps_per_step(spec.timestep)
        self.cycle = make_cycle_fn(spec, gait)
        from edagait_jax.sim.native import default_threads

        threads = num_threads or default_threads()
        self._datas = [mujoco.MjData(self.model) for _ in range(threads)]
        d = mujoco.MjData(self.model)
        self.nstate = mujoco.mj_stateSize(self.model, STATE_SPEC)
        mujoco.mj_resetData(self.model, d)
        self._reset = np.empty(self.nstate)
        mujoco.mj_getState(self.model, d, self._reset, STATE_SPEC)
        # FULLPHYSICS = time, qpos, qvel, ...
        self._qpos = slice(1, 1 + self.model.nq)
        self._qvel = slice(1 + self.model.nq, 1 + self.model.nq + self.model.nv)

    def __call__(self, decisions) -> ReplayResult:
        """Replay ``decisions [P, D]``; return a :class:`ReplayResult` of ``[P]`` arrays."""
        x = np.asarray(decisions, np.float64)
        if x.ndim != 2:
            raise ValueError(f"decisions must have shape [P, D], got {x.shape}")
        p = x.shape[0]
        if p == 0:
            empty = np.zeros(0)
            return ReplayResult(empty.astype(int), empty, empty.astype(bool))
        n = self.num_steps * self.per_step
        cycles = [self.cycle(xi) for xi in x]
        ctrl = np.stack([np.resize(c[0], (n, c[0].shape[1])) for c in cycles])
        state0 = np.tile(self._reset, (p, 1))
        state0[:, self._qpos] = np.stack([c[1] for c in cycles])
        state0[:, self._qvel] = np.stack([c[2] for c in cycles])
        state, _ = mj_rollout.rollout(self.model, self._datas, state0, ctrl,
                                      persistent_pool=False)
        return self._judge(state, state0, n)

    def _judge(self, state, state0, n) -> ReplayResult:
        """Steps walked, distance and success of rollouts ``state [R, n, nstate]`` from
        ``state0 [R, nstate]`` (the fall test of the module docstring)."""
        p = state.shape[0]
        qpos = state[:, :, self._qpos]
        z0, x0 = state0[:, self._qpos][:, 1], state0[:, self._qpos][:, 0]
        expected = self.dt * np.arange(1, n + 1)
        with np.errstate(invalid="ignore"):
            ok = (np.isfinite(state).all(axis=2)
                  & (np.abs(state[:, :, 0] - expected[None]) <= 0.25 * self.dt)
                  & (qpos[:, :, 1] > self.height_ratio * z0[:, None])
                  & (np.abs(qpos[:, :, 2]) < self.max_pitch))
        bad = ~ok
        first = np.where(bad.any(axis=1), bad.argmax(axis=1), n)  # index of the first bad step
        steps = np.where(first < n, first // self.per_step, self.num_steps)
        last = np.clip(first, 0, n - 1)
        dist = np.nan_to_num(qpos[np.arange(p), last, 0] - x0, nan=0.0)
        return ReplayResult(steps.astype(int), dist, steps >= self.num_steps)


@functools.lru_cache(maxsize=8)
def long_replay(spec: BipedSpec, gait: GaitConfig, num_steps: int = 100,
                height_ratio: float = 0.7, max_pitch: float = math.pi / 4) -> LongReplay:
    """The process's one :class:`LongReplay` of a robot, gait timing and fall thresholds (its
    model, thread datas and cycle function are built once)."""
    return LongReplay(spec, gait, num_steps, height_ratio=height_ratio, max_pitch=max_pitch)
