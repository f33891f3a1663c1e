"""Eq. 12: the normalized, weighted ZMP deviation and joint torque, under the constraints.

``C = sum_i beta_f N(f_i) + beta_g N(g_i)`` over the sample poses, with
``f_i = 1/2 (x_zmp,i - x_zmp,i^d)^2`` (desired ZMP: the middle of the stable region) and
``g_i = sum_j |tau_ij|`` (the paper writes the plain sum; a signed sum would let opposite torques
cancel, so we sum magnitudes). The normalization operator N divides by the nominal gait's mean
value over its samples and the sum over samples becomes a mean, so the nominal gait costs exactly
``beta_f + beta_g = 1`` and the two terms are comparable whatever s_n and the number of steps.

Constraint rule (feasibility first, documented in docs/objective.md): a gait with any violation
gets ``INFEASIBLE + total violation``; a feasible gait gets ``min(C, FEASIBLE_CAP)``
(``FEASIBLE_CAP = INFEASIBLE / 2``; the bands are named in :mod:`edagait_jax.objective.bands`).
So an infeasible gait never ranks above a feasible one, and among infeasible gaits the smaller
violation ranks first, which drives the search back to the feasible set.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from edagait_jax.objective.bands import FEASIBLE_CAP, INFEASIBLE
from edagait_jax.objective.risk import NAMES as ROBUST_RISKS

UNSTABLE_VIOLATION = 1.0e3  # a simulator blow-up: worse than any fall
ZC_SUPPORTS = ("contact", "schedule")
# The sections of ObjectiveConfig: who reads each field. The "objective" fields are the physics
# of a gait's metrics and eq. 12 (what a simulator's compiled programs depend on); the others
# are read only by the search around it (the long-replay confirmation and its certification,
# the robust ranking over perturbed robots) and by the robustness check of the gait handed over,
# so changing them rebuilds nothing (runs.make_problem keys its cache by the objective section).
OBJECTIVE_SECTIONS = {
    "confirmation": ("replay_steps", "confirm_batch", "confirm_rounds", "w_replay",
                     "confirm_robots", "min_robustness", "certify_level", "certify_attempts"),
    "robust": ("robust_models", "robust_risk", "robust_level", "robust_seed", "robust_push",
               "robust_redraw"),
    "check": ("check_robots", "check_seed", "check_steps"),
}


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """Weights, tolerances and constraint weights of the objective.

    ``beta_f`` / ``beta_g`` are the defaults of eq. 12; the evaluator also takes ``beta_f`` as a
    traced argument so a study can vmap over it. Every tolerance is a field; its default is
    argued from a measured quantity of this robot in this simulator in docs/objective.md
    ("Tolerances").
    """

    beta_f: float = 0.5
    beta_g: float = 0.5
    # ZC (eq. 11): metres the ZMP may leave the support region before ZC counts. The support
    # region is that of the feet actually on the floor (contact sensors: ``zc_support =
    # "contact"``) or the one the phase schedule plans (``"schedule"``).
    zc_margin: float = 0.0
    zc_support: str = "contact"
    # Falls: hip height below this fraction of its start height, or |torso pitch| above this.
    fall_height_ratio: float = 0.7
    fall_pitch: float = math.pi / 4
    # GC1 (eq. 4): feet at least this share of a step apart at 0 and Ta+Tb.
    min_step_ratio: float = 0.8
    # GC1: metres the swing foot's lowest point may lie below the floor at a key pose (the servo
    # tracking error over the foot length; was a hard-coded 1 mm).
    gc1_floor_slack: float = 0.003
    # Progress: the robot covers at least this share of its nominal path.
    min_progress_ratio: float = 0.5
    # Scuffing: share of the swing phase, at each end, in which a swing-foot contact is toe-off
    # or touch-down rather than a scuff; a contact of the swing foot in the rest of the swing is.
    scuff_guard: float = 0.25
    # Long-replay confirmation (run drivers, native MuJoCo): a gait becomes the best so far only
    # after it walks this many steps; 0 turns the confirmation off.
    replay_steps: int = 100
    confirm_batch: int = 8  # long replays per round
    confirm_rounds: int = 4  # rounds per generation (at most batch * rounds replays)
    # Weights turning each violation (m, rad, rad/s, share) into one number.
    w_gc1: float = 100.0
    w_gc2: float = 10.0
    w_vc: float = 1.0
    w_zc: float = 100.0
    w_fall: float = 10.0
    w_progress: float = 10.0
    w_scuff: float = 10.0
    w_replay: float = 10.0
    # Robust evaluation (edagait_jax.robust; native MuJoCo, or MJX's lockstep evaluation with
    # batched models: P x K rollouts in one vmapped program): each gait is simulated on this
    # many perturbed robots, drawn once per run from robust_seed with the default ranges of
    # robots.Perturbations, and ranked by an aggregate of eq. 12 over them; a gait that is
    # infeasible on any of them is infeasible. 0: the exact model only (the paper's objective).
    robust_models: int = 0
    # The aggregate: "mean", "cvar" (mean of the worst 1 - robust_level share) or "worst" of
    # the K costs, or "exact": the exact model's cost, for gaits feasible on all K robots.
    robust_risk: str = "mean"
    robust_level: float = 0.75
    robust_seed: int = 0
    # Peak horizontal push on the torso of each robot (N; robots.Perturbations.push, one push
    # of 0.1 s at a random instant of the rollout); 0: no pushes (the default).
    robust_push: float = 0.0
    # Fresh robots every generation instead of the same K all run: generation g's K robots are
    # drawn from (robust_seed, a hash of generation g's population), so all P gaits of one
    # generation meet the same K robots (common random numbers: their ranking compares) while
    # no robot is met twice, and the run cannot fit a fixed set; the hash makes a resumed run
    # draw what the uninterrupted one drew.
    robust_redraw: bool = False
    # The robust long-replay confirmation: a would-be best gait must walk the replay_steps
    # replay on the exact model and on each of this many perturbed robots (drawn once from
    # (robust_seed, robots.CONFIRM_STREAM), default ranges); 0: the exact model only. Works with
    # or without robust_models: the ranking stays the objective's, what may become the best
    # so far (the gait handed over) must walk on robots other than the model.
    confirm_robots: int = 0
    # The chance-constrained confirmation (confirm.CertifiedReplay; --min-robustness): in (0, 1),
    # a would-be best gait must also be certified, on fresh perturbed robots of its own
    # (default ranges, robust_push), to walk on at least this share of robots: the one-sided
    # certify_level lower confidence bound (Clopper-Pearson) of the share it walks on must
    # reach it, tested sequentially (it stops at the falls that make it impossible, or once
    # the bound is reached). 0: off. Needs replay_steps > 0.
    min_robustness: float = 0.0
    certify_level: float = 0.95
    # The most candidates a generation the certification tries, cheapest first (the others are
    # deferred: they keep their rank but cannot become the best so far that generation).
    certify_attempts: int = 2
    # The robustness check of every gait handed over (optimize, sweep, evaluate): the share of
    # check_robots fresh perturbed robots (robots.Perturbations' default ranges, drawn from
    # check_seed, never a training seed) on which the gait walks check_steps steps in the long
    # replay, with its 95 % Wilson interval. 0 robots: no check.
    check_robots: int = 200
    check_seed: int = 12345
    check_steps: int = 100

    def __post_init__(self):
        for name in ("beta_f", "beta_g"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"ObjectiveConfig.{name} must lie in [0, 1], got {v!r}")
        if abs(self.beta_f + self.beta_g - 1.0) > 1e-9:
            raise ValueError(
                f"ObjectiveConfig: beta_f + beta_g must equal 1 (eq. 12), got "
                f"{self.beta_f} + {self.beta_g} = {self.beta_f + self.beta_g}"
            )
        if not 0.0 < self.fall_height_ratio < 1.0:
            raise ValueError(
                "ObjectiveConfig.fall_height_ratio must lie in (0, 1), got "
                f"{self.fall_height_ratio}"
            )
        if not 0.0 < self.fall_pitch < math.pi:
            raise ValueError(
                f"ObjectiveConfig.fall_pitch must lie in (0, pi), got {self.fall_pitch}")
        for name in ("min_step_ratio", "min_progress_ratio"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"ObjectiveConfig.{name} must lie in [0, 1], got {v}")
        for name in ("zc_margin", "gc1_floor_slack"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ObjectiveConfig.{name} must be a finite number >= 0, got {v}")
        if self.zc_support not in ZC_SUPPORTS:
            raise ValueError(f"ObjectiveConfig.zc_support must be one of {ZC_SUPPORTS}, got "
                             f"{self.zc_support!r}")
        if not 0.0 <= self.scuff_guard < 0.5:
            raise ValueError(f"ObjectiveConfig.scuff_guard must lie in [0, 0.5), got "
                             f"{self.scuff_guard}")
        if not (isinstance(self.replay_steps, int) and self.replay_steps >= 0):
            raise ValueError(f"ObjectiveConfig.replay_steps must be an int >= 0, got "
                             f"{self.replay_steps!r}")
        for name in ("confirm_batch", "confirm_rounds", "certify_attempts"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"ObjectiveConfig.{name} must be an int >= 1, got {v!r}")
        if not (isinstance(self.robust_models, int) and self.robust_models >= 0):
            raise ValueError(f"ObjectiveConfig.robust_models must be an int >= 0, got "
                             f"{self.robust_models!r}")
        if self.robust_risk not in ROBUST_RISKS:
            raise ValueError(f"ObjectiveConfig.robust_risk must be one of {ROBUST_RISKS}, got "
                             f"{self.robust_risk!r}")
        if not 0.0 <= self.robust_level < 1.0:
            raise ValueError(f"ObjectiveConfig.robust_level must lie in [0, 1), got "
                             f"{self.robust_level}")
        if not (isinstance(self.robust_seed, int) and self.robust_seed >= 0):
            raise ValueError(f"ObjectiveConfig.robust_seed must be an int >= 0, got "
                             f"{self.robust_seed!r}")
        for name, low in (("check_robots", 0), ("check_seed", 0), ("check_steps", 1),
                          ("confirm_robots", 0)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
                raise ValueError(f"ObjectiveConfig.{name} must be an int >= {low}, got {v!r}")
        if not (math.isfinite(self.min_robustness) and 0.0 <= self.min_robustness < 1.0):
            raise ValueError(f"ObjectiveConfig.min_robustness must lie in (0, 1) (0: off), got "
                             f"{self.min_robustness!r}")
        if self.min_robustness > 0 and self.replay_steps == 0:
            raise ValueError("ObjectiveConfig.min_robustness certifies gaits in the long "
                             "replay; it needs replay_steps > 0")
        if not 0.5 <= self.certify_level < 1.0:
            raise ValueError(f"ObjectiveConfig.certify_level must lie in [0.5, 1), got "
                             f"{self.certify_level!r}")
        if not isinstance(self.robust_redraw, bool):
            raise ValueError(f"ObjectiveConfig.robust_redraw must be true or false, got "
                             f"{self.robust_redraw!r}")
        if self.robust_models > 0 and not self.robust_redraw and (
                self.robust_seed == self.check_seed):
            raise ValueError(f"ObjectiveConfig.robust_seed = {self.robust_seed} is the check's "
                             "seed (check_seed): the robustness check must meet robots the run "
                             "did not optimize against; choose another robust_seed")
        if not (math.isfinite(self.robust_push) and self.robust_push >= 0):
            raise ValueError(f"ObjectiveConfig.robust_push must be a finite force >= 0 (N), "
                             f"got {self.robust_push!r}")
        for name in ("w_gc1", "w_gc2", "w_vc", "w_zc", "w_fall", "w_progress", "w_scuff",
                     "w_replay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ObjectiveConfig.{name} must be a finite number >= 0, got {v}")

    def section(self, name: str) -> dict:
        """The fields of one section (``"objective"``, ``"confirmation"``, ``"robust"``,
        ``"check"``; :data:`OBJECTIVE_SECTIONS`) and their values."""
        others = {f for fields in OBJECTIVE_SECTIONS.values() for f in fields}
        if name == "objective":
            return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                    if f.name not in others}
        if name not in OBJECTIVE_SECTIONS:
            raise ValueError(f"section must be objective or one of {tuple(OBJECTIVE_SECTIONS)},"
                             f" got {name!r}")
        return {f: getattr(self, f) for f in OBJECTIVE_SECTIONS[name]}

    def physics(self) -> tuple:
        """The objective section as a hashable key: what a problem's compiled metrics depend
        on (two configs with the same key build the same simulation and eq. 12)."""
        return tuple(sorted(self.section("objective").items()))

    def replace(self, **changes) -> ObjectiveConfig:
        return dataclasses.replace(self, **changes)


def zmp_deviation(zmp, desired):
    """``f_i`` of eq. 12: ``1/2 (x_zmp,i - x_zmp,i^d)^2`` per sample ``[S]`` (m^2).

    Departs from the paper in one line: the deviation is capped at 1 m, so that a gait whose ZMP
    runs away (a fall) cannot overflow the mean.
    """
    dev = jnp.clip(zmp - desired, -1.0, 1.0)
    return 0.5 * dev**2


def joint_torque(torque):
    """``g_i`` of eq. 12: ``sum_j |tau_ij|`` over the joints, ``torque [S, 6] -> [S]`` (N*m).

    The paper writes the plain sum; a signed sum would let opposite torques cancel.
    """
    return jnp.sum(jnp.abs(torque), axis=-1)


def combine(zmp_dev, torque, violation, beta_f, f_ref, g_ref):
    """Eq. 12 plus the feasibility-first rule, for one gait (all scalars, traced).

    ``zmp_dev`` and ``torque`` are the means of :func:`zmp_deviation` and :func:`joint_torque`
    over the samples, ``f_ref, g_ref`` the nominal gait's (the normalization N). Returns
    ``(fitness, C)``.
    """
    beta_g = 1.0 - beta_f
    c = beta_f * zmp_dev / f_ref + beta_g * torque / g_ref
    c = jnp.where(jnp.isfinite(c), c, FEASIBLE_CAP)
    feasible = violation <= 0.0
    return jnp.where(feasible, jnp.minimum(c, FEASIBLE_CAP), INFEASIBLE + violation), c
