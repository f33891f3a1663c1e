"""Perturbed physics: does a gait still walk when the robot is not the model?

A gait tuned to one exact model can fail on the real Robo-Erectus, whose masses, friction and
servos differ from the model. :class:`Perturbations` describes a seeded distribution of such
differences; :func:`sample` draws M of them; :class:`PerturbedReplay` replays gaits as their
gait files play (:class:`~edagait_jax.sim.replay.LongReplay`: one two-step cycle of servo
targets repeated) on every perturbed model at once, one ``MjModel`` per rollout in
``mujoco.rollout``, and reports the steps each gait walks on each model; :func:`robustness`
summarizes a gait over M fresh perturbations (success rate with a Wilson interval).

What is perturbed, and how (each field of :class:`Perturbations`; a zero field is left alone,
so the all-zero set reproduces the plain replay bit for bit):

* ``mass``: every link's mass and rotational inertia scaled by its own factor in
  ``[1 - mass, 1 + mass]`` (the inertia with the mass: a uniformly denser link).
* ``torso_com``: the torso's centre of mass moved along the torso by up to ``+-torso_com`` of
  the torso length (a battery or a board placed off-centre).
* ``friction``: the sliding friction of the floor and the feet, uniform in the range (MuJoCo
  takes the larger of the two geoms' coefficients, so both are set).
* ``servo_gain``: every servo's position gain kp scaled by a factor in ``[1 - g, 1 + g]`` (one
  factor per joint: servos of one batch differ).
* ``servo_lag``: a first-order lag of the servo target, time constant uniform in the range (s),
  per joint: ``y_k = y_{k-1} + dt / (tau + dt) * (u_k - y_{k-1})``. A hobby servo's own position
  loop is modelled by kp and the 2.94 N*m torque cap; the lag stands for its command path (the
  PWM frame of about 20 ms, and filtering in the servo's controller). The Robo-Erectus servo's
  data sheet gives 0.2 s per 60 degrees at no load (the speed limit of the objective), no lag
  figure: 0 to 20 ms, one PWM frame, is our choice.
* ``backlash``: gear play of the servo, width uniform in the range (rad), per joint, modelled
  as a play operator on the target seen by the joint: ``y_k = clip(y_{k-1}, u_k - b/2,
  u_k + b/2)``. Hobby-servo gear trains have about 0.5 to 1 degree of play; default up to
  0.0175 rad (1 degree).
* ``slope_deg``: the floor tilted by an angle uniform in ``+-slope_deg`` (positive: uphill in
  the walking direction), simulated by rotating gravity in the sagittal plane (the same physics
  for a robot on an inclined plane; heights are then measured normal to the floor).

* ``push``: one horizontal push on the torso per rollout (0, the default: none), a force
  uniform in ``[-push, +push]`` N along world x (positive: forward, the walking direction) at
  the torso's centre of mass (MuJoCo's ``xfrc_applied`` of the torso body), held for
  ``push_duration`` seconds (default 0.1 s) from a start drawn uniform in the middle 80 % of
  the rollout's own horizon (a fraction in ``[0.1, 0.9]``, so the same draw lands in the 4-step
  objective's rollout or in the 100-step replay at the same relative instant). The push acts on
  whole control steps (:func:`push_schedule`), the same steps in native MuJoCo (the
  ``xfrc_applied`` rows of the rollout's controls, :func:`push_xfrc`) and in MJX (the
  ``push_*`` fields of :func:`model_fields`, compared with the simulated time). A push running
  past the end of the horizon is cut there. Pushes are drawn after every other field, so a seed
  draws the same robots whatever ``push``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim.replay import LongReplay, ReplayResult

__all__ = ["PerturbationSet", "PerturbedReplay", "Perturbations", "RobustProblem",
           "robustness", "sample",
           "wilson_interval", "zero"]

# mujoco.rollout's control vector with pushes: the servo targets, then every body's
# xfrc_applied (mj_setState's order: mjSTATE_CTRL before mjSTATE_XFRC_APPLIED).
# The stream tags of the robots' seeds (numpy SeedSequence entropy): a redrawn run's training
# robots come from (robust_seed, REDRAW_STREAM, population hash), the robustness check's from
# (check_seed, CHECK_STREAM), the fixed training robots from the plain int robust_seed; three
# streams that cannot meet.
REDRAW_STREAM = 0x726F62  # "rob"
CONFIRM_STREAM = 0x636F6E  # "con": the robots of the robust long-replay confirmation
CHECK_STREAM = 0x636B  # "ck"
CONTROL_XFRC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
LINKS = ("torso", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")
NUM_JOINTS = 6


@dataclasses.dataclass(frozen=True)
class Perturbations:
    """Ranges of the perturbed physics (module docstring). All default to the issue's ranges.

    Attributes:
      mass: relative spread of each link's mass and inertia (0.1: +-10 %).
      torso_com: torso centre-of-mass shift along the torso, fraction of its length.
      friction: (low, high) sliding friction of floor and feet.
      servo_gain: relative spread of each servo's kp.
      servo_lag: (low, high) first-order lag time constant of each servo target (s).
      backlash: (low, high) gear play width of each servo (rad).
      slope_deg: floor slope spread (degrees, +- this).
      push: peak horizontal force of the one push on the torso (N; 0: no pushes, the default).
      push_duration: how long the push lasts (s).
    """

    mass: float = 0.10
    torso_com: float = 0.10
    friction: tuple[float, float] = (0.5, 1.2)
    servo_gain: float = 0.10
    servo_lag: tuple[float, float] = (0.0, 0.02)
    backlash: tuple[float, float] = (0.0, 0.0175)
    slope_deg: float = 2.0
    push: float = 0.0
    push_duration: float = 0.1

    def __post_init__(self):
        for name in ("mass", "servo_gain"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v < 1):
                raise ValueError(f"Perturbations.{name} must be in [0, 1), got {v!r}")
        if not (math.isfinite(self.torso_com) and 0 <= self.torso_com <= 0.5):
            raise ValueError(f"Perturbations.torso_com must be in [0, 0.5], got "
                             f"{self.torso_com!r}")
        if not (math.isfinite(self.slope_deg) and 0 <= self.slope_deg < 30):
            raise ValueError(f"Perturbations.slope_deg must be in [0, 30), got "
                             f"{self.slope_deg!r}")
        for name, low in (("friction", 1e-3), ("servo_lag", 0.0), ("backlash", 0.0)):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
                raise ValueError(f"Perturbations.{name} must be (low, high) with {low} <= low "
                                 f"<= high, got {(lo, hi)!r}")
        if not (math.isfinite(self.push) and self.push >= 0):
            raise ValueError(f"Perturbations.push must be a force >= 0 (N), got {self.push!r}")
        if not (math.isfinite(self.push_duration) and self.push_duration > 0):
            raise ValueError(f"Perturbations.push_duration must be > 0 (s), got "
                             f"{self.push_duration!r}")


class PerturbationSet(NamedTuple):
    """M drawn perturbations (arrays with a leading M axis).

    Attributes:
      mass_scale: ``[M, 7]`` factor of each link's mass and inertia (order of :data:`LINKS`).
      torso_com_shift: ``[M]`` torso centre-of-mass shift (m, along the torso).
      friction: ``[M]`` sliding friction, or NaN to keep the model's.
      kp_scale: ``[M, 6]`` factor of each servo's kp.
      lag: ``[M, 6]`` servo lag time constants (s).
      backlash: ``[M, 6]`` gear play widths (rad).
      slope: ``[M]`` floor slope (rad, positive uphill).
      push_at: ``[M]`` start of the push on the torso, a fraction of the rollout's horizon
        (in ``[0.1, 0.9]``; :func:`push_schedule`).
      push_force: ``[M]`` its force along world x (N, positive forward; 0: no push).
    """

    mass_scale: np.ndarray
    torso_com_shift: np.ndarray
    friction: np.ndarray
    kp_scale: np.ndarray
    lag: np.ndarray
    backlash: np.ndarray
    slope: np.ndarray
    push_at: np.ndarray
    push_force: np.ndarray

    @property
    def num(self) -> int:
        """M, the number of perturbations."""
        return int(np.shape(self.slope)[0])

    def row(self, i: int) -> PerturbationSet:
        return self.rows(slice(i, i + 1))

    def rows(self, index) -> PerturbationSet:
        """The perturbations at ``index`` (a slice or index array) as a set."""
        return PerturbationSet(*(np.asarray(a)[index] for a in self))


def zero(num: int = 1) -> PerturbationSet:
    """``num`` identity perturbations: the plain model, bit for bit."""
    return PerturbationSet(np.ones((num, len(LINKS))), np.zeros(num), np.full(num, np.nan),
                           np.ones((num, NUM_JOINTS)), np.zeros((num, NUM_JOINTS)),
                           np.zeros((num, NUM_JOINTS)), np.zeros(num), np.full(num, 0.5),
                           np.zeros(num))


def sample(spec: BipedSpec, perturbations: Perturbations, num: int,
           seed: int | tuple[int, ...]) -> PerturbationSet:
    """Draw ``num`` perturbations, reproducibly from ``seed`` (numpy's PCG64 seeded by
    ``SeedSequence(seed)``: an int, or a tuple of ints for a stream of its own, as the redrawn
    training robots of :class:`RobustProblem` use)."""
    if not (isinstance(num, int) and num >= 1):
        raise ValueError(f"num must be an int >= 1, got {num!r}")
    if isinstance(seed, tuple):
        seed = list(seed)
    p = perturbations
    rng = np.random.default_rng(seed)

    def uniform(lo, hi, shape):
        return rng.uniform(lo, hi, shape) if hi > lo else np.full(shape, float(lo))

    # The fields in the order they have always been drawn; the pushes after all of them (and
    # only when on), so that push = 0 gives the robots of before, draw for draw.
    drawn = dict(
        mass_scale=uniform(1 - p.mass, 1 + p.mass, (num, len(LINKS))),
        torso_com_shift=uniform(-p.torso_com, p.torso_com, num) * spec.torso_length,
        friction=uniform(*p.friction, num),
        kp_scale=uniform(1 - p.servo_gain, 1 + p.servo_gain, (num, NUM_JOINTS)),
        lag=uniform(*p.servo_lag, (num, NUM_JOINTS)),
        backlash=uniform(*p.backlash, (num, NUM_JOINTS)),
        slope=np.deg2rad(uniform(-p.slope_deg, p.slope_deg, num)),
    )
    if p.push > 0:
        drawn["push_at"] = rng.uniform(0.1, 0.9, num)
        drawn["push_force"] = rng.uniform(-p.push, p.push, num)
    else:
        drawn["push_at"], drawn["push_force"] = np.full(num, 0.5), np.zeros(num)
    return PerturbationSet(**drawn)


def has_pushes(ps: PerturbationSet) -> bool:
    """Whether any perturbation of ``ps`` pushes (a non-zero ``push_force``)."""
    return bool(np.any(np.asarray(ps.push_force) != 0))


def push_schedule(ps: PerturbationSet, num_steps: int, dt: float, duration: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """When and how hard each perturbation of ``ps`` pushes in a rollout of ``num_steps``
    control steps of ``dt``: ``(start [M], stop [M], force [M])`` in s and N.

    The push acts on the control steps k with ``start < k * dt < stop``: the ``n_push =
    max(1, round(duration / dt))`` steps from ``k0 = round(push_at * num_steps)``, with the
    edges half a step off the step times (``start = (k0 - 0.5) dt``, ``stop = (k0 + n_push -
    0.5) dt``) so that float rounding of the simulated time (float32 in MJX) cannot move them.
    A zero force is no push."""
    if not (isinstance(num_steps, (int, np.integer)) and num_steps >= 1):
        raise ValueError(f"num_steps must be an int >= 1, got {num_steps!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"push duration must be > 0 (s), got {duration!r}")
    k0 = np.rint(np.asarray(ps.push_at, np.float64) * num_steps)
    n_push = max(1, round(duration / dt))
    return ((k0 - 0.5) * dt, (k0 + n_push - 0.5) * dt,
            np.asarray(ps.push_force, np.float64).copy())


def push_xfrc(base: mujoco.MjModel, ps: PerturbationSet, num_steps: int, dt: float,
              duration: float) -> np.ndarray:
    """The pushes of ``ps`` as native MuJoCo's external forces: ``[M, num_steps, nbody * 6]``
    (float64), row k of rollout i the ``xfrc_applied`` of control step k (per body ``[fx, fy,
    fz, tx, ty, tz]``, a force at the body's centre of mass): the push's force in the torso's
    ``fx`` on the steps of :func:`push_schedule`, zeros elsewhere."""
    start, stop, force = push_schedule(ps, num_steps, dt, duration)
    t = np.arange(num_steps) * dt
    on = (t[None] > start[:, None]) & (t[None] < stop[:, None])
    out = np.zeros((ps.num, num_steps, base.nbody, 6))
    out[:, :, base.body("torso").id, 0] = np.where(on, force[:, None], 0.0)
    return out.reshape(ps.num, num_steps, base.nbody * 6)


def perturbed_model(base: mujoco.MjModel, ps: PerturbationSet, i: int) -> mujoco.MjModel:
    """A copy of ``base`` with perturbation ``i`` of ``ps`` applied (identity fields skipped)."""
    m = copy.copy(base)  # MjModel's copy is a full copy of its arrays
    for k, name in enumerate(LINKS):
        s = float(ps.mass_scale[i, k])
        if s != 1.0:
            b = m.body(name).id
            m.body_mass[b] *= s
            m.body_inertia[b] *= s
    shift = float(ps.torso_com_shift[i])
    if shift != 0.0:
        m.body_ipos[m.body("torso").id, 2] += shift  # the torso's long axis is its local z
    mu = float(ps.friction[i])
    if math.isfinite(mu):
        m.geom_friction[:, 0] = mu
    for j in range(m.nu):
        g = float(ps.kp_scale[i, j])
        if g != 1.0:
            m.actuator_gainprm[j, 0] *= g
            m.actuator_biasprm[j, 1] *= g
    theta = float(ps.slope[i])
    if theta != 0.0:
        g0 = float(np.linalg.norm(m.opt.gravity))
        m.opt.gravity[:] = (-g0 * math.sin(theta), 0.0, -g0 * math.cos(theta))
    return m


def model_fields(base: mujoco.MjModel, ps: PerturbationSet, dt: float = 0.005,
                 num_steps: int | None = None, push_duration: float = 0.1
                 ) -> dict[str, np.ndarray]:
    """The perturbations of ``ps`` as the batched fields of an MJX evaluation
    (:meth:`~edagait_jax.sim.mjx.MjxSimulator.evaluate_models`): a dict of ``[M, ...]`` arrays,
    the model fields of :data:`~edagait_jax.sim.mjx.MODEL_FIELDS` read off
    :func:`perturbed_model` (so MJX's robots are native MuJoCo's, value for value) and the
    servos' ``lag_a = dt / (tau + dt)`` and ``backlash`` per joint (the recurrences of
    :func:`perturbed_targets`). When any perturbation pushes, also the
    :data:`~edagait_jax.sim.mjx.PUSH_FIELDS` ``push_start, push_stop, push_force`` of
    :func:`push_schedule` for a rollout of ``num_steps`` control steps (then required) and
    pushes of ``push_duration``; without pushes the fields are those of before (the same
    program)."""
    from edagait_jax.sim.mjx import MODEL_FIELDS, PUSH_FIELDS

    rows = {k: [] for k in MODEL_FIELDS}
    for i in range(ps.num):
        m = perturbed_model(base, ps, i)
        for k in MODEL_FIELDS:
            rows[k].append(np.array(m.opt.gravity if k == "gravity" else getattr(m, k)))
    out = {k: np.stack(v) for k, v in rows.items()}
    out["lag_a"] = dt / (np.asarray(ps.lag, np.float64) + dt)
    out["backlash"] = np.asarray(ps.backlash, np.float64)
    if has_pushes(ps):
        if num_steps is None:
            raise ValueError("model_fields: pushes need the rollout's num_steps (control steps)")
        for k, v in zip(PUSH_FIELDS, push_schedule(ps, num_steps, dt, push_duration),
                        strict=True):
            out[k] = v
    return out


def perturbed_targets(targets: np.ndarray, ps: PerturbationSet, i: int | None = None,
                      dt: float = 0.005) -> np.ndarray:
    """Servo targets ``[N, 6]`` as the perturbations deliver them: the first-order lag
    (``scipy.signal.lfilter``, started at rest on the first target), then the play operator.
    Returns ``[N, 6]`` for perturbation ``i``, or ``[M, N, 6]`` for all when ``i`` is None.
    A zero lag or play leaves its joint's targets untouched (bit for bit)."""
    from scipy.signal import lfilter

    u = np.asarray(targets, np.float64)
    rows = range(ps.num) if i is None else [i]
    lag = np.asarray(ps.lag)[list(rows)]
    play = np.asarray(ps.backlash)[list(rows)]
    y = np.repeat(u[None], len(lag), axis=0)
    for r in range(len(lag)):
        for j in range(u.shape[1]):
            if lag[r, j] > 0:
                a = dt / (lag[r, j] + dt)
                y[r, :, j], _ = lfilter([a], [1.0, a - 1.0], u[:, j], zi=[(1 - a) * u[0, j]])
    if np.any(play > 0):
        h = play / 2
        on = play > 0
        for k in range(1, u.shape[0]):
            y[:, k] = np.where(on, np.minimum(np.maximum(y[:, k - 1], y[:, k] - h),
                                              y[:, k] + h), y[:, k])
    return y if i is None else y[0]


