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

UNSTABLE_VIOLATION = 1.0e3  # a simulator blow-up: worse than any fall
ZC_SUPPORTS = ("contact", "schedule")


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """Weights, tolerances and constraint weights of the objective: the physics of a gait's
    metrics and eq. 12, all that a simulator's compiled programs depend on (a problem is cached
    by this value; the search around it has sections of its own, :mod:`edagait_jax.config`).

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
    # ZC on a pushed robot (robust.ranges.push > 0): None asks eq. 11 on every sample; a number
    # r >= 0 leaves out the samples while the push acts and r seconds after it. Eq. 11 is the
    # undisturbed gait's criterion: a push drives the centre of pressure (the ZMP with the
    # push's term, zmp.py) to the foot's edge, the foot rolls and the robot recovers, and
    # "feasible on every training robot" would then ask a gait never to roll a foot under a
    # push, which 4 N pushes make infeasible for most gaits. Falls still count.
    zc_push_recovery: float | None = None
    # Falls: hip height below this fraction of its start height, or |torso pitch| above this.
    fall_height_ratio: float = 0.7
    fall_pitch: float = math.pi / 4
    # GC1 (eq. 4): feet at least this share of a step apart at 0 and Ta+Tb.
    min_step_ratio: float = 0.8
    # GC1: metres the swing foot's lowest point may lie below the floor at a key pose (the servo
    # tracking error over the foot length).
    gc1_floor_slack: float = 0.003
    # Progress: the robot covers at least this share of its nominal path.
    min_progress_ratio: float = 0.5
    # Scuffing: share of the swing phase, at each end, in which a swing-foot contact is toe-off
    # or touch-down rather than a scuff; a contact of the swing foot in the rest of the swing is.
    scuff_guard: float = 0.25
    # Weights turning each violation (m, rad, rad/s, share) into one number.
    w_gc1: float = 100.0
    w_gc2: float = 10.0
    w_vc: float = 1.0
    w_zc: float = 100.0
    w_fall: float = 10.0
    w_progress: float = 10.0
    w_scuff: float = 10.0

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
        r = self.zc_push_recovery
        if r is not None and not (isinstance(r, (int, float)) and math.isfinite(r) and r >= 0):
            raise ValueError("ObjectiveConfig.zc_push_recovery must be None or a finite number "
                             f">= 0 (s), got {r!r}")
        if self.zc_support not in ZC_SUPPORTS:
            raise ValueError(f"ObjectiveConfig.zc_support must be one of {ZC_SUPPORTS}, got "
                             f"{self.zc_support!r}")
        if not 0.0 <= self.scuff_guard < 0.5:
            raise ValueError(f"ObjectiveConfig.scuff_guard must lie in [0, 0.5), got "
                             f"{self.scuff_guard}")
        for name in ("w_gc1", "w_gc2", "w_vc", "w_zc", "w_fall", "w_progress", "w_scuff"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ObjectiveConfig.{name} must be a finite number >= 0, got {v}")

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
