"""The long replay: gaits played exactly as their ``best_gait.json`` plays them, in native
MuJoCo, on the model or on perturbed robots.

A gait file holds one two-step cycle of servo targets and the initial state; a player (plain
``mujoco``, no edagait code) sets ``ctrl = targets[k % num_targets]`` at control step k. The cycle
comes from :func:`edagait_jax.sim.controls.make_cycle_fn`, shared with the gait file writer, so
the two are the same numbers. :class:`Replay` replays many gaits at once through
``mujoco.rollout`` for a long horizon, on the model or on each of M robots
(:class:`~edagait_jax.robots.Robots`), and reports how many steps each walks before it falls.

Falling, as in the acceptance replay of the product: the hip (root) height drops below
``height_ratio`` of its starting value, the torso pitch leaves ``+-max_pitch``, or the rollout
diverges (:func:`~edagait_jax.sim.native.stable_steps`, the native backend's test).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.robots import Robots, perturbed_model, push_xfrc, servo_targets
from edagait_jax.sim.controls import make_cycle_fn
from edagait_jax.sim.falls import fallen
from edagait_jax.sim.native import CONTROL_XFRC, NativeRollout, stable_steps

__all__ = ["Replay", "ReplayResult", "long_replay", "make_cycle_fn"]


class ReplayResult(NamedTuple):
    """Per gait ``[P]`` (``[P, M]`` on M robots): whole steps walked before a fall
    (``num_steps`` if none), the distance covered by then (m), and whether it walked all
    ``num_steps``."""

    steps_walked: np.ndarray
    distance: np.ndarray
    walks: np.ndarray


class Replay:
    """Replays gaits for ``num_steps`` steps in native MuJoCo, as their gait files play.

    Args:
      spec: the robot (its model is compiled once here).
      gait: the gait timing.
      num_steps: steps to replay (the product's check: 100).
      height_ratio: a fall: the hip below this share of its start height (ObjectiveConfig's
        ``fall_height_ratio``).
      max_pitch: a fall: the torso pitch beyond this (rad; ``fall_pitch``).
      num_threads: rollout threads (default: every CPU core).
      chunk: on robots, at most this many rollouts at once (a 100-step replay records about
        3 MB of states per rollout; 16 at most with pushes, whose external forces take 48
        doubles a step), so memory stays bounded whatever G x M.
    """

    def __init__(self, spec: BipedSpec, gait: GaitConfig, num_steps: int = 100, *,
                 height_ratio: float = 0.7, max_pitch: float = math.pi / 4,
                 num_threads: int | None = None, chunk: int = 64):
        if not (isinstance(num_steps, int) and num_steps >= 1):
            raise ValueError(f"num_steps must be an int >= 1, got {num_steps!r}")
        if not (isinstance(chunk, int) and chunk >= 1):
            raise ValueError(f"chunk must be an int >= 1, got {chunk!r}")
        self.native = NativeRollout(spec, gait, num_threads)
        self.model = self.native.model
        self.spec, self.gait = spec, gait
        self.num_steps, self.chunk = num_steps, chunk
        self.height_ratio = height_ratio
        self.max_pitch = max_pitch
        self.dt = spec.timestep
        self.per_step = gait.control_steps_per_step(spec.timestep)
        self.cycle = make_cycle_fn(spec, gait)
        self._robots = None  # (robots, their models) of the last set

    @property
    def horizon(self) -> int:
        """Control steps of a whole replay."""
        return self.num_steps * self.per_step

    def start(self, decision) -> tuple[np.ndarray, np.ndarray]:
        """The servo targets ``[horizon, nu]`` and the initial state ``[nstate]`` of a gait."""
        targets, qpos, qvel = self.cycle(decision)
        return (np.resize(targets, (self.horizon, targets.shape[1])),
                self.native.initial_states(qpos[None], qvel[None])[0])

    def __call__(self, decisions, robots: Robots | None = None, *,
                 on_progress: Callable[[int, int], None] | None = None) -> ReplayResult:
        """Replay ``decisions [G, D]``: a :class:`ReplayResult` of ``[G]`` arrays, or of
        ``[G, M]`` on each of M ``robots`` (one ``MjModel`` per rollout, their servos' targets,
        their pushes as ``xfrc_applied``; the all-identity robots give the plain replay).

        On robots, ``on_progress(done, total)`` is called with the rollouts done of the
        ``G x M`` as the replay starts (0) and after each chunk of them."""
        x = np.asarray(decisions, np.float64)
        if x.ndim != 2:
            raise ValueError(f"decisions must have shape [G, D], got {x.shape}")
        if robots is not None:
            return self._on_robots(x, robots, on_progress)
        if x.shape[0] == 0:
            empty = np.zeros(0)
            return ReplayResult(empty.astype(int), empty, empty.astype(bool))
        starts = [self.start(xi) for xi in x]
        ctrl = np.stack([c for c, _ in starts])
        state0 = np.stack([s for _, s in starts])
        state, _ = self.native.run(state0, ctrl)
        return self._judge(state, state0)

    def _models(self, robots: Robots) -> list:
        if self._robots is None or self._robots[0] is not robots:
            self._robots = (robots, [perturbed_model(self.model, robots, i)
                                     for i in range(robots.num)])
        return self._robots[1]

    def _on_robots(self, x: np.ndarray, robots: Robots,
                   on_progress: Callable[[int, int], None] | None = None) -> ReplayResult:
        g, m, n = x.shape[0], robots.num, self.horizon
        models = self._models(robots)
        pushed = robots.pushes
        chunk = min(self.chunk, 16) if pushed else self.chunk
        out = [np.zeros((g, m), int), np.zeros((g, m)), np.zeros((g, m), bool)]
        if on_progress is not None:
            on_progress(0, g * m)
        for a, xi in enumerate(x):
            cycle_n, s0 = self.start(xi)
            for i0 in range(0, m, chunk):
                idx = np.arange(i0, min(m, i0 + chunk))
                part = robots.rows(idx)
                ctrl = servo_targets(cycle_n, part, self.dt)
                if pushed:
                    ctrl = np.concatenate([ctrl, push_xfrc(self.model, part, n, self.dt)], -1)
                state0 = np.tile(s0, (idx.size, 1))
                state, _ = self.native.run(state0, ctrl, [models[i] for i in idx],
                                           CONTROL_XFRC if pushed else None)
                for k, v in enumerate(self._judge(state, state0)):
                    out[k][a, idx] = v
                del state, ctrl
                if on_progress is not None:
                    on_progress(a * m + idx[-1] + 1, g * m)
        return ReplayResult(*out)

    def fewest_steps(self, decisions, robots: Robots, segment: int = 10
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Fewest steps walked over ``robots`` and whether each gait walks on all of them,
        ``([G], [G])``, stopping each gait at its first fall on any robot.

        The replay goes in pieces of ``segment`` steps, each piece only for the (gait, robot)
        pairs still walking of gaits still standing on all their robots, so a gait that falls
        early costs little. A piece starts from the state the previous one ended in, with the
        solver's warm start reset (``mujoco.rollout`` takes no final warm start back): to the
        solver's tolerance the same physics as one whole replay, not bit for bit. Pushes take
        the whole replay (:meth:`__call__`)."""
        if not (isinstance(segment, int) and segment >= 1):
            raise ValueError(f"segment must be an int >= 1 (steps), got {segment!r}")
        x = np.asarray(decisions, np.float64)
        if robots.pushes:
            res = self._on_robots(x, robots)
            return res.steps_walked.min(axis=1), res.walks.all(axis=1)
        models, m, g = self._models(robots), robots.num, x.shape[0]
        per, n_total = self.per_step, self.horizon
        ctrl, state = [], []
        for xi in x:
            cycle_n, s0 = self.start(xi)
            ctrl.append(servo_targets(cycle_n, robots, self.dt))
            state.append(np.tile(s0, (m, 1)))
        ctrl = np.concatenate(ctrl)  # [G * M, N, nu]: row a * M + j is gait a on robot j
        state = np.concatenate(state)
        z0, t0 = self.native.qpos_of(state)[:, 1].copy(), 0
        steps = np.full(g * m, self.num_steps)
        alive = np.ones(g * m, bool)
        while t0 < n_total and alive.any():
            n = min(segment * per, n_total - t0)
            idx = np.flatnonzero(alive)
            out, _ = self.native.run(state[idx], ctrl[idx, t0:t0 + n],
                                     [models[i % m] for i in idx])
            ok = self._upright(out, z0[idx], t0)
            fell = ~ok.all(axis=1)
            first = np.where(fell, (~ok).argmax(axis=1), n)
            steps[idx[fell]] = (t0 + first[fell]) // per
            state[idx] = out[:, -1]
            alive[idx[fell]] = False
            # A gait fallen on one robot is decided: its other robots stop too.
            alive &= np.repeat(~(~alive.reshape(g, m) & (steps.reshape(g, m) <
                                                          self.num_steps)).any(axis=1), m)
            t0 += n
        s = steps.reshape(g, m)
        return s.min(axis=1), (s >= self.num_steps).all(axis=1)

    def _upright(self, state, z0, t0: int = 0) -> np.ndarray:
        """``[R, n]``: the fall test of each recorded step of ``state [R, n, nstate]`` (the
        first recorded step is control step ``t0 + 1``; ``z0 [R]`` the start hip heights)."""
        qpos = self.native.qpos_of(state)
        with np.errstate(invalid="ignore"):
            return stable_steps(state, t0, self.dt) & ~fallen(
                qpos[:, :, 1], qpos[:, :, 2], z0[:, None], self.height_ratio, self.max_pitch)

    def _judge(self, state, state0) -> ReplayResult:
        """Steps walked, distance and success of whole rollouts ``state [R, n, nstate]`` from
        ``state0 [R, nstate]``."""
        p, n = state.shape[:2]
        q0 = self.native.qpos_of(state0)
        bad = ~self._upright(state, q0[:, 1])
        first = np.where(bad.any(axis=1), bad.argmax(axis=1), n)  # index of the first bad step
        steps = np.where(first < n, first // self.per_step, self.num_steps)
        last = np.clip(first, 0, n - 1)
        dist = np.nan_to_num(self.native.qpos_of(state)[np.arange(p), last, 0] - q0[:, 0],
                             nan=0.0)
        return ReplayResult(steps.astype(int), dist, steps >= self.num_steps)


@functools.lru_cache(maxsize=8)
def long_replay(spec: BipedSpec, gait: GaitConfig, num_steps: int = 100,
                height_ratio: float = 0.7, max_pitch: float = math.pi / 4) -> Replay:
    """The process's one :class:`Replay` of a robot, gait timing and fall thresholds (its
    model, thread datas and cycle function are built once)."""
    return Replay(spec, gait, num_steps, height_ratio=height_ratio, max_pitch=max_pitch)