class PerturbedReplay(LongReplay):
    """:class:`~edagait_jax.sim.replay.LongReplay` on perturbed models: ``__call__(decisions
    [G, D], ps)`` replays every gait on every model of ``ps`` (one ``MjModel`` per rollout in
    ``mujoco.rollout``) and returns a :class:`~edagait_jax.sim.replay.ReplayResult` of
    ``[G, M]`` arrays. The rollouts go in chunks of ``chunk`` (a 100-step replay records about
    3 MB of states per rollout), so memory stays bounded whatever G x M. Pushes (a non-zero
    ``ps.push_force``, lasting ``push_duration`` s) go in as the rollouts' ``xfrc_applied``
    (:func:`push_xfrc` over the replay's ``num_steps * per_step`` control steps: 48 doubles a
    step and rollout, more than the 19 of the recorded state), in chunks of at most 16
    rollouts; without pushes the rollouts are those of before, bit for bit."""

    def __init__(self, spec: BipedSpec, gait: GaitConfig, num_steps: int = 100, *,
                 chunk: int = 64, push_duration: float = 0.1, **kwargs):
        super().__init__(spec, gait, num_steps, **kwargs)
        if not (isinstance(chunk, int) and chunk >= 1):
            raise ValueError(f"chunk must be an int >= 1, got {chunk!r}")
        if not (math.isfinite(push_duration) and push_duration > 0):
            raise ValueError(f"push_duration must be > 0 (s), got {push_duration!r}")
        self.spec, self.chunk, self.push_duration = spec, chunk, push_duration

    def __call__(self, decisions, ps: PerturbationSet | None = None) -> ReplayResult:
        if ps is None:
            return super().__call__(decisions)
        x = np.asarray(decisions, np.float64)
        if x.ndim != 2:
            raise ValueError(f"decisions must have shape [G, D], got {x.shape}")
        g, m = x.shape[0], ps.num
        n = self.num_steps * self.per_step
        models = [perturbed_model(self.model, ps, i) for i in range(m)]
        pushed = has_pushes(ps)
        chunk = min(self.chunk, 16) if pushed else self.chunk
        kw = dict(control_spec=CONTROL_XFRC) if pushed else {}
        out = [np.zeros((g, m), int), np.zeros((g, m)), np.zeros((g, m), bool)]
        for a, xi in enumerate(x):
            targets, qpos, qvel = self.cycle(xi)
            cycle_n = np.resize(targets, (n, targets.shape[1]))
            for i0 in range(0, m, chunk):
                idx = np.arange(i0, min(m, i0 + chunk))
                ctrl = perturbed_targets(cycle_n, ps.rows(idx), None, self.dt)
                if pushed:
                    xfrc = push_xfrc(self.model, ps.rows(idx), n, self.dt, self.push_duration)
                    ctrl = np.concatenate([ctrl, xfrc], -1)
                    del xfrc
                state0 = np.tile(self._reset, (idx.size, 1))
                state0[:, self._qpos] = qpos
                state0[:, self._qvel] = qvel
                state, _ = mj_rollout.rollout([models[i] for i in idx], self._datas, state0,
                                              ctrl, persistent_pool=False, **kw)
                res = self._judge(state, state0, n)
                for k, v in enumerate(res):
                    out[k][a, idx] = v
                del state, ctrl
        return ReplayResult(*out)


