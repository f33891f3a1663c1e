"""Objects from a config: the problem, the strategy, the host objective, gait metrics."""

from __future__ import annotations

import contextlib
import copy
import io
from collections.abc import Callable
from typing import Any

import numpy as np

from edagait_jax.biped.gait import NUM_DIMS
from edagait_jax.config import ConfigError, RunConfig
from edagait_jax.eda import Strategy
from edagait_jax.runs.files import AUX_NAMES, REPORT_METRICS

# ----------------------------------------------------------------------------------------------
# Problem, strategy, objective from a config.


_PROBLEMS: dict[Any, Any] = {}
_STRATEGIES: dict[Any, Any] = {}


def make_problem(cfg: RunConfig, reference: tuple[float, float] | None = None,
                 backend: str | None = None):
    """The BipedProblem of a config (raises ConfigError when the robot cannot be built).

    Problems are cached per (spec, gait, the physics section ``objective``, backend,
    precision, segments) within the process, so that repeated runs (sweeps, resume, tests)
    reuse the compiled JAX functions; the sections around eq. 12 (robust, confirm, check) are
    not the problem's, so configs that differ only there share one problem. The cached one
    keeps the reference it computed from its nominal gait. A given
    ``reference`` (a run's or a gait file's) comes back on a shallow copy that shares the
    simulator and its compiled programs, so the cached problem is never changed under other
    callers.
    """
    with contextlib.redirect_stdout(io.StringIO()):  # mujoco.mjx prints "Failed to import warp"
        from edagait_jax.problem import BipedProblem

    key = (cfg.spec, cfg.gait, cfg.objective, backend or cfg.eda.backend, cfg.eda.precision,
           cfg.eda.segments)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = _build_problem(BipedProblem, cfg, backend)
        if len(_PROBLEMS) > 8:
            _PROBLEMS.pop(next(iter(_PROBLEMS)))
    prob = _PROBLEMS[key]
    if reference is not None:
        prob = copy.copy(prob)
        prob.reference = (float(reference[0]), float(reference[1]))
    return prob


def _build_problem(cls, cfg: RunConfig, backend: str | None):
    try:
        prob = cls(spec=cfg.spec, gait=cfg.gait, objective=cfg.objective,
                   backend=backend or cfg.eda.backend, precision=cfg.eda.precision,
                   segments=cfg.eda.segments)
        prob.nominal()  # IK of the nominal gait: fails when the geometry is out of reach
        _ = prob.mjcf
        # The reference of eq. 12: refuses (one line) when the nominal gait is infeasible.
        prob.ensure_reference(cfg.eda.population)
    except (ValueError, ModuleNotFoundError) as e:  # ModuleNotFoundError: spec.mjx_impl=warp
        raise ConfigError(str(e)) from None
    return prob


def check_robust(cfg: RunConfig) -> None:
    """Refuses (ConfigError, before anything compiles) a robust run the robust evaluation does
    not cover: ``robust.models > 0`` where the backend's simulator takes no robots at
    ``eda.segments`` (MJX's segmented evaluation; its lockstep evaluation and the native backend
    take them: :meth:`edagait_jax.sim.backends.Backend.supports_robots`)."""
    if cfg.robust.models <= 0:
        return
    from edagait_jax.sim import backends

    if not backends.resolve(cfg.eda.backend).supports_robots(cfg.eda.segments):
        raise ConfigError("robust.models: the robust evaluation on MJX runs in "
                          "lockstep; set eda.segments=1 (the segmented evaluation has no "
                          "batched models)")


