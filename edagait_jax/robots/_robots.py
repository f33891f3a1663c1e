"""Robots as data: the ranges (:class:`Perturbations`), the drawn set (:class:`Robots`), the
seeded draws (:func:`sample`) and the seed streams of each use."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from edagait_jax.biped.spec import BipedSpec
from edagait_jax.robots._registry import REGISTRY

__all__ = ["CERTIFY_STREAM", "CHECK_STREAM", "CONFIRM_STREAM", "REDRAW_STREAM", "Perturbations",
           "Robots", "check_robots", "confirm_robots", "sample", "zero"]

# The stream tags of the robots' seeds (numpy SeedSequence entropy): a redrawn run's training
# robots come from (robust_seed, REDRAW_STREAM, population hash), the long-replay confirmation's
# from (robust_seed, CONFIRM_STREAM), the robustness check's from (check_seed, CHECK_STREAM), the
# fixed training robots from the plain int robust_seed: streams that cannot meet.
REDRAW_STREAM = 0x726F62  # "rob"
CONFIRM_STREAM = 0x636F6E  # "con"
CHECK_STREAM = 0x636B  # "ck"
CERTIFY_STREAM = 0x636572  # "cer": each candidate's certification robots (confirm.CertifiedReplay)


def _defaults() -> dict[str, Any]:
    return {k: v for p in REGISTRY.values() for k, v in p.settings.items()}


class Perturbations:
    """The ranges of the perturbed physics: one setting per registered perturbation's setting
    (:data:`edagait_jax.robots.REGISTRY`; the built-in ones in :mod:`edagait_jax.robots._builtin`),
    each defaulting to its entry's default. Immutable and hashable.

    >>> Perturbations(push=5.0).push
    5.0
    """

    __slots__ = ("_values",)

    def __init__(self, **settings):
        defaults = _defaults()
        unknown = sorted(set(settings) - set(defaults))
        if unknown:
            raise TypeError(f"Perturbations: no setting {', '.join(unknown)}; settings: "
                            f"{', '.join(defaults)}")
        values = {}
        for k, d in defaults.items():
            v = settings.get(k, d)
            values[k] = tuple(float(a) for a in v) if isinstance(d, tuple) else float(v)
        object.__setattr__(self, "_values", values)
        for p in REGISTRY.values():
            if p.validate is not None:
                p.validate(self.of(p.name))

    @staticmethod
    def defaults() -> dict[str, Any]:
        """``{setting: default}`` of every registered perturbation, in registry order."""
        return _defaults()

    def _all(self) -> dict[str, Any]:
        """Every setting of every registered perturbation: a perturbation registered after
        these ranges were made is at its default (its identity range, for every entry whose
        default leaves the model alone)."""
        return {**_defaults(), **object.__getattribute__(self, "_values")}

    def of(self, name: str) -> dict[str, Any]:
        """The settings of the perturbation ``name``."""
        values = self._all()
        return {k: values[k] for k in REGISTRY[name].settings}

    def as_dict(self) -> dict[str, Any]:
        """Every setting (JSON-ready: ranges as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._all().items()}

    def replace(self, **changes) -> Perturbations:
        return Perturbations(**{**self._all(), **changes})

    def __getattr__(self, name):
        try:
            return self._all()[name]
        except KeyError:
            raise AttributeError(f"Perturbations has no setting {name!r}") from None

    def __setattr__(self, name, value):
        raise AttributeError("Perturbations is immutable; use .replace()")

    def __eq__(self, other):
        return isinstance(other, Perturbations) and self._all() == other._all()

    def __hash__(self):
        return hash(tuple(self._all().items()))

    def __repr__(self):
        return "Perturbations(" + ", ".join(f"{k}={v!r}" for k, v in self._all().items()) + ")"