class RobustProblem:
    """A :class:`~edagait_jax.problem.BipedProblem` whose ``evaluate`` ranks gaits by eq. 12
    over K perturbed robots (``perturbations``, drawn once: every generation meets the same K
    robots, common random numbers, so rankings across generations compare).

    The P x K rollouts run as one batch: on the native backend one ``MjModel`` per rollout in
    ``mujoco.rollout``; on MJX one vmapped program over gaits and robots together, each lane's
    model fields those of its robot (a batched model,
    :meth:`~edagait_jax.sim.mjx.MjxSimulator.evaluate_models`; P x K chunked and sharded over
    devices as P is). Each rollout is scored by the problem's own metrics and eq. 12
    (normalized by the nominal gait on the exact model; the ZMP of the multibody equations uses
    the exact model's masses, the contact forces are the perturbed robot's). The fitness is
    infeasible (the worst of its K fitnesses, so the penalty still ranks infeasible gaits)
    unless the gait is feasible on all K robots; otherwise it is ``risk`` of its K costs:
    ``mean``, ``cvar`` (mean of the worst ``1 - level`` share) or ``worst``. Every other
    attribute is the wrapped problem's, so the long-replay confirmation
    (:class:`~edagait_jax.confirm.ConfirmedObjective`) still replays on the exact model.

    With ``redraw`` (the ranges to draw from), every generation meets K new robots instead
    (:meth:`generation_robots`; ``perturbations`` only gives K and the first robots): the same
    K for all gaits of one generation (common random numbers), so the ranking within a
    generation still compares, while the run cannot fit one fixed set of robots.

    Pushes (a non-zero ``push_force`` of ``perturbations``, each lasting ``push_duration`` s)
    are scheduled over the objective's own horizon (:func:`push_schedule` over its control
    steps): native MuJoCo gets them as ``xfrc_applied`` (:func:`push_xfrc`; 48 doubles per
    control step and rollout, about 150 kB a rollout of the 4-step objective, for all P x K
    rollouts of a call at once), MJX as the ``push_*`` fields (:func:`model_fields`). Without
    pushes nothing changes, bit for bit.
    """

    def __init__(self, problem, perturbations: PerturbationSet, risk: str = "mean",
                 level: float = 0.75, push_duration: float = 0.1, redraw: Perturbations | None
                 = None, redraw_seed: int = 0):
        from edagait_jax.sim.mjx import MjxSimulator
        from edagait_jax.sim.native import NativeSimulator

        sim = problem.simulator
        if not isinstance(sim, (NativeSimulator, MjxSimulator)):
            raise ValueError("the robust evaluation runs on the native backend or on MJX's "
                             "lockstep evaluation (eda.segments = 1)")
        if risk not in ("mean", "cvar", "worst"):
            raise ValueError(f"risk must be mean, cvar or worst, got {risk!r}")
        self.problem, self.risk, self.level = problem, risk, level
        self._native = isinstance(sim, NativeSimulator)
        self._redraw, self._redraw_seed = redraw, redraw_seed
        self._push_duration = push_duration
        self._tiled: dict = {}  # MJX: P -> the K robots' fields tiled for P gaits, on device
        self._metrics = None
        self._use(perturbations)

    def _use(self, perturbations: PerturbationSet) -> None:
        """Makes ``perturbations`` the K robots of the next evaluations."""
        from edagait_jax.biped.model import load_model
        from edagait_jax.sim.controls import control_times

        problem, sim, push_duration = self.problem, self.problem.simulator, self._push_duration
        self.perturbations = perturbations
        dt = problem.spec.timestep
        num_steps = len(control_times(problem.spec, problem.gait))  # the rollout's horizon
        self._xfrc = None  # [K, N, nbody * 6] pushes of the native rollouts, or None
        self._tiled = {}
        if self._native:
            self._models = [perturbed_model(sim.rollout.model, perturbations, i)
                            for i in range(perturbations.num)]
            if has_pushes(perturbations):
                self._xfrc = push_xfrc(sim.rollout.model, perturbations, num_steps, dt,
                                       push_duration)
        else:
            if not hasattr(self, "_base_model"):
                self._base_model = load_model(problem.spec)
            self._fields = model_fields(self._base_model, perturbations, dt,
                                        num_steps=num_steps, push_duration=push_duration)

    def generation_robots(self, decisions) -> PerturbationSet:
        """The K robots a redrawn run (``redraw``) meets for the population ``decisions``:
        drawn from ``(redraw_seed, crc32 of the population's float32 bytes)``, so every gait
        of one generation meets the same robots, each generation new ones, and a resumed run
        (the same populations) the same ones as the uninterrupted run."""
        import zlib

        tag = zlib.crc32(np.ascontiguousarray(decisions, np.float32).tobytes())
        return sample(self.problem.spec, self._redraw, self.perturbations.num,
                      (int(self._redraw_seed), REDRAW_STREAM, int(tag)))

    def __getattr__(self, name):
        return getattr(self.problem, name)

    def raw_metrics_per_model(self, decisions) -> dict[str, np.ndarray]:
        """Un-normalized metrics of each gait on each robot, dict of ``[P, K]``."""
        import jax
        import jax.numpy as jnp

        prob, sim, ps = self.problem, self.problem.simulator, self.perturbations
        x = np.asarray(decisions, np.float32)
        if x.ndim != 2 or x.shape[1] != prob.num_dims:
            raise ValueError(f"decisions must have shape [P, {prob.num_dims}], got {x.shape}")
        p, k = x.shape[0], ps.num
        if not self._native:  # row a * K + j: gait a on robot j
            fields = self._tiled.get(p)
            if fields is None:  # the same K robots every generation: tile and upload once per P
                from edagait_jax.sim.precision import x64_scope

                with x64_scope(sim.precision):  # float64 MJX keeps the fields in double
                    fields = {n: jnp.asarray(np.tile(v, (p,) + (1,) * (v.ndim - 1)))
                              for n, v in self._fields.items()}
                self._tiled = {p: fields}
            m = sim.evaluate_models(np.repeat(x, k, 0), fields, prob.gait_metrics)
            return {name: np.asarray(v).reshape(p, k) for name, v in m.items()}
        ctrl, qpos, qvel = sim.controls(x)
        ctrl_k = np.concatenate([perturbed_targets(c, ps, None, prob.spec.timestep)
                                 for c in ctrl])
        xfrc = None if self._xfrc is None else np.tile(self._xfrc, (p, 1, 1))
        samples = sim.rollout(ctrl_k, np.repeat(qpos, k, 0), np.repeat(qvel, k, 0),
                              models=self._models * p, xfrc=xfrc)
        if self._metrics is None:
            self._metrics = jax.jit(jax.vmap(prob.gait_metrics))
        traj = sim._to_trajectory(samples)
        m = self._metrics(jnp.asarray(np.repeat(x, k, 0)), traj)
        return {name: np.asarray(v).reshape(p, k) for name, v in m.items()}

    def evaluate(self, decisions, beta_f=None):
        """``decisions [P, D]`` -> ``(fitness [P], metrics dict of [P])``: the fitness as the
        class docstring says; the metrics are their means over the K robots, ``cost_raw`` the
        aggregate cost, and ``robust_feasible`` the share of robots the gait is feasible on."""
        import jax.numpy as jnp

        from edagait_jax.objective.cost import INFEASIBLE

        self.problem.ensure_reference()
        if self._redraw is not None:
            self._use(self.generation_robots(decisions))
        m = self.raw_metrics_per_model(decisions)
        p, k = m["zmp_dev"].shape
        flat = {name: jnp.asarray(v.reshape(-1)) for name, v in m.items()}
        fit, cost = self.problem.cost(flat, beta_f)
        fit = np.asarray(fit, np.float64).reshape(p, k)
        cost = np.asarray(cost, np.float64).reshape(p, k)
        feasible = fit < INFEASIBLE
        ordered = np.sort(cost, axis=1)[:, ::-1]  # worst first
        if self.risk == "mean":
            agg = cost.mean(axis=1)
        elif self.risk == "worst":
            agg = ordered[:, 0]
        else:
            n = max(1, int(math.ceil((1.0 - self.level) * k)))
            agg = ordered[:, :n].mean(axis=1)
        all_ok = feasible.all(axis=1)
        fitness = np.where(all_ok, agg, fit.max(axis=1)).astype(np.float32)
        out = {name: np.asarray(v, np.float64).mean(axis=1).astype(np.float32)
               for name, v in m.items()}
        out["cost_raw"] = agg.astype(np.float32)
        out["robust_feasible"] = feasible.mean(axis=1).astype(np.float32)
        return fitness, out


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    lo = 0.0 if successes == 0 else max(0.0, c - h)  # exact ends where rounding would miss
    hi = 1.0 if successes == n else min(1.0, c + h)
    return (lo, hi)


