"""The objective a search ranks gaits by, built from a problem and the sections around eq. 12.

    objective = search_objective(problem, cfg.robust, cfg.confirm)
    result = optimize(objective, strategy, key, mean, sigma0, generations)

This is the one builder of the search objective: ``edagait optimize``, ``sweep`` and the
library call it alike, so a problem built in Python from a config ranks gaits exactly as the
command line does with that config.
"""

from __future__ import annotations

from collections.abc import Sequence

from edagait_jax import robots, robust
from edagait_jax.confirm import ConfirmedObjective
from edagait_jax.sections import ConfirmConfig, RobustConfig

__all__ = ["search_objective"]


def ranked_objective(problem, robust_cfg: RobustConfig | None = None):
    """What a search ranks by before the confirmation: the problem itself (eq. 12 on the exact
    model), or over ``robust_cfg.models`` > 0 perturbed robots a
    :class:`~edagait_jax.robust.RobustProblem` (its ``risk`` and ``level``; robots drawn from
    ``ranges``, once from ``seed`` or every generation with ``redraw``)."""
    r = robust_cfg or RobustConfig()
    if r.models <= 0:
        return problem
    fixed = robots.sample(problem.spec, r.ranges, r.models, r.seed)
    return robust.RobustProblem(problem, fixed, r.risk, r.level,
                                redraw=r.ranges if r.redraw else None, redraw_seed=r.seed)


def search_objective(problem, robust_cfg: RobustConfig | None = None,
                     confirm: ConfirmConfig | None = None,
                     aux_names: Sequence[str] | None = None) -> ConfirmedObjective:
    """The objective ``edagait optimize`` ranks gaits by: :func:`ranked_objective` (eq. 12
    with the feasibility-first rule, on the exact model or over perturbed robots) with the
    long-replay confirmation of the would-be best gaits
    (:class:`~edagait_jax.confirm.ConfirmedObjective`: ``confirm.replay_steps`` on the exact
    model, on ``confirm.robots`` perturbed robots too, certified at ``confirm.min_robustness``).
    A host objective taking ``best_so_far`` (:class:`~edagait_jax.loop.DeclaredObjective`).

    Args:
      problem: a :class:`~edagait_jax.problem.BipedProblem`.
      robust_cfg: the run's robust section (default: the exact model only).
      confirm: the run's confirmation section (default: the 100-step replay on the exact
        model).
      aux_names: the metrics it returns beside the fitness (default: ZMP deviation, torque,
        violation, steps walked, distance), each ``[P]``.
    """
    ranked = ranked_objective(problem, robust_cfg)
    kw = {} if aux_names is None else {"aux_names": tuple(aux_names)}
    return ConfirmedObjective(ranked, confirm, robust_cfg, **kw)