@jax.tree_util.register_pytree_node_class
class Robots:
    """M drawn robots: ``{field: [M, ...]}`` arrays, the fields of every registered
    perturbation (in registry order), and the push duration (s) of their pushes.

    Attribute access reads a field (``robots.mass_scale``); a pytree whose leaves are the
    fields (``push_duration`` is static).

    Built-in fields: ``mass_scale [M, 7]`` (links in :data:`LINKS` order), ``torso_com_shift
    [M]`` (m), ``friction [M]`` (NaN: the model's), ``kp_scale [M, 6]``, ``lag [M, 6]`` (s),
    ``backlash [M, 6]`` (rad), ``slope [M]`` (rad, positive uphill), ``push_at [M]`` (the
    push's start, a fraction of the horizon in ``[0.1, 0.9]``), ``push_force [M]`` (N, world x;
    0: no push).
    """

    __slots__ = ("fields", "push_duration")

    def __init__(self, fields: Mapping[str, Any], push_duration: float = 0.1):
        if not (math.isfinite(push_duration) and push_duration > 0):
            raise ValueError(f"push_duration must be > 0 (s), got {push_duration!r}")
        object.__setattr__(self, "fields", dict(fields))
        object.__setattr__(self, "push_duration", float(push_duration))

    def __getattr__(self, name):
        try:
            return object.__getattribute__(self, "fields")[name]
        except KeyError:
            raise AttributeError(f"Robots has no field {name!r}") from None

    def __setattr__(self, name, value):
        raise AttributeError("Robots is immutable")

    @property
    def num(self) -> int:
        """M, the number of robots."""
        return int(np.shape(next(iter(self.fields.values())))[0])

    @property
    def pushes(self) -> bool:
        """Whether any robot is pushed (a non-zero ``push_force``)."""
        return bool(np.any(np.asarray(self.fields["push_force"]) != 0))

    def values(self, name: str) -> dict[str, np.ndarray]:
        """The fields of perturbation ``name``, ``{field: [M, ...]}``."""
        return {f: self.fields[f] for f in REGISTRY[name].fields}

    def row(self, i: int) -> Robots:
        """Robot ``i`` as a set of one."""
        return self.rows(slice(i, i + 1))

    def rows(self, index) -> Robots:
        """The robots at ``index`` (a slice or index array) as a set."""
        return Robots({k: np.asarray(v)[index] for k, v in self.fields.items()},
                      self.push_duration)

    def replace(self, **fields) -> Robots:
        """These robots with the given fields replaced (``[M, ...]`` arrays)."""
        unknown = sorted(set(fields) - set(self.fields))
        if unknown:
            raise ValueError(f"Robots has no field {', '.join(unknown)}")
        return Robots({**self.fields, **fields}, self.push_duration)

    def tree_flatten(self):
        keys = tuple(self.fields)
        return tuple(self.fields[k] for k in keys), (keys, self.push_duration)

    @classmethod
    def tree_unflatten(cls, aux, leaves):
        keys, duration = aux
        return cls(dict(zip(keys, leaves, strict=True)), duration)

    def __repr__(self):
        return f"Robots(num={self.num}, fields={list(self.fields)})"


def zero(num: int = 1) -> Robots:
    """``num`` identity robots: the plain model, bit for bit."""
    out = {}
    for p in REGISTRY.values():
        out.update(p.identity(num))
    return Robots(out)


def sample(spec: BipedSpec, perturbations: Perturbations, num: int,
           seed: int | tuple[int, ...]) -> Robots:
    """Draw ``num`` robots, reproducibly from ``seed`` (numpy's PCG64 seeded by
    ``SeedSequence(seed)``: an int, or a tuple of ints for a stream of its own).

    The built-in perturbations draw from that one stream in registry order; each perturbation
    registered later draws from ``(*seed, its tag)`` of its own, so it moves no other field."""
    if not (isinstance(num, int) and num >= 1):
        raise ValueError(f"num must be an int >= 1, got {num!r}")
    entropy = list(seed) if isinstance(seed, tuple) else seed
    rng = np.random.default_rng(entropy)
    drawn = {}
    for p in REGISTRY.values():
        if p.own_stream:
            base = entropy if isinstance(entropy, list) else [entropy]
            r = np.random.default_rng([*base, p.stream_tag()])
        else:
            r = rng
        drawn.update(p.draw(r, perturbations.of(p.name), num, spec))
    return Robots(drawn, perturbations.push_duration)


def check_robots(spec: BipedSpec, num: int, seed: int) -> Robots:
    """The robots of the robustness check (:func:`edagait_jax.robust.check`): ``num`` draws of
    the default ranges from the check's own stream ``(seed, CHECK_STREAM)``, which no training
    draw uses."""
    return sample(spec, Perturbations(), num, (int(seed), CHECK_STREAM))


def confirm_robots(spec: BipedSpec, num: int, seed: int,
                   ranges: Perturbations | None = None) -> Robots:
    """The ``num`` robots of the robust long-replay confirmation: drawn once per run from
    ``(seed, CONFIRM_STREAM)`` with the training ``ranges`` (default: the default ranges),
    training robots of their own, never the check's."""
    return sample(spec, ranges or Perturbations(), num, (int(seed), CONFIRM_STREAM))
