"""Run configuration: one frozen dataclass tree for everything a gait optimization run needs.

``RunConfig(spec=BipedSpec, gait=GaitConfig, objective=ObjectiveConfig, robust=RobustConfig,
confirm=ConfirmConfig, check=CheckConfig, eda=EDAConfig)``: the robot, the gait, the physics of
eq. 12 (what a simulator's programs depend on), the search around it (robust training, the
long-replay confirmation, the robustness check; :mod:`edagait_jax.sections`) and the search
settings.

* :meth:`RunConfig.to_dict` / :meth:`RunConfig.from_dict` round-trip through JSON-able dicts
  (tuples become lists and come back as tuples; unknown keys are a ``ValueError``).
* :meth:`RunConfig.with_overrides` applies ``{"spec.total_mass": "4.6", "eda.population": 80}``:
  string values are parsed by the field's declared type (``float``, ``int``, ``str``,
  ``float | None`` with ``none``/``null``, ``tuple[float, float]`` as ``"a,b"`` or ``"[a, b]"``).
  Setting only one of ``objective.beta_f`` / ``objective.beta_g`` sets the other to one minus it
  (eq. 12 needs them to sum to 1). ``robust.ranges.NAME`` sets one perturbation range
  (every setting of :class:`~edagait_jax.robots.Perturbations`, whatever is registered).
  The keys of config files written before the search sections had their own
  (``objective.robust_models``, ``objective.check_robots``, ...) are read as their new keys
  (:data:`RENAMED_KEYS`), so old run folders resume and old command lines still work.
* :data:`PRESETS`: ``paper`` is Hu, Zhou & Sun's section VI setting. The paper writes
  "Q=40, P=20, alpha=0.01, 200 iterations"; Q selected out of P cannot exceed P, so we read it as
  *sample 40 individuals per generation, keep the 20 best* (``population=40, selected=20``).
  sigma0 (not given in the paper) is 0.02 rad around the nominal IK gait: with 0.05 rad over
  the 18 angles about nine in ten sampled gaits were infeasible (fell, scuffed or left the joint
  or step bounds) and the paper preset reached a best cost of 0.55; with 0.02 rad most samples
  are feasible by the end and it reached 0.41 and 0.44 (seeds 0 and 1).

This module does no I/O; building a config checks the nominal key poses with the planar
kinematics (imported on use).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import re
import typing
from typing import Any

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import ROBOT_WEIGHT, BipedSpec
from edagait_jax.eda import STRATEGY_INFO
from edagait_jax.objective.cost import ObjectiveConfig
from edagait_jax.robots import Perturbations
from edagait_jax.sections import CheckConfig, ConfirmConfig, RobustConfig
from edagait_jax.sim import backends
from edagait_jax.sim.precision import PRECISIONS

__all__ = ["PRESETS", "RENAMED_KEYS", "STRATEGY_NAMES", "STRATEGY_SETTINGS",
           "CheckConfig", "ConfigError", "ConfirmConfig", "EDAConfig", "RobustConfig",
           "RunConfig", "preset"]

STRATEGY_NAMES = tuple(STRATEGY_INFO)  # the registered strategies (edagait_jax.eda)


class ConfigError(ValueError):
    """A configuration key or value that is not allowed (always names the key and the rule)."""


def _check(cond: bool, name: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ConfigError(f"{name} = {value!r} is out of range: must be {allowed}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclasses.dataclass(frozen=True)
class EDAConfig:
    """Search settings.

    Attributes:
      strategy: EDA name (``pbilc`` as in the paper; ``umda``, ``emna``, ``cma_es``, ``ga``).
      population: individuals sampled per generation (the paper's 40), >= 2.
      selected: best individuals kept for eq. 14 (the paper's 20), in [2, population].
      learning_rate: alpha of eqs. 13-14, in (0, 1].
      sigma0: initial standard deviation (rad) of every key-pose angle around the nominal, > 0.
      generations: total generations of the run (the paper's 200), >= 1.
      seed: PRNG seed, >= 0.
      checkpoint_every: orbax checkpoint every this many generations (and at the end), >= 1.
      backend: simulator, ``auto`` (native MuJoCo on CPU, MJX on GPU), ``mjx`` or ``mujoco``.
      min_std: floor on sigma, >= 0.
      precision: MJX numerics (``auto``: float64 on a GPU, highest on a CPU; ``highest``: float32
        without TF32; ``default``: JAX's default matmul precision, TF32 on recent GPUs;
        ``float64``); native MuJoCo ignores it.
      deterministic: bit-reproducible GPU kernels (``--xla_gpu_deterministic_ops=true``, set
        by the CLI before JAX starts; slower on GPUs; CPUs are deterministic anyway).
      segments: MJX only: evaluate the horizon in this many pieces, carrying on only the gaits
        still standing (1 = one lockstep rollout, the default; ``gait.num_steps`` = one piece
        per step; see :mod:`edagait_jax.sim.segmented`); native MuJoCo ignores it.
    """

    strategy: str = "pbilc"
    population: int = 40
    selected: int = 20
    learning_rate: float = 0.01
    sigma0: float = 0.02
    generations: int = 200
    seed: int = 0
    checkpoint_every: int = 10
    backend: str = "auto"
    min_std: float = 0.0
    precision: str = "auto"
    deterministic: bool = False
    segments: int = 1

    def __post_init__(self):
        _check(self.strategy in STRATEGY_NAMES, "eda.strategy", self.strategy,
               f"one of {', '.join(STRATEGY_NAMES)}")
        _check(_is_int(self.population) and self.population >= 2, "eda.population",
               self.population, "an integer >= 2")
        _check(_is_int(self.selected) and 2 <= self.selected <= self.population, "eda.selected",
               self.selected, f"an integer in [2, population={self.population}]")
        _check(_is_num(self.learning_rate) and 0 < self.learning_rate <= 1,
               "eda.learning_rate", self.learning_rate, "a number in (0, 1]")
        _check(_is_num(self.sigma0) and self.sigma0 > 0, "eda.sigma0", self.sigma0,
               "a finite number > 0 (radians)")
        _check(_is_int(self.generations) and self.generations >= 1, "eda.generations",
               self.generations, "an integer >= 1")
        _check(_is_int(self.seed) and self.seed >= 0, "eda.seed", self.seed, "an integer >= 0")
        _check(_is_int(self.checkpoint_every) and self.checkpoint_every >= 1,
               "eda.checkpoint_every", self.checkpoint_every, "an integer >= 1")
        _check(self.backend in backends.names(), "eda.backend", self.backend,
               f"one of {', '.join(backends.names())}")
        _check(_is_num(self.min_std) and self.min_std >= 0, "eda.min_std", self.min_std,
               "a finite number >= 0")
        _check(self.precision in PRECISIONS, "eda.precision", self.precision,
               f"one of {', '.join(PRECISIONS)}")
        _check(isinstance(self.deterministic, bool), "eda.deterministic", self.deterministic,
               "true or false")
        _check(_is_int(self.segments) and self.segments >= 1, "eda.segments", self.segments,
               "an integer >= 1")

    def ignored_settings(self) -> dict[str, Any]:
        """The settings of :data:`STRATEGY_SETTINGS` that this section's strategy has no
        parameter for (:data:`edagait_jax.eda.STRATEGY_INFO`: CMA-ES and the GA take no
        ``selected``, ``learning_rate`` or ``min_std``) and that are set away from their
        defaults, as ``{field: value}``. A setting at its default is not counted: every config
        carries one. For ``selected`` both its default and ``max(2, population // 2)`` (what
        follows ``--population``, and what sweeps set) count as the default."""
        takes = STRATEGY_INFO[self.strategy].kwargs
        out = {}
        for name, keyword in STRATEGY_SETTINGS.items():
            value = getattr(self, name)
            defaults = {_EDA_DEFAULTS[name]}
            if name == "selected":
                defaults.add(max(2, self.population // 2))
            if keyword not in takes and value not in defaults:
                out[name] = value
        return out

    def strategy_kwargs(self) -> dict[str, Any]:
        """The keywords of :func:`edagait_jax.eda.make_strategy` this section gives its strategy
        (``num_selected``, ``learning_rate``, ``min_std``, those the strategy takes).

        Raises:
          ConfigError: in one line, naming each of :meth:`ignored_settings`.
        """
        ignored = self.ignored_settings()
        if ignored:
            given = " and ".join(f"eda.{k} = {v!r}" for k, v in ignored.items())
            keys = " and ".join(f"eda.{k}" for k in ignored)
            such = "such parameter" if len(ignored) == 1 else "such parameters"
            raise ConfigError(f"{self.strategy} ignores {given} (it has no {such}); drop {keys}")
        takes = STRATEGY_INFO[self.strategy].kwargs
        return {keyword: getattr(self, name) for name, keyword in STRATEGY_SETTINGS.items()
                if keyword in takes}


#: The search settings that some strategies take and others ignore, and the keyword of
#: :func:`edagait_jax.eda.make_strategy` each is.
STRATEGY_SETTINGS = {"selected": "num_selected", "learning_rate": "learning_rate",
                     "min_std": "min_std"}
_EDA_DEFAULTS = {f.name: f.default for f in dataclasses.fields(EDAConfig)}


SECTIONS: dict[str, type] = {
    "spec": BipedSpec, "gait": GaitConfig, "objective": ObjectiveConfig, "robust": RobustConfig,
    "confirm": ConfirmConfig, "check": CheckConfig, "eda": EDAConfig,
}

#: Keys of the configs written before the search around eq. 12 had sections of its own (one
#: ``objective`` section held them all), and the keys they are now.
RENAMED_KEYS = {
    "objective.robust_models": "robust.models", "objective.robust_risk": "robust.risk",
    "objective.robust_level": "robust.level", "objective.robust_seed": "robust.seed",
    "objective.robust_redraw": "robust.redraw", "objective.robust_push": "robust.ranges.push",
    "objective.replay_steps": "confirm.replay_steps", "objective.confirm_batch": "confirm.batch",
    "objective.confirm_rounds": "confirm.rounds", "objective.w_replay": "confirm.w_replay",
    "objective.confirm_robots": "confirm.robots",
    "objective.min_robustness": "confirm.min_robustness",
    "objective.certify_level": "confirm.certify_level",
    "objective.certify_attempts": "confirm.certify_attempts",
    "objective.check_robots": "check.robots", "objective.check_seed": "check.seed",
    "objective.check_steps": "check.steps",
}


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _ranges_fields(cls: type) -> list[str]:
    """The fields of a section that hold perturbation ranges (``robust.ranges``)."""
    return [f.name for f in dataclasses.fields(cls) if _hints(cls)[f.name] is Perturbations]


def _key_type(key: str) -> Any:
    """The declared type of a dotted key; ``SECTION.RANGES.SETTING`` is a perturbation
    setting's (a ``(low, high)`` pair where its default is one, else a number)."""
    section, name, *setting = key.split(".")
    if setting:
        default = Perturbations.defaults()[setting[0]]
        return tuple[float, float] if isinstance(default, tuple) else float
    return _hints(SECTIONS[section])[name]


def _section_dict(obj: Any) -> dict[str, Any]:
    """A section's fields, JSON-ready (tuples as lists, ranges as their settings)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, Perturbations):
            v = v.as_dict()
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _parse_value(key: str, tp: Any, value: Any) -> Any:
    """Parse ``value`` (a string from the command line, or a JSON value) as type ``tp``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)) and args:
        non_none = [a for a in args if a is not type(None)]
        if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null")):
            if type(None) in args:
                return None
        return _parse_value(key, non_none[0], value)
    if origin is tuple:
        if isinstance(value, str):
            text = value.strip()
            try:
                items = json.loads(text) if text.startswith("[") else text.split(",")
            except json.JSONDecodeError as e:
                raise ConfigError(f"{key}: cannot parse {value!r} as a list ({e.msg})") from e
        else:
            items = value
        if not isinstance(items, list | tuple):
            raise ConfigError(f"{key}: expected a pair like 'a,b', got {value!r}")
        elem = [a for a in args if a is not Ellipsis]
        if Ellipsis not in args and len(items) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(items)} ({value!r})")
        return tuple(_parse_value(key, elem[min(i, len(elem) - 1)], v)
                     for i, v in enumerate(items))
    if tp is bool:
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in ("1", "true", "yes", "on"):
            return True
        if text in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}: expected true/false, got {value!r}")
    if tp is int:
        if _is_int(value):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        try:
            return int(str(value).strip())
        except ValueError:
            raise ConfigError(f"{key}: expected an integer, got {value!r}") from None
    if tp is float:
        if _is_num(value) or (isinstance(value, float)):
            return float(value)
        try:
            out = float(str(value).strip())
        except ValueError:
            raise ConfigError(f"{key}: expected a number, got {value!r}") from None
        return out
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    return value


