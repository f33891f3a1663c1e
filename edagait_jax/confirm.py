"""Long-replay confirmation: a gait becomes the best so far only after it walks the long replay.

An evaluation simulates ``gait.num_steps`` steps (4 by default); an open-loop gait that is cheap
over 4 steps can still fall at step 8 or 10. Replaying every gait for 100 steps would cost 25
evaluations each, so only the gaits that matter are replayed: those that would become the run's
best so far. Each generation, per run:

1. the *candidates* are the feasible gaits (fitness < ``FEASIBLE_CAP``) whose fitness beats
   the run's best so far (the strategy state's ``best_fitness``, which this rule keeps equal to
   the fitness of a confirmed gait);
2. they are replayed in native MuJoCo (:class:`~edagait_jax.sim.replay.Replay`, exactly as
   ``best_gait.json`` plays) for ``confirm.replay_steps`` steps, cheapest first, in rounds of
   ``confirm.batch``, until one walks the whole replay or ``confirm.rounds`` rounds are spent;
3. a replayed gait that falls at step k is infeasible: fitness ``INFEASIBLE + violation +
   confirm.w_replay * (1 - k / replay_steps)`` (a named constraint, ``replay``, like a fall);
4. a candidate left unreplayed once the rounds are spent (every replayed one fell) is *deferred*:
   fitness ``DEFERRED + min(cost, DEFERRED_SPAN)``, behind every feasible gait and ahead of every
   infeasible one, so it cannot become the best so far unconfirmed but keeps its rank for
   selection. (With the defaults, 8 x 4 = 32 replays a generation at most.)

Candidates that were not replayed because a cheaper one walked keep their fitness: they cannot
become the best so far (the confirmed one is cheaper). So the strategy's ``best_solution`` is
always a gait that walked the long replay, or has fitness >= ``DEFERRED`` when no candidate ever
did. The rule is a deterministic function of the population and the state, so runs stay bit for
bit reproducible and resumable.
"""

from __future__ import annotations

import numpy as np

from edagait_jax.objective.bands import DEFERRED, DEFERRED_SPAN, FEASIBLE_CAP, INFEASIBLE
from edagait_jax.robots import Perturbations
from edagait_jax.sections import ConfirmConfig, RobustConfig


