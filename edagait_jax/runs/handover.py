"""The hand-over of a search's best gaits: what every run does between its last generation and
its gait file, once for ``edagait optimize`` and ``edagait sweep`` alike.

1. eq. 12 and the long replay of each best gait and of the nominal (``confirm.replay_steps``
   steps in native MuJoCo, as the gait file plays);
2. with ``confirm.min_robustness`` = R > 0, each best gait's certificate on fresh robots of its
   own (:meth:`edagait_jax.confirm.ConfirmedObjective.certify`);
3. with ``check.robots`` > 0, the robustness check of every best gait on the same held-out
   robots (:func:`edagait_jax.robust.check`).

The callers write the files (``best_gait.json``, ``config.json``); the steps' progress goes to
``say`` (a line) and ``phase`` (a :class:`~edagait_jax.progress.Phase` or nothing), and
``on_stage`` hears which step is under way (what an interruption records).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable

import numpy as np

from edagait_jax.config import RunConfig
from edagait_jax.runs.build import check_gaits, evaluate_gaits
from edagait_jax.runs.gaitfile import certificate_line, check_line

__all__ = ["HandOver", "hand_over"]

STAGES = {"replay": "the long replay of the best gait",
          "certificate": "the certificate of the best gait",
          "check": "the robustness check"}


@dataclasses.dataclass(frozen=True)
class HandOver:
    """What :func:`hand_over` measured, one entry per best gait.

    Attributes:
      metrics: eq. 12's metrics and the long replay of each best gait (dicts of floats).
      nominal: the same of the nominal gait.
      certificates: each gait's certificate, or None (no certification asked).
      checks: each gait's robustness check, or None (the check is off).
    """

    metrics: list[dict]
    nominal: dict
    certificates: list[dict | None]
    checks: list[dict | None]


def _quiet(text: str) -> None:
    del text


def _no_phase(desc: str, unit: str = "items"):
    del desc, unit
    return contextlib.nullcontext()


def hand_over(cfg: RunConfig, prob, objective, best: np.ndarray, nominal: np.ndarray, *,
              say: Callable[[str], None] = _quiet, phase=_no_phase,
              on_stage: Callable[[str], None] = _quiet, writing: str | None = None) -> HandOver:
    """The hand-over of the best gaits ``best [G, D]`` of runs of ``cfg`` on problem ``prob``,
    whose search objective (:func:`edagait_jax.runs.build.host_objective`) is ``objective``.

    Args:
      say: one line for each step (the driver's and the sweep's progress lines).
      phase: ``phase(desc, unit) -> context`` yielding a progress callback or None.
      on_stage: called with :data:`STAGES`' sentence as each step starts.
      writing: the file the caller writes afterwards, named in the first line.
    """
    best = np.atleast_2d(np.asarray(best, np.float64))
    steps = cfg.confirm.replay_steps
    on_stage(STAGES["replay"])
    g = best.shape[0]
    say((f"replaying the best and the nominal gait{'s' * (g > 1)} for {steps} steps in plain "
         "MuJoCo" if steps > 0 else "evaluating the best and the nominal gait")
        + (f"; writing {writing}" if writing else ""))
    with phase("long replay" + "s" * (g > 1)):
        *metrics, nominal_m = evaluate_gaits(prob, np.concatenate([best, nominal[None]]), steps)
    certificates: list[dict | None] = [None] * g
    if cfg.confirm.min_robustness > 0:
        on_stage(STAGES["certificate"])
        say(f"certifying the best gait{'s' * (g > 1)} (>= {cfg.confirm.min_robustness:g} of "
            f"perturbed robots, its own robots)")
        with phase("certificate"):
            certificates = [objective.certify(x) for x in best]
        for c in certificates:
            say(certificate_line(c))
    checks: list[dict | None] = [None] * g
    if cfg.check.robots > 0:
        on_stage(STAGES["check"])
        c = cfg.check
        say(f"robustness check: replaying the best gait{'s' * (g > 1)} on {c.robots} fresh "
            f"perturbed robots for {c.steps} steps (--no-check skips it)")
        with phase("robustness check", "replays") as report:
            checks = check_gaits(prob, best, c, on_progress=report)
        for r in checks:
            say(f"robustness: {check_line(r)}, {r['wall_s']:.1f} s")
    return HandOver(metrics, nominal_m, certificates, checks)