def robustness(spec: BipedSpec, gait: GaitConfig, decisions, perturbations: Perturbations,
               num: int, seed: int, num_steps: int = 100, **thresholds) -> dict:
    """Success (walks ``num_steps``) of each gait over ``num`` fresh perturbations.

    Returns a dict: ``steps_walked``, ``distance``, ``walks`` as ``[G, M]`` arrays,
    ``success_rate [G]``, ``interval [G, 2]`` (95 % Wilson), ``perturbations`` (the set drawn).
    """
    ps = sample(spec, perturbations, num, seed)
    res = PerturbedReplay(spec, gait, num_steps, push_duration=perturbations.push_duration,
                          **thresholds)(decisions, ps)
    ok = np.asarray(res.walks, bool)
    k = ok.sum(axis=1)
    return dict(steps_walked=res.steps_walked, distance=res.distance, walks=ok,
                success_rate=k / num,
                interval=np.array([wilson_interval(int(v), num) for v in k]),
                perturbations=ps)


def check_robots(spec: BipedSpec, num: int, seed: int) -> PerturbationSet:
    """The robots of the robustness check (:func:`check`): ``num`` draws of the default ranges
    from the check's own stream ``(seed, CHECK_STREAM)``, which no training draw uses."""
    return sample(spec, Perturbations(), num, (int(seed), CHECK_STREAM))