class ConfirmedObjective:
    """A host objective ``x [N, D] -> (fitness [N], aux)`` with long-replay confirmation.

    Call as ``objective(x, best_so_far=b)`` with ``b`` a scalar (one run) or ``[R]`` (R runs
    whose populations are stacked: ``N = R * P``, run r owns rows ``r P .. r P + P - 1``).

    Args:
      problem: the ranked objective, a :class:`~edagait_jax.problem.BipedProblem` or a
        :class:`~edagait_jax.robust.RobustProblem` (its ``objective`` config gives the fall
        thresholds of the replay).
      confirm: the confirmation (:class:`~edagait_jax.sections.ConfirmConfig`:
        ``replay_steps``, 0 turning it off, ``batch``, ``rounds``, ``w_replay``, ``robots``,
        ``min_robustness``).
      robust: where the confirmation's and certification's robots come from (its ``seed``
        and ``ranges``).
      aux_names: metrics returned in ``aux`` (each ``[N]``); ``replay_steps`` (steps walked in
        the long replay, -1 where not replayed) is added.
    """

    # The objective contract of the loop (edagait_jax.loop.DeclaredObjective).
    host = True
    takes_best_so_far = True

    def prepare(self, population_size: int = 1) -> None:
        """The ranked problem's one-time setup (the reference of eq. 12)."""
        self.problem.prepare(population_size)

    def __init__(self, problem, confirm: ConfirmConfig | None = None,
                 robust: RobustConfig | None = None,
                 aux_names=("zmp_dev", "torque", "violation", "steps_walked", "distance")):
        self.problem = problem
        self.aux_names = tuple(aux_names)
        self.config = confirm or ConfirmConfig()
        self.robust = robust or RobustConfig()
        self._replay = None
        self.num_replays = 0  # long replays run so far (a cost counter)
        self.num_deferred = 0

    @property
    def replay(self):
        """The long replay of a candidate, ``decisions [G, D] -> ReplayResult [G]``: the exact
        model's (:class:`~edagait_jax.sim.replay.Replay`), and with ``confirm.robots`` = M > 0
        also M perturbed robots' (:class:`RobotsReplay`: the gait must walk on all)."""
        if self._replay is None:
            from edagait_jax.sim.replay import long_replay

            c, r, physics = self.config, self.robust, self.problem.objective
            ranges = r.ranges if c.train_ranges else Perturbations()
            self._replay = long_replay(self.problem.spec, self.problem.gait, c.replay_steps,
                                       physics.fall_height_ratio, physics.fall_pitch)
            if c.robots > 0:
                from edagait_jax.robots import confirm_robots

                self._replay = RobotsReplay(self._replay, confirm_robots(
                    self.problem.spec, c.robots, r.seed, ranges))
            if c.min_robustness > 0:
                self._replay = CertifiedReplay(self._replay, self.problem.spec,
                                               c.min_robustness, r.seed, ranges,
                                               c.certify_level)
        return self._replay

    def certify(self, decision) -> dict | None:
        """The certificate of one gait (:meth:`CertifiedReplay.certify`) where this objective
        certifies (``confirm.min_robustness`` > 0), else None."""
        replay = self.replay
        return replay.certify(decision) if isinstance(replay, CertifiedReplay) else None

    def __call__(self, x, best_so_far=None):
        x = np.asarray(x)
        fitness, m = self.problem.evaluate(x)
        fitness = np.array(fitness, np.float32)
        cost = np.asarray(m["cost_raw"], np.float32)
        aux = {k: np.asarray(m[k]) for k in self.aux_names}
        walked = np.full(x.shape[0], -1.0, np.float32)
        if self.config.replay_steps > 0:
            self._confirm(x, fitness, cost, walked, best_so_far)
        aux["replay_steps"] = walked
        return fitness, aux

    def _replay_batch(self, x, batch, owner):
        """The replay of the candidates ``batch`` (rows of ``x``, of runs ``owner``): one call,
        or one per run for the certification (which stops at a run's first certified gait)."""
        from edagait_jax.sim.replay import ReplayResult

        if not isinstance(self.replay, CertifiedReplay) or len(set(owner)) == 1:
            return self.replay(x[np.asarray(batch)])
        batch, owner = np.asarray(batch), np.asarray(owner)
        parts = [self.replay(x[batch[owner == r]]) for r in dict.fromkeys(owner.tolist())]
        return ReplayResult(*(np.concatenate(f) for f in zip(*parts, strict=True)))

    def _confirm(self, x, fitness, cost, walked, best_so_far):
        o = self.config
        n = x.shape[0]
        best = np.atleast_1d(np.asarray(np.inf if best_so_far is None else best_so_far,
                                        np.float64))
        runs = best.shape[0]
        if n % runs:
            raise ValueError(f"{n} gaits cannot be split into {runs} runs")
        p = n // runs
        pending = []
        for r in range(runs):
            rows = np.arange(r * p, (r + 1) * p)
            f = fitness[rows].astype(np.float64)
            cand = rows[(f < FEASIBLE_CAP) & (f < best[r])]
            pending.append(list(cand[np.argsort(fitness[cand], kind="stable")]))
        passed = [False] * runs  # some replayed gait of run r walked the whole replay
        # The certification (min_robustness) is the costly part: at most certify_attempts
        # candidates a generation per run are certified, in one round; the rest are deferred.
        rounds, size = ((1, o.certify_attempts) if isinstance(self.replay, CertifiedReplay)
                        else (o.rounds, o.batch))
        for _ in range(rounds):
            batch, owner = [], []
            for r in range(runs):
                if not passed[r] and pending[r]:
                    take = pending[r][:size]
                    pending[r] = pending[r][size:]
                    batch += take
                    owner += [r] * len(take)
            if not batch:
                break
            res = self._replay_batch(x, batch, owner)
            self.num_replays += len(batch)
            for i, r, steps, ok in zip(batch, owner, res.steps_walked, res.walks, strict=True):
                walked[i] = steps
                if steps < 0:  # not replayed (a cheaper gait of the batch was certified)
                    continue
                if ok:
                    passed[r] = True
                else:
                    fitness[i] = INFEASIBLE + o.w_replay * (1.0 - steps / o.replay_steps)
        for r in range(runs):
            if pending[r] and not passed[r]:
                rows = np.asarray(pending[r])
                fitness[rows] = DEFERRED + np.minimum(cost[rows], DEFERRED_SPAN)
                self.num_deferred += len(rows)


