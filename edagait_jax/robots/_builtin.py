"""The built-in perturbations of the Robo-Erectus model, in the order they are drawn.

Each entry says what it changes and why its default range is what it is:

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
* ``slope``: the floor tilted by an angle uniform in ``+-slope_deg`` (positive: uphill in the
  walking direction), simulated by rotating gravity in the sagittal plane (the same physics for
  a robot on an inclined plane; heights are then measured normal to the floor).
* ``push``: one horizontal push on the torso per rollout (0, the default: none), a force
  uniform in ``[-push, +push]`` N along world x (positive: forward) at the torso's centre of
  mass, held for ``push_duration`` seconds from a start drawn uniform in the middle 80 % of the
  rollout's own horizon (:func:`edagait_jax.robots.push_schedule`). Drawn after every other
  field and only when on, so a seed draws the same robots whatever ``push``.
"""

from __future__ import annotations

import math

import numpy as np

from edagait_jax.robots._registry import Perturbation, register, uniform

__all__ = ["LINKS", "NUM_JOINTS"]

LINKS = ("torso", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")
NUM_JOINTS = 6


def _in_unit(name: str, lo_closed: float = 0.0, hi: float = 1.0, hi_open: bool = True):
    def validate(s):
        v = s[name]
        ok = math.isfinite(v) and lo_closed <= v and (v < hi if hi_open else v <= hi)
        if not ok:
            raise ValueError(f"Perturbations.{name} must be in [{lo_closed:g}, {hi:g}"
                             f"{')' if hi_open else ']'}, got {v!r}")
    return validate


def _range(name: str, low: float):
    def validate(s):
        lo, hi = s[name]
        if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
            raise ValueError(f"Perturbations.{name} must be (low, high) with {low} <= low "
                             f"<= high, got {(lo, hi)!r}")
    return validate


def _apply_mass(m, v):
    for k, name in enumerate(LINKS):
        s = float(v["mass_scale"][k])
        if s != 1.0:
            b = m.body(name).id
            m.body_mass[b] *= s
            m.body_inertia[b] *= s


def _apply_torso_com(m, v):
    shift = float(v["torso_com_shift"])
    if shift != 0.0:
        m.body_ipos[m.body("torso").id, 2] += shift  # the torso's long axis is its local z


def _apply_friction(m, v):
    mu = float(v["friction"])
    if math.isfinite(mu):
        m.geom_friction[:, 0] = mu


def _apply_servo_gain(m, v):
    for j in range(m.nu):
        g = float(v["kp_scale"][j])
        if g != 1.0:
            m.actuator_gainprm[j, 0] *= g
            m.actuator_biasprm[j, 1] *= g


def _apply_slope(m, v):
    theta = float(v["slope"])
    if theta != 0.0:
        g0 = float(np.linalg.norm(m.opt.gravity))
        m.opt.gravity[:] = (-g0 * math.sin(theta), 0.0, -g0 * math.cos(theta))


def _lag_filter(y, v, dt):
    """First-order lag per robot and joint (``scipy.signal.lfilter``, started at rest on the
    first target); a zero time constant leaves its joint untouched."""
    from scipy.signal import lfilter

    lag = np.asarray(v["lag"])
    for r in range(lag.shape[0]):
        for j in range(y.shape[2]):
            if lag[r, j] > 0:
                a = dt / (lag[r, j] + dt)
                u = y[r, :, j].copy()
                y[r, :, j], _ = lfilter([a], [1.0, a - 1.0], u, zi=[(1 - a) * u[0]])
    return y


def _play_filter(y, v, dt):
    """The play operator of gear backlash, per robot and joint; zero play leaves it alone."""
    del dt
    play = np.asarray(v["backlash"])
    if np.any(play > 0):
        h = play / 2
        on = play > 0
        for k in range(1, y.shape[1]):
            y[:, k] = np.where(on, np.minimum(np.maximum(y[:, k - 1], y[:, k] - h),
                                              y[:, k] + h), y[:, k])
    return y


def _validate_push(s):
    if not (math.isfinite(s["push"]) and s["push"] >= 0):
        raise ValueError(f"Perturbations.push must be a force >= 0 (N), got {s['push']!r}")
    d = s["push_duration"]
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"Perturbations.push_duration must be > 0 (s), got {d!r}")


