"""The registry of perturbations: one small object per way a robot may differ from the model.

A :class:`Perturbation` says everything about one kind of difference: its settings (ranges) and
their defaults, how a set of M robots draws it, its identity (the plain model), and how it acts:

* ``"model"``: it changes the ``MjModel`` (``apply(model, row)``, in place) and so the
  ``mjx.Model`` fields it names in ``mjx_fields``, read off the changed native model, so that MJX's
  robots are native MuJoCo's value for value (:func:`edagait_jax.robots.model_fields`);
* ``"servo"``: it changes the servo targets the joints see (``filter(targets [M, N, nu], values,
  dt)``), natively and, through ``mjx_values``, as per-joint fields of MJX's servo filter
  (:func:`edagait_jax.sim.mjx.servo_filter`);
* ``"push"``: it pushes the torso (the rollout's external forces,
  :func:`edagait_jax.robots.push_schedule` and :func:`edagait_jax.robots.push_xfrc`).

:data:`REGISTRY` holds them in order. The built-in eight draw from one random stream in that
order (the order they have always been drawn in, so a seed gives the robots it always gave); a
perturbation registered later (:func:`register`) draws from a stream of its own, tagged by its
name, so adding one never moves the robots of the others.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["KINDS", "REGISTRY", "Perturbation", "register", "unregister"]

KINDS = ("model", "servo", "push")


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """One way a robot differs from the model.

    Attributes:
      name: the perturbation's name (its registry key).
      settings: ``{setting: default}``: the ranges a user sets (``Perturbations(**settings)``,
        ``edagait robustness --set NAME=...``); a tuple default is a ``(low, high)`` range.
      fields: ``{field: trailing shape}`` of the arrays it draws into :class:`Robots` (each
        ``[M, *shape]``); a shape may name ``"links"`` (7) or ``"joints"`` (6).
      draw: ``draw(rng, settings, num, spec) -> {field: [num, ...]}`` (``settings`` this
        perturbation's, a dict).
      identity: ``identity(num) -> {field: [num, ...]}``: the values that leave the model alone.
      kind: ``"model"``, ``"servo"`` or ``"push"`` (module docstring).
      apply: model kind: ``apply(model, values)`` changes an ``MjModel`` in place by one robot's
        ``values`` (``{field: [...]}``), leaving it untouched (bit for bit) at the identity.
      mjx_fields: model kind: the ``mjx.Model`` fields ``apply`` changes (``"gravity"`` stands
        for ``opt.gravity``).
      filter: servo kind: ``filter(targets [M, N, nu], values {field: [M, ...]}, dt) ->
        targets``, float64; the identity leaves targets untouched bit for bit.
      mjx_values: servo kind: ``mjx_values(values, dt) -> {mjx field: [M, nu]}``.
      validate: ``validate(settings)`` raises ValueError on a bad setting.
      own_stream: draws from a stream of its own (every perturbation registered after the
        built-in eight); False: the shared stream, in registry order.
    """

    name: str
    settings: Mapping[str, Any]
    fields: Mapping[str, tuple]
    draw: Callable[..., dict]
    identity: Callable[[int], dict]
    kind: str = "model"
    apply: Callable[..., None] | None = None
    mjx_fields: tuple[str, ...] = ()
    filter: Callable[..., np.ndarray] | None = None
    mjx_values: Callable[..., dict] | None = None
    validate: Callable[[Mapping], None] | None = None
    own_stream: bool = True

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Perturbation {self.name!r}: kind must be one of {KINDS}, got "
                             f"{self.kind!r}")
        if self.kind == "model" and (self.apply is None or not self.mjx_fields):
            raise ValueError(f"Perturbation {self.name!r}: a model perturbation needs apply "
                             "and mjx_fields")
        if self.kind == "servo" and (self.filter is None or self.mjx_values is None):
            raise ValueError(f"Perturbation {self.name!r}: a servo perturbation needs filter "
                             "and mjx_values")

    def stream_tag(self) -> int:
        """The tag of its own stream (crc32 of its name)."""
        return zlib.crc32(self.name.encode())


REGISTRY: dict[str, Perturbation] = {}


def register(p: Perturbation) -> Perturbation:
    """Adds ``p`` to :data:`REGISTRY` (after the others); returns it. Its settings and fields
    must be new names."""
    if p.name in REGISTRY:
        raise ValueError(f"a perturbation named {p.name!r} is registered already")
    taken_s = {s for q in REGISTRY.values() for s in q.settings}
    taken_f = {f for q in REGISTRY.values() for f in q.fields}
    if taken_s & set(p.settings) or taken_f & set(p.fields):
        raise ValueError(f"perturbation {p.name!r}: settings or fields "
                         f"{sorted((taken_s & set(p.settings)) | (taken_f & set(p.fields)))} "
                         "are another perturbation's")
    REGISTRY[p.name] = p
    return p


def unregister(name: str) -> None:
    """Removes a perturbation registered with :func:`register` (e.g. a test's own)."""
    p = REGISTRY.get(name)
    if p is None:
        raise KeyError(name)
    if not p.own_stream:
        raise ValueError(f"{name!r} is a built-in perturbation")
    del REGISTRY[name]


def uniform(rng: np.random.Generator, lo: float, hi: float, shape) -> np.ndarray:
    """``rng.uniform(lo, hi, shape)``, or the constant ``lo`` without a draw when ``hi <= lo``."""
    return rng.uniform(lo, hi, shape) if hi > lo else np.full(shape, float(lo))