class RobotsReplay:
    """The confirmation's replay on the exact model and on M perturbed robots:
    ``__call__(decisions [G, D])`` returns a :class:`~edagait_jax.sim.replay.ReplayResult` of
    ``[G]`` arrays whose ``walks`` is true only for a gait that walks the whole replay on the
    exact model *and* on every robot, whose ``steps_walked`` is the fewest over them (a fall
    anywhere ranks as that fall), and whose ``distance`` is the exact model's. A would-be best
    gait must then walk on robots other than the model too: the rule aims the best so far at
    what the robustness check measures, which the 4-step objective cannot see.

    Cost: the exact replay first (a gait that falls there is done), then the robots for the
    gaits that walked, each stopped at its first fall on any robot
    (:meth:`~edagait_jax.sim.replay.Replay.fewest_steps`, in pieces of ``segment`` steps)."""

    def __init__(self, exact, robots, segment: int = 10):
        if not (isinstance(segment, int) and segment >= 1):
            raise ValueError(f"segment must be an int >= 1 (steps), got {segment!r}")
        self.exact, self.robots, self.segment = exact, robots, segment
        self.num_steps = exact.num_steps

    def __call__(self, decisions):
        from edagait_jax.sim.replay import ReplayResult

        a = self.exact(decisions)
        x = np.asarray(decisions, np.float64)
        steps = np.asarray(a.steps_walked).copy()
        walks = np.asarray(a.walks).copy()
        on = np.flatnonzero(walks)
        if on.size:
            ws, ok = self.exact.fewest_steps(x[on], self.robots, self.segment)
            steps[on] = np.minimum(steps[on], ws)
            walks[on] = ok
        return ReplayResult(steps, a.distance, walks)


def lower_bound(walked: int, tried: int, level: float = 0.95) -> float:
    """The one-sided Clopper-Pearson lower confidence bound of a success share: with
    probability ``level`` the share is at least this, having seen ``walked`` of ``tried``
    (``beta.ppf(1 - level, walked, tried - walked + 1)``; 0 for none walked)."""
    from scipy.stats import beta

    if tried <= 0 or walked <= 0:
        return 0.0
    return float(beta.ppf(1.0 - level, walked, tried - walked + 1))


def robots_needed(share: float, level: float = 0.95, failures: int = 0) -> int:
    """The fewest robots on which ``failures`` falls still certify ``share`` at ``level``
    (:func:`lower_bound`); e.g. 149 robots with none for 98 % at 95 %."""
    n = failures + 1
    while lower_bound(n - failures, n, level) < share:
        n += 1
        if n > 100_000:
            raise ValueError(f"share {share} cannot be certified at level {level}")
    return n


def certify_probability(share: float, first: int, second: int) -> float:
    """The exact probability that the two-look certificate of :class:`CertifiedReplay` (certify
    after ``first`` robots if every one walked, else after ``second`` if exactly one fell;
    reject at a second fall) certifies a gait that walks on each robot independently with
    probability ``share``: ``share**first + first * (1 - share) * share**(second - 1)``
    (every one of the first walks; or one of the first falls and every other robot up to the
    second walks). It rises with ``share``, so its value at R bounds it for every share below."""
    p = float(share)
    return p ** first + first * (1.0 - p) * p ** (second - 1)


def _robots_for(share: float, look_level: float, failures: int) -> int:
    """:func:`robots_needed` for 0 or 1 failures in closed form: the fewest n with
    P(at most ``failures`` of n fall | share) <= 1 - look_level (the exact binomial test, which
    the Clopper-Pearson bound inverts)."""
    alpha = 1.0 - look_level
    if failures == 0:
        return max(1, int(np.ceil(np.log(alpha) / np.log(share) - 1e-12)))
    n = _robots_for(share, look_level, 0) + 1
    while share ** n + n * (1.0 - share) * share ** (n - 1) > alpha:
        n += 1
    return n


def certificate_design(share: float, level: float = 0.95) -> tuple[int, int, float]:
    """The two looks of the certificate that keeps ``level`` over both: ``(first, second,
    look_level)``, each look a one-sided Clopper-Pearson test at ``look_level``, the smallest
    level at or above ``level`` at which :func:`certify_probability` at ``share`` is at most
    ``1 - level``.

    Two looks at ``level`` each certify a gait whose share is exactly R with probability up to
    about 1.5 (1 - level) (7.4 % at R = 0.98 and 95 %). Spending 1 - level equally over the two
    looks (Bonferroni, ``look_level = 1 - (1 - level) / 2``) always keeps the level; this picks
    the least conservative look level between the two by the exact probability, so a gait
    that walks on every robot needs as few robots as the promise allows.
    """
    alpha = 1.0 - level
    for look in np.linspace(level, 1.0 - alpha / 2.0, 201):
        first = _robots_for(share, look, 0)
        second = _robots_for(share, look, 1)
        if certify_probability(share, first, second) <= alpha:
            return first, second, float(look)
    raise AssertionError("unreachable: the Bonferroni end keeps the level")


