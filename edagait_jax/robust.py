"""Gaits ranked and judged on robots that are not the model.

A gait tuned to one exact model can fail on the real Robo-Erectus, whose masses, friction and
servos differ from the model (the perturbations of :mod:`edagait_jax.robots`). Two uses:

* in the search, :class:`RobustProblem` ranks gaits by eq. 12 over K perturbed robots (the
  simulator runs every gait on every robot, :meth:`~edagait_jax.sim.base.Simulator.evaluate`;
  :func:`~edagait_jax.objective.risk.aggregate` turns the K fitnesses into one);
* for the gait handed over, :func:`check` (and :func:`robustness`, any ranges) replays it for
  100 steps on M fresh robots (:class:`~edagait_jax.sim.replay.Replay`) and reports the share it
  walks on, with a Wilson interval.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable

import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.objective.risk import EXACT, NAMES, aggregate
from edagait_jax.robots import REDRAW_STREAM, Perturbations, Robots, check_robots, sample
from edagait_jax.sim.replay import Replay

__all__ = ["RobustProblem", "check", "robustness", "wilson_interval"]


class RobustProblem:
    """A :class:`~edagait_jax.problem.BipedProblem` whose ``evaluate`` ranks gaits by eq. 12
    over K perturbed robots (``robots``, drawn once: every generation meets the same K robots,
    common random numbers, so rankings across generations compare).

    The P x K rollouts run as one batch of the problem's simulator (native MuJoCo: one
    ``MjModel`` per rollout; MJX: one vmapped program with batched model fields). Each rollout
    is scored by the problem's own metrics and eq. 12 (normalized by the nominal gait on the
    exact model; the ZMP of the multibody equations uses the exact model's masses, the contact
    forces are the perturbed robot's), and the K results are aggregated by ``risk``
    (:func:`~edagait_jax.objective.risk.aggregate`: infeasible on any robot is infeasible;
    else ``mean``, ``cvar`` at ``level`` or ``worst``; or ``exact``: the exact model's eq. 12,
    simulated too, for gaits feasible on it and on every robot). Every other attribute is the
    wrapped problem's, so the long-replay confirmation still replays on the exact model.

    With ``redraw`` (the ranges to draw from), every generation meets K new robots instead
    (:meth:`generation_robots`; ``robots`` only gives K and the first robots): the same K for
    all gaits of one generation (common random numbers), so the ranking within a generation
    still compares, while the run cannot fit one fixed set of robots.
    """

    def __init__(self, problem, robots: Robots, risk: str = "mean", level: float = 0.75,
                 redraw: Perturbations | None = None, redraw_seed: int = 0):
        if not problem.simulator.supports_robots:
            raise ValueError("the robust evaluation runs on the native backend or on MJX's "
                             "lockstep evaluation (eda.segments = 1)")
        if risk not in NAMES:
            raise ValueError(f"risk must be one of {', '.join(NAMES)}, got {risk!r}")
        self.problem, self.risk, self.level = problem, risk, level
        self.robots = robots
        self._redraw, self._redraw_seed = redraw, redraw_seed

    def generation_robots(self, decisions) -> Robots:
        """The K robots a redrawn run meets for the population ``decisions``: drawn from
        ``(redraw_seed, REDRAW_STREAM, crc32 of the population's float32 bytes)``, so every gait
        of one generation meets the same robots, each generation new ones, and a resumed run
        (the same populations) the same ones as the uninterrupted run."""
        tag = zlib.crc32(np.ascontiguousarray(decisions, np.float32).tobytes())
        return sample(self.problem.spec, self._redraw, self.robots.num,
                      (int(self._redraw_seed), REDRAW_STREAM, int(tag)))

    # The objective contract of the loop (edagait_jax.loop.DeclaredObjective): a host
    # objective whatever the backend (the aggregation is numpy).
    host = True
    takes_best_so_far = False

    def prepare(self, population_size: int = 1) -> None:
        """The wrapped problem's reference of eq. 12 (the exact model's nominal gait)."""
        self.problem.prepare(population_size)

    def __call__(self, decisions, beta_f=None):
        return self.evaluate(decisions, beta_f)

    def __getattr__(self, name):
        return getattr(self.problem, name)

    def raw_metrics_per_model(self, decisions) -> dict[str, np.ndarray]:
        """Un-normalized metrics of each gait on each robot, dict of ``[P, K]``."""
        m = self.problem.raw_metrics(np.asarray(decisions, np.float32), self.robots)
        return {name: np.asarray(v) for name, v in m.items()}

    def evaluate(self, decisions, beta_f=None):
        """``decisions [P, D]`` -> ``(fitness [P], metrics dict of [P])``: the fitness as the
        class docstring says; the metrics are their means over the K robots, ``cost_raw`` the
        aggregate cost, and ``robust_feasible`` the share of robots the gait is feasible on."""
        import jax.numpy as jnp

        self.problem.ensure_reference()
        if self._redraw is not None:
            self.robots = self.generation_robots(decisions)
        m = self.raw_metrics_per_model(decisions)
        p, k = m["zmp_dev"].shape
        flat = {name: jnp.asarray(v.reshape(-1)) for name, v in m.items()}
        fit, cost = self.problem.cost(flat, beta_f)
        exact = None
        if self.risk == EXACT:  # the exact model too: its cost ranks, the robots constrain
            f_x, m_x = self.problem.evaluate(decisions, beta_f)
            exact = (np.asarray(f_x), np.asarray(m_x["cost_raw"]))
        fitness, agg, feasible = aggregate(np.asarray(fit, np.float64).reshape(p, k),
                                           np.asarray(cost, np.float64).reshape(p, k),
                                           self.risk, self.level, exact)
        out = {name: np.asarray(v, np.float64).mean(axis=1).astype(np.float32)
               for name, v in m.items()}
        out["cost_raw"] = agg.astype(np.float32)
        out["robust_feasible"] = feasible.astype(np.float32)
        return fitness, out


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    lo = 0.0 if successes == 0 else max(0.0, c - h)  # exact ends where rounding would miss
    hi = 1.0 if successes == n else min(1.0, c + h)
    return (lo, hi)


def robustness(spec: BipedSpec, gait: GaitConfig, decisions, perturbations: Perturbations,
               num: int, seed: int, num_steps: int = 100, *, robots: Robots | None = None,
               on_progress: Callable[[int, int], None] | None = None, **thresholds) -> dict:
    """Success (walks ``num_steps``) of each gait over ``num`` fresh robots drawn from
    ``perturbations`` with ``seed``, or over ``robots`` when given (a drawn set of ``num``,
    e.g. :func:`~edagait_jax.robots.check_robots`, those of :func:`check`).
    ``on_progress(done, total)``, if given, is called with the replays done of the ``G x num``
    as they start (0) and after each chunk of them (:class:`~edagait_jax.progress.Phase`
    reports it).

    Returns a dict: ``steps_walked``, ``distance``, ``walks`` as ``[G, M]`` arrays,
    ``success_rate [G]``, ``interval [G, 2]`` (95 % Wilson), ``robots`` (the set drawn).
    """
    if robots is None:
        robots = sample(spec, perturbations, num, seed)
    elif robots.num != num:
        raise ValueError(f"{robots.num} robots given for num = {num}")
    res = Replay(spec, gait, num_steps, **thresholds)(decisions, robots,
                                                      on_progress=on_progress)
    ok = np.asarray(res.walks, bool)
    k = ok.sum(axis=1)
    return dict(steps_walked=res.steps_walked, distance=res.distance, walks=ok,
                success_rate=k / num,
                interval=np.array([wilson_interval(int(v), num) for v in k]),
                robots=robots)


def check(spec: BipedSpec, gait: GaitConfig, decisions, num: int = 200, seed: int = 12345,
          num_steps: int = 100, *, on_progress: Callable[[int, int], None] | None = None,
          **thresholds) -> list[dict]:
    """The robustness check of the gaits handed over: each of ``decisions [G, D]`` replayed
    as its gait file plays (:class:`~edagait_jax.sim.replay.Replay`, native MuJoCo on the
    host's threads) on the same ``num`` fresh robots (:func:`~edagait_jax.robots.check_robots`)
    for ``num_steps`` steps. ``on_progress(done, total)``, if given, is called with the
    replays done of the ``G x num`` as they start (0) and after each chunk of them
    (:class:`~edagait_jax.progress.Phase` reports it).

    Returns one JSON-ready dict per gait: ``robots``, ``seed``, ``steps``, ``walks`` (robots
    walked on), ``share``, ``interval`` (95 % Wilson), ``median_steps`` and ``p10_steps``
    (steps walked before a fall, over the robots), ``wall_s`` (the whole check's seconds).
    """
    t0 = time.perf_counter()
    x = np.atleast_2d(np.asarray(decisions, np.float64))
    res = Replay(spec, gait, num_steps, **thresholds)(x, check_robots(spec, num, seed),
                                                      on_progress=on_progress)
    wall = time.perf_counter() - t0
    out = []
    for i in range(x.shape[0]):
        k = int(np.sum(res.walks[i]))
        lo, hi = wilson_interval(k, num)
        out.append(dict(robots=num, seed=int(seed), steps=num_steps, walks=k, share=k / num,
                        interval=[lo, hi],
                        median_steps=float(np.median(res.steps_walked[i])),
                        p10_steps=float(np.percentile(res.steps_walked[i], 10)),
                        wall_s=round(wall, 3)))
    return out
