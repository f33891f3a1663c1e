"""How drawn robots act on a simulation: the native ``MjModel`` of each robot, the same robots
as MJX model fields, the servo targets they deliver, and their pushes."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from edagait_jax.robots._registry import REGISTRY
from edagait_jax.robots._robots import Robots

__all__ = ["model_field_names", "model_fields", "perturbed_model", "push_schedule",
           "push_xfrc", "servo_field_names", "servo_targets"]


def model_field_names(robots: Robots | None = None) -> tuple[str, ...]:
    """The ``mjx.Model`` fields the registered model perturbations change (``"gravity"``:
    ``opt.gravity``), in registry order: what an MJX evaluation on robots varies per lane.

    With ``robots``, the fields of those robots' evaluation: every built-in perturbation's,
    and a perturbation registered later (its own stream) only when one of ``robots`` is off its
    identity. Robots without it then evaluate in the very program they did before it was
    registered, with the model's fields as its compile-time constants, bit for bit; a program
    input of the same values would be equal only to float rounding."""
    out: list[str] = []
    for p in REGISTRY.values():
        if p.kind == "model" and not (robots is not None and p.own_stream
                                      and _at_identity(p, robots)):
            out += [f for f in p.mjx_fields if f not in out]
    return tuple(out)


def _at_identity(p, robots: Robots) -> bool:
    """Whether every robot has perturbation ``p``'s identity values (NaN for NaN)."""
    ident = p.identity(robots.num)
    return all(np.array_equal(np.asarray(robots.fields[f]), ident[f], equal_nan=True)
               for f in p.fields)


def servo_field_names() -> tuple[str, ...]:
    """The per-joint servo fields of an MJX evaluation on robots (those of the registered servo
    perturbations' ``mjx_values``)."""
    from edagait_jax.robots._robots import zero

    one = zero(1)
    return tuple(k for p in REGISTRY.values() if p.kind == "servo"
                 for k in p.mjx_values(one.values(p.name), 0.005))


def perturbed_model(base: mujoco.MjModel, robots: Robots, i: int) -> mujoco.MjModel:
    """A copy of ``base`` changed by robot ``i`` of ``robots`` (every model perturbation in
    registry order; identity values leave the model untouched)."""
    m = copy.copy(base)  # MjModel's copy is a full copy of its arrays
    for p in REGISTRY.values():
        if p.kind == "model":
            p.apply(m, {f: np.asarray(robots.fields[f])[i] for f in p.fields})
    return m


def servo_targets(targets: np.ndarray, robots: Robots, dt: float = 0.005) -> np.ndarray:
    """Servo targets ``[N, nu]`` as each robot's servos deliver them, ``[M, N, nu]`` (float64):
    every servo perturbation's filter in registry order (the lag, then the gear play). A zero
    lag or play leaves its joint's targets untouched, bit for bit."""
    u = np.asarray(targets, np.float64)
    y = np.repeat(u[None], robots.num, axis=0)
    for p in REGISTRY.values():
        if p.kind == "servo":
            y = p.filter(y, robots.values(p.name), dt)
    return y


def push_schedule(robots: Robots, num_steps: int, dt: float, duration: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """When and how hard each robot is pushed in a rollout of ``num_steps`` control steps of
    ``dt``: ``(start [M], stop [M], force [M])`` in s and N (``duration``: the robots').

    The push acts on the control steps k with ``start < k * dt < stop``: the ``n_push =
    max(1, round(duration / dt))`` steps from ``k0 = round(push_at * num_steps)``, with the
    edges half a step off the step times (``start = (k0 - 0.5) dt``, ``stop = (k0 + n_push -
    0.5) dt``) so that float rounding of the simulated time (float32 in MJX) cannot move them.
    A zero force is no push; a push running past the horizon is cut there."""
    duration = robots.push_duration if duration is None else duration
    if not (isinstance(num_steps, (int, np.integer)) and num_steps >= 1):
        raise ValueError(f"num_steps must be an int >= 1, got {num_steps!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"push duration must be > 0 (s), got {duration!r}")
    k0 = np.rint(np.asarray(robots.push_at, np.float64) * num_steps)
    n_push = max(1, round(duration / dt))
    return ((k0 - 0.5) * dt, (k0 + n_push - 0.5) * dt,
            np.asarray(robots.push_force, np.float64).copy())


def push_xfrc(base: mujoco.MjModel, robots: Robots, num_steps: int, dt: float,
              duration: float | None = None) -> np.ndarray:
    """The pushes as native MuJoCo's external forces: ``[M, num_steps, nbody * 6]`` (float64),
    row k of rollout i the ``xfrc_applied`` of control step k (per body ``[fx, fy, fz, tx, ty,
    tz]``, a force at the body's centre of mass): the push's force in the torso's ``fx`` on
    the steps of :func:`push_schedule`, zeros elsewhere."""
    start, stop, force = push_schedule(robots, num_steps, dt, duration)
    t = np.arange(num_steps) * dt
    on = (t[None] > start[:, None]) & (t[None] < stop[:, None])
    out = np.zeros((robots.num, num_steps, base.nbody, 6))
    out[:, :, base.body("torso").id, 0] = np.where(on, force[:, None], 0.0)
    return out.reshape(robots.num, num_steps, base.nbody * 6)


def model_fields(base: mujoco.MjModel, robots: Robots, dt: float = 0.005,
                 num_steps: int | None = None, push_duration: float | None = None
                 ) -> dict[str, np.ndarray]:
    """The robots as the batched fields of an MJX evaluation: a dict of ``[M, ...]`` arrays,
    the fields of :func:`model_field_names` of ``robots`` read off :func:`perturbed_model` (so
    MJX's robots are native MuJoCo's, value for value), the servo fields
    (:func:`servo_field_names`) and, when any robot is pushed, ``push_start, push_stop,
    push_force`` of :func:`push_schedule` for a rollout of ``num_steps`` control steps (then
    required)."""
    names = model_field_names(robots)
    rows = {k: [] for k in names}
    for i in range(robots.num):
        m = perturbed_model(base, robots, i)
        for k in names:
            rows[k].append(np.array(m.opt.gravity if k == "gravity" else getattr(m, k)))
    out = {k: np.stack(v) for k, v in rows.items()}
    for p in REGISTRY.values():
        if p.kind == "servo":
            out.update(p.mjx_values(robots.values(p.name), dt))
    if robots.pushes:
        if num_steps is None:
            raise ValueError("model_fields: pushes need the rollout's num_steps (control steps)")
        for k, v in zip(("push_start", "push_stop", "push_force"),
                        push_schedule(robots, num_steps, dt, push_duration), strict=True):
            out[k] = v
    return out