def _build(section: str, cls: type, values: dict[str, Any]) -> Any:
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:
        raise ConfigError(_keys_not_classes(str(e), section, cls)) from None


def _keys_not_classes(message: str, section: str, cls: type) -> str:
    """A section's error in config keys, not class names: ``BipedSpec.total_mass must ...``
    -> ``spec.total_mass must ...``; ``ObjectiveConfig: beta_f + ...`` -> ``objective: beta_f
    + ...``."""
    name = re.escape(cls.__name__)
    message = re.sub(rf"\b{name}\.", f"{section}.", message)
    message = re.sub(rf"\b{name}\b:?\s*", "", message)
    return message if message.startswith(f"{section}.") else f"{section}: {message}"


def _field_likeness(typed: str, field: str) -> float:
    """How much a typed field name looks like a field: difflib's ratio, raised where one is the
    other's start (``sigma`` of ``sigma0``, ``generation`` of ``generations``) or they share a
    word (``mass`` of ``total_mass``); 1 for the same words in another order."""
    if typed == field:
        return 2.0
    a, b = typed.split("_"), field.split("_")
    if sorted(a) == sorted(b):
        return 1.0
    score = difflib.SequenceMatcher(None, typed, field).ratio()
    if field.startswith(typed) or typed.startswith(field):
        score += 0.25
    if set(a) & set(b):
        score += 0.15
    return score


