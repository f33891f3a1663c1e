"""The sections of a run's configuration that surround eq. 12: how the search meets perturbed
robots, how a would-be best gait is confirmed, and how the gait handed over is checked.

* :class:`RobustConfig` (``robust.*``): robust training, eq. 12 over ``models`` perturbed robots
  drawn from ``ranges`` (:class:`~edagait_jax.robots.Perturbations`: every registered
  perturbation's setting, so a new registry entry is trainable with no other edit);
* :class:`ConfirmConfig` (``confirm.*``): the long-replay confirmation of would-be best gaits
  (:mod:`edagait_jax.confirm`), on the exact model, on perturbed robots and, with
  ``min_robustness``, certified on fresh ones;
* :class:`CheckConfig` (``check.*``): the robustness check of every gait handed over.

None of them changes a simulator's compiled programs: those depend on the physics section
alone (:class:`~edagait_jax.objective.cost.ObjectiveConfig`, ``objective.*``). Each section is
validated in its own constructor; a rule that spans two sections (the check's seed against the
training robots' seed) is :class:`~edagait_jax.config.RunConfig`'s.
"""

from __future__ import annotations

import dataclasses
import math

from edagait_jax.objective.risk import NAMES as RISKS
from edagait_jax.robots import Perturbations

__all__ = ["CheckConfig", "ConfirmConfig", "RobustConfig"]


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _int_at_least(cls: str, name: str, v, low: int) -> None:
    if not (_is_int(v) and v >= low):
        raise ValueError(f"{cls}.{name} must be an int >= {low}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class RobustConfig:
    """Robust training (:mod:`edagait_jax.robust`): each gait is simulated on ``models``
    perturbed robots and ranked by an aggregate of eq. 12 over them; a gait infeasible on any
    of them is infeasible. ``models = 0`` is the exact model only (the paper's objective).

    Attributes:
      models: K, the perturbed robots each gait meets (native MuJoCo, or MJX's lockstep
        evaluation with batched models: P x K rollouts in one vmapped program), >= 0.
      risk: the aggregate of the K costs: ``"mean"``, ``"cvar"`` (mean of the worst
        ``1 - level`` share), ``"worst"``, or ``"exact"``: the exact model's cost, for the gaits
        feasible on all K (:data:`edagait_jax.objective.risk.NAMES`).
      level: the CVaR level, in [0, 1).
      seed: the training robots' seed (fixed robots: drawn once from it; redrawn ones and the
        confirmation's: streams of their own under it), >= 0.
      redraw: fresh robots every generation instead of the same K all run: generation g's K
        come from (seed, a hash of generation g's population), so all P gaits of a generation
        meet the same K robots (their ranking compares) while no robot is met twice, and a
        resumed run draws what the uninterrupted one drew.
      ranges: the perturbation ranges the training, confirmation and certification robots are
        drawn from (default: :class:`~edagait_jax.robots.Perturbations`' defaults, no push);
        ``robust.ranges.NAME`` for each of its settings.
    """

    models: int = 0
    risk: str = "mean"
    level: float = 0.75
    seed: int = 0
    redraw: bool = False
    ranges: Perturbations = dataclasses.field(default_factory=Perturbations)

    def __post_init__(self):
        _int_at_least("RobustConfig", "models", self.models, 0)
        if self.risk not in RISKS:
            raise ValueError(f"RobustConfig.risk must be one of {RISKS}, got {self.risk!r}")
        if not (isinstance(self.level, int | float) and 0.0 <= self.level < 1.0):
            raise ValueError(f"RobustConfig.level must lie in [0, 1), got {self.level!r}")
        _int_at_least("RobustConfig", "seed", self.seed, 0)
        if not isinstance(self.redraw, bool):
            raise ValueError(f"RobustConfig.redraw must be true or false, got {self.redraw!r}")
        if not isinstance(self.ranges, Perturbations):
            raise ValueError(f"RobustConfig.ranges must be a Perturbations, got "
                             f"{type(self.ranges).__name__}")


@dataclasses.dataclass(frozen=True)
class ConfirmConfig:
    """The long-replay confirmation (:class:`~edagait_jax.confirm.ConfirmedObjective`): a gait
    becomes the best so far only after it walks ``replay_steps`` steps in native MuJoCo.

    Attributes:
      replay_steps: steps of the long replay, >= 0 (0: no confirmation).
      batch: long replays a round, >= 1.
      rounds: rounds a generation (at most ``batch * rounds`` replays), >= 1.
      w_replay: the weight of the ``replay`` violation (a replayed gait that falls at step k
        gets ``INFEASIBLE + w_replay (1 - k / replay_steps)``), >= 0.
      robots: the robust confirmation: a would-be best gait must also walk the replay on each
        of this many perturbed robots (drawn once from the robust section's seed, a stream of
        their own), >= 0.
      train_ranges: the confirmation's and certification's robots are drawn from the robust
        section's ranges (True, the default) or from the default ranges (False: train on a
        wider box or under pushes, confirm on the box the check measures).
      min_robustness: the chance-constrained confirmation (``--min-robustness``;
        :class:`~edagait_jax.confirm.CertifiedReplay`): in (0, 1), a would-be best gait must
        be certified, on fresh perturbed robots of its own, to walk on at least this share of
        robots (one-sided Clopper-Pearson bounds, tested sequentially in two looks);
        0: off. Needs ``replay_steps > 0``.
      certify_level: the certificate's confidence over both of its looks, in [0.5, 1)
        (:func:`~edagait_jax.confirm.certificate_design`).
      certify_attempts: the most candidates a generation the certification tries, cheapest
        first (the others are deferred), >= 1.
    """

    replay_steps: int = 100
    batch: int = 8
    rounds: int = 4
    w_replay: float = 10.0
    robots: int = 0
    min_robustness: float = 0.0
    certify_level: float = 0.95
    certify_attempts: int = 2
    train_ranges: bool = True

    def __post_init__(self):
        _int_at_least("ConfirmConfig", "replay_steps", self.replay_steps, 0)
        if not isinstance(self.train_ranges, bool):
            raise ValueError(f"ConfirmConfig.train_ranges must be true or false, got "
                             f"{self.train_ranges!r}")
        for name in ("batch", "rounds", "certify_attempts"):
            _int_at_least("ConfirmConfig", name, getattr(self, name), 1)
        _int_at_least("ConfirmConfig", "robots", self.robots, 0)
        if not (math.isfinite(self.w_replay) and self.w_replay >= 0):
            raise ValueError(f"ConfirmConfig.w_replay must be a finite number >= 0, got "
                             f"{self.w_replay!r}")
        if not (math.isfinite(self.min_robustness) and 0.0 <= self.min_robustness < 1.0):
            raise ValueError(f"ConfirmConfig.min_robustness must lie in (0, 1) (0: off), got "
                             f"{self.min_robustness!r}")
        if self.min_robustness > 0 and self.replay_steps == 0:
            raise ValueError("ConfirmConfig.min_robustness certifies gaits in the long replay; "
                             "it needs confirm.replay_steps > 0")
        if not 0.5 <= self.certify_level < 1.0:
            raise ValueError(f"ConfirmConfig.certify_level must lie in [0.5, 1), got "
                             f"{self.certify_level!r}")


@dataclasses.dataclass(frozen=True)
class CheckConfig:
    """The robustness check of every gait handed over (optimize, sweep, evaluate): the share of
    ``robots`` fresh perturbed robots (the default ranges, drawn from ``seed``'s own stream,
    never a training one) on which the gait walks ``steps`` steps, with its 95 % Wilson
    interval.

    Attributes:
      robots: robots of the check, >= 0 (0: no check).
      seed: the check's seed, >= 0.
      steps: steps of each replay, >= 1.
    """

    robots: int = 200
    seed: int = 12345
    steps: int = 100

    def __post_init__(self):
        _int_at_least("CheckConfig", "robots", self.robots, 0)
        _int_at_least("CheckConfig", "seed", self.seed, 0)
        _int_at_least("CheckConfig", "steps", self.steps, 1)
