"""Long-replay confirmation: a gait becomes the best so far only after it walks the long replay.

An evaluation simulates ``gait.num_steps`` steps (4 by default); an open-loop gait that is cheap
over 4 steps can still fall at step 8 or 10. Replaying every gait for 100 steps would cost 25
evaluations each, so only the gaits that matter are replayed: those that would become the run's
best so far. Each generation, per run:

1. the *candidates* are the feasible gaits (fitness < ``FEASIBLE_CAP``) whose fitness beats
   the run's best so far (the strategy state's ``best_fitness``, which this rule keeps equal to
   the fitness of a confirmed gait);
2. they are replayed in native MuJoCo (:class:`~edagait_jax.sim.replay.LongReplay`, exactly as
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

    takes_best_so_far = True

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
        """The long replay of a candidate: the exact model's (:class:`~edagait_jax.sim.replay.
        LongReplay`), and with ``objective.confirm_robots`` = M > 0 also M perturbed robots'
        (:class:`edagait_jax.robust.ConfirmReplay`: the gait must walk on all of them)."""
        if self._replay is None:
            from edagait_jax.sim.replay import long_replay

            o = self.config
            self._replay = long_replay(self.problem.spec, self.problem.gait, o.replay_steps,
                                       o.fall_height_ratio, o.fall_pitch)
            if o.confirm_robots > 0:
                from edagait_jax import robust

                self._replay = robust.ConfirmReplay(
                    self._replay, robust.confirm_robots(self.problem.spec, o))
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