def unknown_key_message(key: str, valid: list[str]) -> str:
    """One line for an unknown dotted key: the closest valid keys (at most three, the closest
    first), or how keys look.

    Section and field are matched apart: a misspelt section (``objetive.beta_f``) is read as
    the closest one, and the fields are ranked by :func:`_field_likeness` within it, those of
    the other sections after (a field named without its section, ``beta_f``, or under another,
    ``eda.beta_f``, finds its key); suggestions well behind the best one are left out, so
    ``eda.populaton`` suggests ``eda.population`` alone, not whatever else looks a little alike.
    """
    section, dot, field = key.partition(".")
    if not dot:
        section, field = "", key
    sections = list(dict.fromkeys(k.split(".", 1)[0] for k in valid))
    if section and section not in sections:
        near = difflib.get_close_matches(section, sections, n=1, cutoff=0.6)
        section = near[0] if near else ""
    scored = []
    for order, k in enumerate(valid):
        s, f = k.split(".", 1)
        score = _field_likeness(field, f) - (0.0 if not section or s == section else 0.3)
        scored.append((-score, order, k))
    scored.sort()
    best = -scored[0][0] if scored else 0.0
    close = [k for neg, _, k in scored[:3] if -neg >= 0.6 and -neg >= best - 0.2]
    if close:
        return f"unknown config key {key!r}; did you mean {', '.join(close)}?"
    return (f"unknown config key {key!r}; keys are SECTION.FIELD with SECTION one of "
            f"{', '.join(SECTIONS)} (docs/cli.md lists the fields)")


