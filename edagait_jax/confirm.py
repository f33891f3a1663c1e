"""Long-replay confirmation: a gait becomes the best so far only after it walks the long replay.

An evaluation simulates ``gait.num_steps`` steps (4 by default); an open-loop gait that is cheap
over 4 steps can still fall at step 8 or 10. Replaying every gait for 100 steps would cost 25
evaluations each, so only the gaits that matter are replayed: those that would become the run's
best so far. Each generation, per run:

1. the *candidates* are the feasible gaits (fitness < ``FEASIBLE_CAP``) whose fitness beats
   the run's best so far (the strategy state's ``best_fitness``, which this rule keeps equal to
   the fitness of a confirmed gait);
2. they are replayed in native MuJoCo (:class:`~edagait_jax.sim.replay.Replay`, exactly as
   ``best_gait.json`` plays) for ``objective.replay_steps`` steps, cheapest first, in rounds of
   ``confirm_batch``, until one walks the whole replay or ``confirm_rounds`` rounds are spent;
3. a replayed gait that falls at step k is infeasible: fitness ``INFEASIBLE + violation +
   w_replay * (1 - k / replay_steps)`` (a named constraint, ``replay``, like a fall);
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


class ConfirmedObjective:
    """A host objective ``x [N, D] -> (fitness [N], aux)`` with long-replay confirmation.

    Call as ``objective(x, best_so_far=b)`` with ``b`` a scalar (one run) or ``[R]`` (R runs
    whose populations are stacked: ``N = R * P``, run r owns rows ``r P .. r P + P - 1``).

    Args:
      problem: a :class:`~edagait_jax.problem.BipedProblem`; its ``objective`` config gives
        ``replay_steps`` (0 turns confirmation off), ``confirm_batch``, ``confirm_rounds``,
        ``w_replay`` and the fall thresholds.
      aux_names: metrics returned in ``aux`` (each ``[N]``); ``replay_steps`` (steps walked in
        the long replay, -1 where not replayed) is added.
    """

    # The objective contract of the loop (edagait_jax.optimize.DeclaredObjective).
    host = True
    takes_best_so_far = True

    def prepare(self, population_size: int = 1) -> None:
        """The ranked problem's one-time setup (the reference of eq. 12)."""
        self.problem.prepare(population_size)

    def __init__(self, problem, aux_names=("zmp_dev", "torque", "violation", "steps_walked",
                                           "distance")):
        self.problem = problem
        self.aux_names = tuple(aux_names)
        o = problem.objective
        self.config = o
        self._replay = None
        self.num_replays = 0  # long replays run so far (a cost counter)
        self.num_deferred = 0

    @property
    def replay(self):
        """The long replay of a candidate, ``decisions [G, D] -> ReplayResult [G]``: the exact
        model's (:class:`~edagait_jax.sim.replay.Replay`), and with ``objective.confirm_robots``
        = M > 0 also M perturbed robots' (:class:`RobotsReplay`: the gait must walk on all)."""
        if self._replay is None:
            from edagait_jax.sim.replay import long_replay

            o = self.config
            self._replay = long_replay(self.problem.spec, self.problem.gait, o.replay_steps,
                                       o.fall_height_ratio, o.fall_pitch)
            if o.confirm_robots > 0:
                from edagait_jax.robots import confirm_robots

                self._replay = RobotsReplay(self._replay, confirm_robots(
                    self.problem.spec, o.confirm_robots, o.robust_seed, o.robust_push))
        return self._replay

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
        for _ in range(o.confirm_rounds):
            batch, owner = [], []
            for r in range(runs):
                if not passed[r] and pending[r]:
                    take = pending[r][:o.confirm_batch]
                    pending[r] = pending[r][o.confirm_batch:]
                    batch += take
                    owner += [r] * len(take)
            if not batch:
                break
            res = self.replay(x[np.asarray(batch)])
            self.num_replays += len(batch)
            for i, r, steps, ok in zip(batch, owner, res.steps_walked, res.walks, strict=True):
                walked[i] = steps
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
