"""Robots as data: how a robot may differ from the model, drawn reproducibly, consumed by every
simulator.

* :data:`REGISTRY` of :class:`Perturbation` objects (the built-in eight in
  :mod:`edagait_jax.robots._builtin`: link masses, torso CoM, friction, servo gain, servo lag,
  gear backlash, floor slope, a push on the torso; then the contact stiffness of
  :mod:`edagait_jax.robots._contact`, on a stream of its own); :func:`register` adds one;
* :class:`Perturbations`, the ranges; :class:`Robots`, M drawn robots (a pytree of ``[M, ...]``
  arrays); :func:`sample` draws them from a seed, :func:`zero` is the plain model;
* how robots act: :func:`perturbed_model` (native ``MjModel``), :func:`model_fields` (MJX's
  batched model fields), :func:`servo_targets`, :func:`push_schedule` and :func:`push_xfrc`.

The simulators take robots (``Simulator.evaluate(decisions, per_gait, robots)``,
``Replay(...)(decisions, robots)``); nothing else needs to know what a perturbation does.
"""

# Registers the built-in perturbations, then the contact (on a stream of its own).
from edagait_jax.robots import _builtin, _contact  # noqa: F401
from edagait_jax.robots._apply import (
    model_field_names,
    model_fields,
    perturbed_model,
    push_schedule,
    push_xfrc,
    servo_field_names,
    servo_targets,
)
from edagait_jax.robots._builtin import LINKS, NUM_JOINTS
from edagait_jax.robots._registry import KINDS, REGISTRY, Perturbation, register, unregister
from edagait_jax.robots._robots import (
    CERTIFY_STREAM,
    CHECK_STREAM,
    CONFIRM_STREAM,
    REDRAW_STREAM,
    Perturbations,
    Robots,
    check_robots,
    confirm_robots,
    sample,
    zero,
)

__all__ = [
    "CERTIFY_STREAM", "CHECK_STREAM", "CONFIRM_STREAM", "KINDS", "LINKS", "NUM_JOINTS",
    "REDRAW_STREAM", "REGISTRY", "Perturbation", "Perturbations", "Robots", "check_robots",
    "confirm_robots",
    "model_field_names", "model_fields", "perturbed_model", "push_schedule", "push_xfrc",
    "register", "sample", "servo_field_names", "servo_targets", "unregister", "zero",
]