_JSON_TYPES = {dict: "an object", list: "an array", str: "a string", int: "a number",
               float: "a number", bool: "true or false", type(None): "null"}


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything one run needs: robot, gait, objective and search settings."""

    spec: BipedSpec = dataclasses.field(default_factory=BipedSpec)
    gait: GaitConfig = dataclasses.field(default_factory=GaitConfig)
    objective: ObjectiveConfig = dataclasses.field(default_factory=ObjectiveConfig)
    robust: RobustConfig = dataclasses.field(default_factory=RobustConfig)
    confirm: ConfirmConfig = dataclasses.field(default_factory=ConfirmConfig)
    check: CheckConfig = dataclasses.field(default_factory=CheckConfig)
    eda: EDAConfig = dataclasses.field(default_factory=EDAConfig)

    def __post_init__(self):
        if self.robust.models > 0 and not self.robust.redraw and (
                self.robust.seed == self.check.seed):
            raise ConfigError(f"robust.seed = {self.robust.seed} is the check's seed "
                              "(check.seed): the robustness check must meet robots the run did "
                              "not optimize against; choose another robust.seed")
        try:
            self.gait.control_steps_per_step(self.spec.timestep)
            self.gait.sample_stride(self.spec.timestep)
        except ValueError as e:
            raise ConfigError(f"gait/spec: {e}") from None
        # The nominal key poses (inverse kinematics of the gait's hip and foot path) must exist
        # and fit the joint limits (GC2), or the search would start outside its own bounds.
        from edagait_jax.biped.gait import DECISION_NAMES, decision_bounds, nominal_decision

        try:
            x = nominal_decision(self.spec, self.gait)
        except ValueError as e:
            raise ConfigError(
                f"gait.hip_height/step_length/clearance: the nominal key poses cannot be reached "
                f"({e}); lower gait.hip_height or shorten gait.step_length") from None
        lo, hi = decision_bounds(self.spec)
        bad = [(n, v, a, b) for n, v, a, b in zip(DECISION_NAMES, x, lo, hi, strict=True)
               if not a <= v <= b]
        if bad:
            n, v, a, b = bad[0]
            raise ConfigError(
                f"the nominal key pose {n} = {v:.3f} rad lies outside its joint range "
                f"[{a}, {b}] (spec.*_range); widen the range or change the gait geometry "
                f"({len(bad)} angle(s) out of range)")

    # Introspection ---------------------------------------------------------------------------
    @staticmethod
    def keys() -> list[str]:
        """Every settable dotted key, e.g. ``spec.total_mass``, ``robust.ranges.mass`` (one a
        setting of every registered perturbation)."""
        out = []
        for s, cls in SECTIONS.items():
            ranges = _ranges_fields(cls)
            for f in dataclasses.fields(cls):
                if f.name in ranges:
                    out += [f"{s}.{f.name}.{k}" for k in Perturbations.defaults()]
                else:
                    out.append(f"{s}.{f.name}")
        return out

    # JSON ------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {s: _section_dict(getattr(self, s)) for s in SECTIONS}

    def to_json(self, **kw: Any) -> str:
        return json.dumps(self.to_dict(), **kw)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Builds a config from :meth:`to_dict` output; missing fields keep their defaults."""
        if not isinstance(data, dict):
            raise ConfigError(f"config must be a JSON object, got "
                              f"{_JSON_TYPES.get(type(data), 'something else')}")
        flat = {}
        for section, values in data.items():
            if section not in SECTIONS:
                raise ConfigError(f"unknown config section {section!r}; valid sections: "
                                  f"{', '.join(SECTIONS)}")
            if not isinstance(values, dict):
                raise ConfigError(f"config section {section!r} must be an object")
            ranges = _ranges_fields(SECTIONS[section])
            for k, v in values.items():
                if k in ranges and isinstance(v, dict):
                    flat.update({f"{section}.{k}.{name}": r for name, r in v.items()})
                else:
                    flat[f"{section}.{k}"] = v
        return cls().with_overrides(flat)

    # Overrides -------------------------------------------------------------------------------
    def with_overrides(self, overrides: dict[str, Any] | None = None) -> RunConfig:
        """A copy with dotted keys replaced; string values are parsed by the field's type.

        Raises:
          ConfigError: on an unknown key (the message names the closest valid keys), a value
            that does not parse, or a value out of range (the message names key, value and
            range).
        """
        overrides = {RENAMED_KEYS.get(k, k): v for k, v in (overrides or {}).items()}
        valid = self.keys()
        per_section: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
        for key, raw in overrides.items():
            if key not in valid:
                raise ConfigError(unknown_key_message(key, valid))
            section, name = key.split(".", 1)
            per_section[section][name] = _parse_value(key, _key_type(key), raw)
        obj = per_section["objective"]
        if "beta_f" in obj and "beta_g" not in obj:
            obj["beta_g"] = 1.0 - float(obj["beta_f"])
        elif "beta_g" in obj and "beta_f" not in obj:
            obj["beta_f"] = 1.0 - float(obj["beta_g"])
        parts = {}
        for section, cls in SECTIONS.items():
            current = {f.name: getattr(getattr(self, section), f.name)
                       for f in dataclasses.fields(cls)}
            changes = per_section[section]
            for field in _ranges_fields(cls):
                ranges = {k.split(".", 1)[1]: changes.pop(k) for k in list(changes)
                          if k.startswith(f"{field}.")}
                if ranges:
                    current[field] = _replace_ranges(f"{section}.{field}", current[field],
                                                     ranges)
            current.update(changes)
            parts[section] = _build(section, cls, current)
        return RunConfig(**parts)