def confirm_robots(spec: BipedSpec, objective) -> PerturbationSet:
    """The M = ``objective.confirm_robots`` robots of the robust long-replay confirmation
    (:class:`ConfirmReplay`): drawn once per run from ``(robust_seed, CONFIRM_STREAM)`` with the
    default ranges (and ``robust_push``), training robots of their own, never the check's."""
    return sample(spec, Perturbations(push=objective.robust_push), objective.confirm_robots,
                  (int(objective.robust_seed), CONFIRM_STREAM))


class ConfirmReplay:
    """The long replay of the confirmation (:mod:`edagait_jax.confirm`) on the exact model and
    on M perturbed robots: ``__call__(decisions [G, D])`` returns a
    :class:`~edagait_jax.sim.replay.ReplayResult` of ``[G]`` arrays whose ``walks`` is true only
    for a gait that walks the whole replay on the exact model *and* on every robot, whose
    ``steps_walked`` is the fewest over them (so a fall anywhere ranks as that fall), and whose
    ``distance`` is the exact model's. A would-be best gait must then be one that walks on
    robots other than the model too: the rule aims the best-so-far at what the robustness check
    measures, the whole replay on perturbed robots, which the 4-step objective cannot see.

    Cost: the exact replay first (a gait that falls there is done); then the robots, in pieces
    of ``segment`` steps, each piece only for the (gait, robot) pairs still walking and only for
    gaits still standing on all their robots, so a candidate stops at its first fall on any
    robot. A piece starts from the state the previous one ended in, with the solver's warm
    start reset (``mujoco.rollout`` takes no final warm start back): to the solver's tolerance
    the same physics as one whole replay, not bit for bit (the check of the gait handed over,
    :func:`check`, is a whole replay). Pushes (``has_pushes``) take the whole replay."""

    def __init__(self, exact: LongReplay, robots: PerturbationSet, push_duration: float = 0.1,
                 segment: int = 10):
        if not (isinstance(segment, int) and segment >= 1):
            raise ValueError(f"segment must be an int >= 1 (steps), got {segment!r}")
        self.exact, self.robots, self.segment = exact, robots, segment
        self.num_steps = exact.num_steps
        self._perturbed = PerturbedReplay(exact.spec, exact.gait, exact.num_steps,
                                          height_ratio=exact.height_ratio,
                                          max_pitch=exact.max_pitch, push_duration=push_duration)
        self._models = [perturbed_model(exact.model, robots, i) for i in range(robots.num)]

    def __call__(self, decisions) -> ReplayResult:
        a = self.exact(decisions)
        x = np.asarray(decisions, np.float64)
        steps = np.asarray(a.steps_walked).copy()
        walks = np.asarray(a.walks).copy()
        on = np.flatnonzero(walks)
        if on.size:
            if has_pushes(self.robots):
                b = self._perturbed(x[on], self.robots)
                ws, ok = b.steps_walked.min(axis=1), b.walks.all(axis=1)
            else:
                ws, ok = self._pieces(x[on])
            steps[on] = np.minimum(steps[on], ws)
            walks[on] = ok
        return ReplayResult(steps, a.distance, walks)

    def _pieces(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fewest steps walked over the robots, and walks-on-all, of gaits ``x [G, D]``."""
        rp, m, g = self._perturbed, self.robots.num, x.shape[0]
        per, n_total = rp.per_step, rp.num_steps * rp.per_step
        ctrl, state = [], []
        for xi in x:
            targets, qpos, qvel = rp.cycle(xi)
            ctrl.append(perturbed_targets(np.resize(targets, (n_total, targets.shape[1])),
                                          self.robots, None, rp.dt))
            s0 = np.tile(rp._reset, (m, 1))
            s0[:, rp._qpos], s0[:, rp._qvel] = qpos, qvel
            state.append(s0)
        ctrl = np.concatenate(ctrl)  # [G * M, N, 6]: row a * M + j is gait a on robot j
        state = np.concatenate(state)
        z0, t0 = state[:, rp._qpos][:, 1].copy(), 0
        steps = np.full(g * m, rp.num_steps)
        alive = np.ones(g * m, bool)
        while t0 < n_total and alive.any():
            n = min(self.segment * per, n_total - t0)
            idx = np.flatnonzero(alive)
            out, _ = mj_rollout.rollout([self._models[i % m] for i in idx], rp._datas,
                                        state[idx], ctrl[idx, t0:t0 + n],
                                        persistent_pool=False)
            qpos = out[:, :, rp._qpos]
            expected = rp.dt * np.arange(t0 + 1, t0 + n + 1)
            with np.errstate(invalid="ignore"):
                ok = (np.isfinite(out).all(axis=2)
                      & (np.abs(out[:, :, 0] - expected[None]) <= 0.25 * rp.dt)
                      & (qpos[:, :, 1] > rp.height_ratio * z0[idx, None])
                      & (np.abs(qpos[:, :, 2]) < rp.max_pitch))
            fell = ~ok.all(axis=1)
            first = np.where(fell, (~ok).argmax(axis=1), n)
            steps[idx[fell]] = (t0 + first[fell]) // per
            state[idx] = out[:, -1]
            alive[idx[fell]] = False
            # A gait fallen on one robot is decided: its other robots stop too.
            alive &= np.repeat(~(~alive.reshape(g, m) & (steps.reshape(g, m) <
                                                          rp.num_steps)).any(axis=1), m)
            t0 += n
        s = steps.reshape(g, m)
        return s.min(axis=1), (s >= rp.num_steps).all(axis=1)


def check(spec: BipedSpec, gait: GaitConfig, decisions, num: int = 200, seed: int = 12345,
          num_steps: int = 100, **thresholds) -> list[dict]:
    """The robustness check of the gaits handed over: each of ``decisions [G, D]`` replayed
    as its gait file plays (:class:`PerturbedReplay`, native MuJoCo on the host's threads) on
    the same ``num`` fresh robots (:func:`check_robots`) for ``num_steps`` steps.

    Returns one JSON-ready dict per gait: ``robots``, ``seed``, ``steps``, ``walks`` (robots
    walked on), ``share``, ``interval`` (95 % Wilson), ``median_steps`` and ``p10_steps``
    (steps walked before a fall, over the robots), ``wall_s`` (the whole check's seconds).
    """
    import time

    t0 = time.perf_counter()
    x = np.atleast_2d(np.asarray(decisions, np.float64))
    ps = check_robots(spec, num, seed)
    res = PerturbedReplay(spec, gait, num_steps, **thresholds)(x, ps)
    wall = time.perf_counter() - t0
    out = []
    for i in range(x.shape[0]):
        k = int(np.sum(res.walks[i]))
        lo, hi = wilson_interval(k, num)
        out.append(dict(robots=num, seed=int(seed), steps=num_steps, walks=k, share=k / num,
                        interval=[lo, hi],
                        median_steps=float(np.median(res.steps_walked[i])),
                        p10_steps=float(np.percentile(res.steps_walked[i], 10)),
                        wall_s=round(wall, 3)))
    return out


def check_line(c: dict | None) -> str:
    """One phrase for a check's result: ``walks on 97.0 % (95 % CI 93.6-98.6 %) of 200
    perturbed robots (seed 12345; median 100 of 100 steps)``."""
    if not c:
        return "robustness not checked"
    lo, hi = c["interval"]
    return (f"walks on {100 * c['share']:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %) of "
            f"{c['robots']} perturbed robot{'s' * (c['robots'] != 1)} (check seed {c['seed']}; "
            f"median {c['median_steps']:.0f} of {c['steps']} steps)")


__all__ += ["CHECK_STREAM", "CONFIRM_STREAM", "REDRAW_STREAM", "ConfirmReplay", "check",
            "check_line", "check_robots", "confirm_robots"]
__all__ += ["LINKS", "has_pushes", "model_fields", "perturbed_model", "perturbed_targets",
            "push_schedule", "push_xfrc"]