class CertifiedReplay:
    """The chance-constrained confirmation (``confirm.min_robustness`` = R): a would-be best
    gait must walk the whole replay on the exact model (and on the screening robots of
    ``first``, when that is a :class:`RobotsReplay`), and then be *certified*: on fresh
    perturbed robots, the one-sided ``level`` lower confidence bound of the share it walks on
    (:func:`lower_bound`) must reach R.

    The certification is sequential: robots are replayed in small batches and it stops as soon
    as the bound reaches R (certified; at least ``min_robots``, the count on which no fall
    certifies) or as soon as R is out of reach even if every robot left walked (rejected,
    typically after a few falls), within at most ``max_robots`` (the count on which one fall
    still certifies). The two looks keep ``level`` together (:func:`certificate_design`): each
    bound is taken at ``look_level``, so that a gait whose share is R or less is certified with
    probability at most ``1 - level`` (:func:`certify_probability`). Each gait meets robots
    of its own, drawn from ``(seed, CERTIFY_STREAM, crc32 of its float32 bytes)``: the search
    cannot fit them, a resumed run draws the same, and the robustness check's robots (another
    stream) are never among them. They are drawn from ``ranges`` (the training ranges; default:
    the default ranges).

    ``__call__(decisions [G, D])`` (cheapest first) returns a ReplayResult whose ``walks`` is
    True for a certified gait; once one is certified the others are skipped (``steps_walked``
    -1: not replayed, their fitness kept). A rejected gait's ``steps_walked`` is the fewest
    steps it walked on a robot that threw it.
    """

    def __init__(self, first, spec, share: float, seed: int = 0,
                 ranges: Perturbations | None = None, level: float = 0.95, batch: int = 16):
        if not 0.0 < share < 1.0:
            raise ValueError(f"min_robustness must lie in (0, 1), got {share!r}")
        if not 0.5 <= level < 1.0:
            raise ValueError(f"certify_level must lie in [0.5, 1), got {level!r}")
        self.first, self.spec, self.share, self.level = first, spec, share, level
        self.seed, self.ranges, self.batch = seed, ranges or Perturbations(), batch
        self.exact = first.exact if isinstance(first, RobotsReplay) else first
        self.num_steps = self.exact.num_steps
        self.min_robots, self.max_robots, self.look_level = certificate_design(share, level)
        self.num_certify_replays = 0  # a cost counter

    def robots(self, decision):
        """The certification robots of one gait (``max_robots`` of them)."""
        import zlib

        from edagait_jax.robots import CERTIFY_STREAM, sample

        tag = zlib.crc32(np.ascontiguousarray(decision, np.float32).tobytes())
        return sample(self.spec, self.ranges, self.max_robots,
                      (int(self.seed), CERTIFY_STREAM, int(tag)))

    def certify(self, decision) -> dict:
        """The certificate of one gait: ``robots`` (tried), ``walks``, ``lower_bound`` (at
        ``look_level``), ``min_robustness`` (R), ``level`` (the promise over both looks),
        ``look_level``, ``certified``, ``seed``, ``fewest_steps``."""
        x = np.asarray(decision, np.float64)[None]
        robots = self.robots(decision)
        tried = walked = 0
        fewest = self.num_steps
        while True:
            # the fewest more robots that could certify, at most a batch
            need = self.min_robots
            while lower_bound(walked + need - tried, need, self.look_level) < self.share:
                need += 1
            n = max(1, min(self.batch, need - tried, self.max_robots - tried))
            res = self.exact(x, robots.rows(np.arange(tried, tried + n)))
            self.num_certify_replays += n
            tried += n
            walked += int(np.sum(res.walks))
            fewest = min(fewest, int(np.min(res.steps_walked)))
            bound = lower_bound(walked, tried, self.look_level)
            if bound >= self.share:
                certified = True
                break
            best_case = lower_bound(walked + self.max_robots - tried, self.max_robots,
                                    self.look_level)
            if tried >= self.max_robots or best_case < self.share:
                certified = False
                break
        return dict(robots=tried, walks=walked, lower_bound=bound, min_robustness=self.share,
                    level=self.level, look_level=self.look_level, certified=certified,
                    seed=int(self.seed), fewest_steps=fewest)

    def __call__(self, decisions):
        from edagait_jax.sim.replay import ReplayResult

        a = self.first(decisions)
        steps = np.asarray(a.steps_walked).copy()
        walks = np.zeros(len(steps), bool)
        done = False
        for i in range(len(steps)):
            if done:
                steps[i] = -1  # a cheaper gait of the batch was certified: not replayed
            elif a.walks[i]:
                c = self.certify(decisions[i])
                walks[i] = done = c["certified"]
                if not c["certified"]:
                    steps[i] = min(steps[i], c["fewest_steps"])
        return ReplayResult(steps, a.distance, walks)