def _replace_ranges(key: str, ranges: Perturbations, changes: dict[str, Any]) -> Perturbations:
    try:
        return ranges.replace(**changes)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e).replace("Perturbations.", f"{key}.")) from None


def _quick() -> RunConfig:
    return RunConfig(eda=EDAConfig(population=16, selected=8, generations=20,
                                   checkpoint_every=5))


PRESETS: dict[str, RunConfig] = {
    # Section VI of the paper: sample 40 keep 20, alpha 0.01, 200 generations, paper's masses.
    "paper": RunConfig(),
    # The same robot at the real Robo-Erectus weight of 4.6 kg (links scaled).
    "paper-4.6kg": RunConfig(spec=BipedSpec(total_mass=ROBOT_WEIGHT)),
    # A smoke test: 16 samples, keep 8, 20 generations.
    "quick": _quick(),
    # The cheapest gaits at the studies' knee (docs/presets.md, docs/results.md sections 4-5):
    # evosax CMA-ES, 40 samples a generation around the nominal at sigma0 0.02 rad, 100
    # generations (4,000 evaluations), native MuJoCo on the host's threads even on a GPU machine
    # (a population of 40 is latency on a GPU).
    "best": RunConfig(eda=EDAConfig(strategy="cma_es", generations=100, backend="mujoco")),
    # For a real robot (docs/presets.md, docs/results.md sections 9-10): the best preset's
    # CMA-ES for 300 generations over 8 perturbed robots redrawn every generation, ranked by
    # the exact model's eq. 12 among the gaits feasible on all 8; a gait becomes the best so
    # far only if it walks the 100-step replay on the exact model and on 32 perturbed robots.
    "robust": RunConfig(robust=RobustConfig(models=8, redraw=True, risk="exact"),
                        confirm=ConfirmConfig(robots=32),
                        eda=EDAConfig(strategy="cma_es", generations=300, backend="mujoco")),
}


def preset(name: str) -> RunConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return PRESETS[name]