def _draw_push(rng, s, num, spec):
    del spec
    if s["push"] > 0:
        at = rng.uniform(0.1, 0.9, num)
        return dict(push_at=at, push_force=rng.uniform(-s["push"], s["push"], num))
    return dict(push_at=np.full(num, 0.5), push_force=np.zeros(num))


def _builtin(**kw) -> Perturbation:
    return register(Perturbation(own_stream=False, **kw))


_builtin(
    name="mass", settings={"mass": 0.10}, fields={"mass_scale": (len(LINKS),)},
    draw=lambda rng, s, n, spec: dict(
        mass_scale=uniform(rng, 1 - s["mass"], 1 + s["mass"], (n, len(LINKS)))),
    identity=lambda n: dict(mass_scale=np.ones((n, len(LINKS)))),
    apply=_apply_mass, mjx_fields=("body_mass", "body_inertia"), validate=_in_unit("mass"))
_builtin(
    name="torso_com", settings={"torso_com": 0.10}, fields={"torso_com_shift": ()},
    draw=lambda rng, s, n, spec: dict(torso_com_shift=uniform(
        rng, -s["torso_com"], s["torso_com"], n) * spec.torso_length),
    identity=lambda n: dict(torso_com_shift=np.zeros(n)),
    apply=_apply_torso_com, mjx_fields=("body_ipos",),
    validate=_in_unit("torso_com", hi=0.5, hi_open=False))
_builtin(
    name="friction", settings={"friction": (0.5, 1.2)}, fields={"friction": ()},
    draw=lambda rng, s, n, spec: dict(friction=uniform(rng, *s["friction"], n)),
    identity=lambda n: dict(friction=np.full(n, np.nan)),  # NaN: keep the model's
    apply=_apply_friction, mjx_fields=("geom_friction",), validate=_range("friction", 1e-3))
_builtin(
    name="servo_gain", settings={"servo_gain": 0.10}, fields={"kp_scale": (NUM_JOINTS,)},
    draw=lambda rng, s, n, spec: dict(kp_scale=uniform(
        rng, 1 - s["servo_gain"], 1 + s["servo_gain"], (n, NUM_JOINTS))),
    identity=lambda n: dict(kp_scale=np.ones((n, NUM_JOINTS))),
    apply=_apply_servo_gain, mjx_fields=("actuator_gainprm", "actuator_biasprm"),
    validate=_in_unit("servo_gain"))
def _servo_range(name: str, field: str, default: tuple[float, float], filter_, mjx_values):
    """A per-joint servo perturbation drawn uniform in a ``(low, high)`` range (0: none)."""
    return _builtin(
        name=name, kind="servo", settings={name: default}, fields={field: (NUM_JOINTS,)},
        draw=lambda rng, s, n, spec: {field: uniform(rng, *s[name], (n, NUM_JOINTS))},
        identity=lambda n: {field: np.zeros((n, NUM_JOINTS))},
        filter=filter_, mjx_values=mjx_values, validate=_range(name, 0.0))


_servo_range("servo_lag", "lag", (0.0, 0.02), _lag_filter,
             lambda v, dt: dict(lag_a=dt / (np.asarray(v["lag"], np.float64) + dt)))
_servo_range("backlash", "backlash", (0.0, 0.0175), _play_filter,
             lambda v, dt: dict(backlash=np.asarray(v["backlash"], np.float64)))
_builtin(
    name="slope", settings={"slope_deg": 2.0}, fields={"slope": ()},
    draw=lambda rng, s, n, spec: dict(slope=np.deg2rad(
        uniform(rng, -s["slope_deg"], s["slope_deg"], n))),
    identity=lambda n: dict(slope=np.zeros(n)),
    apply=_apply_slope, mjx_fields=("gravity",),
    validate=_in_unit("slope_deg", hi=30.0))
_builtin(
    name="push", kind="push", settings={"push": 0.0, "push_duration": 0.1},
    fields={"push_at": (), "push_force": ()}, draw=_draw_push,
    identity=lambda n: dict(push_at=np.full(n, 0.5), push_force=np.zeros(n)),
    validate=_validate_push)