def strategy_from_config(cfg: RunConfig, prob) -> Strategy:
    """The strategy of a config (cached per spec and search settings within the process).

    Raises:
      ConfigError: on a search setting the strategy has no parameter for, set away from its
        default (:meth:`~edagait_jax.config.EDAConfig.ignored_settings`: ``eda.learning_rate``
        for CMA-ES, say), and on what the strategy's factory refuses.
    """
    from edagait_jax.eda import make_strategy as _make

    e = cfg.eda
    settings = e.strategy_kwargs()  # refuses the settings the strategy would ignore
    key = (cfg.spec, e.strategy, e.population, e.selected, e.learning_rate, e.min_std)
    if key in _STRATEGIES:
        return _STRATEGIES[key]
    kw = dict(num_dims=NUM_DIMS, population_size=e.population, lower=prob.lower,
              upper=prob.upper, **settings)
    try:
        strategy = _make(e.strategy, **kw)
    except ValueError as err:
        raise ConfigError(f"eda: {err}") from None
    if len(_STRATEGIES) >= 16:
        _STRATEGIES.pop(next(iter(_STRATEGIES)))
    _STRATEGIES[key] = strategy
    return strategy


def host_objective(prob, cfg: RunConfig) -> Callable:
    """``x [P, D]`` (numpy) -> ``(fitness [P], aux)``: eq. 12 plus the metrics logged per gen,
    ranked as ``cfg.robust`` says, with the long-replay confirmation of ``cfg.confirm`` (a gait
    becomes the best so far only once it walks ``confirm.replay_steps`` steps in native
    MuJoCo): :func:`edagait_jax.search.search_objective`."""
    from edagait_jax.search import search_objective

    try:
        return search_objective(prob, cfg.robust, cfg.confirm, AUX_NAMES)
    except ValueError as e:
        raise ConfigError(f"robust.models: {e}") from None


def evaluate_gaits(prob, decisions: np.ndarray, replay_steps: int = 0
                   ) -> list[dict[str, float]]:
    """Metrics of each row of ``decisions [P, D]`` as dicts of floats (``cost`` = eq. 12).

    With ``replay_steps > 0`` (a run's ``confirm.replay_steps``) each gait is also replayed for
    that many steps in native MuJoCo as its gait file plays: ``replay_steps_walked``,
    ``replay_distance`` (m) and ``replay_walks`` (1.0 when it walked them all).
    """
    x = np.asarray(decisions, np.float32)
    fitness, m = prob.evaluate(x)
    long = None
    if replay_steps > 0:
        long = long_replay(prob, replay_steps)(x)
    out = []
    for i in range(len(decisions)):
        row = {"cost": float(np.asarray(fitness)[i])}
        row.update({k: float(np.asarray(v)[i]) for k, v in m.items()})
        if long is not None:
            row.update(replay_steps_walked=float(long.steps_walked[i]),
                       replay_distance=float(long.distance[i]),
                       replay_walks=float(long.walks[i]))
        out.append({k: row[k] for k in REPORT_METRICS if k in row})
    return out


def check_gaits(prob, decisions: np.ndarray, check, *,
                on_progress=None) -> list[dict | None]:
    """The robustness check of gaits handed over (:func:`edagait_jax.robust.check` with the
    settings of ``check``, a :class:`~edagait_jax.sections.CheckConfig`, and the problem's fall
    thresholds): one dict per row of ``decisions [G, D]``, or Nones when ``check.robots`` is 0.
    ``on_progress(done, total)`` as :func:`~edagait_jax.robust.check` calls it (a
    :class:`~edagait_jax.progress.Phase`)."""
    from edagait_jax import robust

    o = prob.objective
    x = np.atleast_2d(np.asarray(decisions, np.float64))
    if check.robots <= 0:
        return [None] * x.shape[0]
    return robust.check(prob.spec, prob.gait, x, check.robots, check.seed, check.steps,
                        height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch,
                        on_progress=on_progress)


def long_replay(prob, num_steps: int):
    """The ``num_steps`` :class:`~edagait_jax.sim.replay.Replay` of a problem's robot, gait
    and fall thresholds (the same instance the confirmation of :mod:`edagait_jax.confirm`
    uses)."""
    from edagait_jax.sim.replay import long_replay as _long_replay

    o = prob.objective
    return _long_replay(prob.spec, prob.gait, num_steps, o.fall_height_ratio, o.fall_pitch)


