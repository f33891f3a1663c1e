"""The trustworthy objective: long-replay confirmation, tolerances, and a nominal gait that walks.

Laws and rules checked:
* the long replay of :mod:`edagait_jax.sim.replay` plays a gait exactly as its ``best_gait.json``
  plays in plain MuJoCo (same steps walked, same distance, bit for bit);
* the confirmation rule of :mod:`edagait_jax.confirm` (hand-built populations with a stub
  replay): only would-be best gaits are replayed, cheapest first; a fallen one becomes
  infeasible; a candidate left unreplayed is deferred behind every feasible gait; per run when
  runs are stacked;
* the emitted best gait of a short run walks 100 steps in a plain MuJoCo replay;
* eq. 11 against the feet actually on the floor, the scuff share and GC1's floor slack on
  hand-computed values;
* the nominal gait is feasible and walks 100 steps for the paper's 2.0 kg and the 4.6 kg robot,
  and an infeasible nominal is refused in one line.
"""

import json
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from plain_replay import steps_walked

from edagait_jax import runs
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.cli import main
from edagait_jax.config import RunConfig
from edagait_jax.confirm import ConfirmedObjective
from edagait_jax.objective import constraints as C
from edagait_jax.objective.bands import DEFERRED, FEASIBLE_CAP, INFEASIBLE
from edagait_jax.objective.cost import ObjectiveConfig
from edagait_jax.objective.zmp import contact_support
from edagait_jax.problem import BipedProblem
from edagait_jax.sections import ConfirmConfig
from edagait_jax.sim.replay import Replay, ReplayResult


def _write_gait_dir(tmp: Path, cfg: RunConfig, decision) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "model.xml").write_text(BipedProblem(spec=cfg.spec, backend="mujoco").mjcf)
    runs.write_gait(tmp / "best_gait.json", runs.gait_document(cfg, decision))
    return tmp


def test_long_replay_plays_exactly_what_the_gait_file_plays(tmp_path):
    cfg = RunConfig()
    nominal = BipedProblem(backend="mujoco").nominal()
    rng = np.random.default_rng(1)
    x = nominal + rng.normal(0.0, 0.02, (6, 18))  # measured: some walk 100 steps, some fall
    res = Replay(cfg.spec, cfg.gait, 30)(x)
    assert 0 < res.walks.sum() < len(x), res.steps_walked  # both verdicts are exercised
    for i in range(len(x)):
        steps, dist = steps_walked(_write_gait_dir(tmp_path / str(i), cfg, x[i]), 30)
        assert res.steps_walked[i] == steps
        assert res.distance[i] == dist  # bit for bit: the same controls, model and state


class _StubProblem:
    """evaluate() returns the given fitness; cost_raw = fitness where feasible."""

    def __init__(self, fitness):
        self.fitness = np.asarray(fitness, np.float32)
        self.objective = ObjectiveConfig()
        self.spec, self.gait = BipedSpec(), GaitConfig()

    def evaluate(self, x):
        f = self.fitness
        m = {k: np.zeros_like(f) for k in ("zmp_dev", "torque", "violation", "steps_walked",
                                           "distance")}
        return f, dict(m, cost_raw=np.where(f < FEASIBLE_CAP, f, 0.0))


class _StubReplay:
    """Walks the gaits whose first coordinate is 1, falls at step 7 otherwise."""

    def __init__(self, steps):
        self.steps, self.calls = steps, []

    def __call__(self, x):
        self.calls.append(x[:, 1].tolist())
        walks = x[:, 0] == 1
        steps = np.where(walks, self.steps, 7)
        return ReplayResult(steps, np.zeros(len(x)), walks)


def _confirmed(fitness, walks, best, **confirm):
    c = ConfirmConfig(replay_steps=100, **confirm)
    obj_fn = ConfirmedObjective(_StubProblem(fitness), c)
    obj_fn._replay = _StubReplay(100)
    x = np.stack([np.asarray(walks, float), np.arange(len(fitness), dtype=float)], axis=1)
    f, aux = obj_fn(x, best_so_far=best)
    return f, aux, obj_fn._replay.calls


def test_confirmation_replays_only_would_be_best_gaits_cheapest_first():
    fitness = [0.6, 0.3, 1003.0, 0.5, 0.9]
    walks = [1, 0, 1, 1, 1]
    f, aux, calls = _confirmed(fitness, walks, 0.7, batch=1, rounds=4)
    # Candidates: feasible and below the best so far (0.7): rows 1 (0.3), 3 (0.5), 0 (0.6).
    assert calls == [[1.0], [3.0]]  # cheapest first; stops at the first that walks
    assert f[1] == pytest.approx(INFEASIBLE + 10.0 * (1 - 7 / 100))  # fell at step 7
    assert f[3] == pytest.approx(0.5) and f[0] == pytest.approx(0.6)  # kept
    assert f[2] == pytest.approx(1003.0) and f[4] == pytest.approx(0.9)  # not candidates
    assert aux["replay_steps"].tolist() == [-1, 7, -1, 100, -1]
    assert int(np.argmin(f)) == 3  # the generation's best is the confirmed gait


def test_confirmation_defers_candidates_it_could_not_replay():
    fitness = [0.2, 0.3, 0.4, 0.45]
    f, _, calls = _confirmed(fitness, [0, 0, 1, 1], np.inf, batch=1, rounds=2)
    assert calls == [[0.0], [1.0]]
    assert f[0] >= INFEASIBLE and f[1] >= INFEASIBLE
    # Rows 2 and 3 were never replayed: deferred, ordered by cost, between feasible and
    # infeasible gaits, so neither becomes the best so far unconfirmed.
    assert f[2] == pytest.approx(DEFERRED + 0.4) and f[3] == pytest.approx(DEFERRED + 0.45)
    assert FEASIBLE_CAP < f[2] < f[3] < INFEASIBLE


def test_confirmation_is_per_run_when_runs_are_stacked():
    # Two runs of 3: run 0's best so far is 0.1 (nothing beats it), run 1's is inf.
    fitness = [0.2, 0.3, 0.4, 0.5, 0.25, 0.35]
    f, aux, calls = _confirmed(fitness, [1] * 6, np.array([0.1, np.inf]), batch=2)
    assert calls == [[4.0, 5.0]]  # run 1's two cheapest; run 0 has no candidate
    assert aux["replay_steps"][:3].tolist() == [-1, -1, -1]
    np.testing.assert_allclose(f, fitness)


def test_emitted_gait_of_a_short_run_walks_100_steps(tmp_path):
    out = tmp_path / "run"
    assert main(["optimize", "--preset", "paper", "--generations", "10", "--no-progress",
                 "--no-figures", "--out", str(out)]) == 0
    doc = json.loads((out / "best_gait.json").read_text())
    assert doc["long_replay"]["steps"] == 100
    steps, dist = steps_walked(out, 100)
    assert doc["long_replay"]["found"], doc["long_replay"]
    assert steps == 100 and dist > 0.5 * 100 * 0.05
    assert doc["long_replay"]["steps_walked"] == steps
    assert doc["long_replay"]["distance_m"] == pytest.approx(dist, abs=1e-9)


def test_zc_judges_the_zmp_against_the_feet_on_the_floor():
    # Heel/toe sphere centres: left foot at x in [0, 0.1], right at [0.2, 0.3]; radius 5 mm.
    feet = jnp.array([[0.0, 0.005], [0.1, 0.005], [0.2, 0.005], [0.3, 0.005]])
    lo, hi, ok = contact_support(feet, jnp.array([1.0, 1.0, 0.0, 0.0]), 0.005)
    assert (float(lo), float(hi), bool(ok)) == pytest.approx((-0.005, 0.105, True))
    lo, hi, ok = contact_support(feet, jnp.array([0.0, 1.0, 1.0, 0.0]), 0.005)
    assert (float(lo), float(hi)) == pytest.approx((0.095, 0.205))
    _, _, ok = contact_support(feet, jnp.zeros(4), 0.005)
    assert not bool(ok)  # in flight the ZMP is undefined: no region
    # Eq. 11: 2 cm outside on one sample of two valid ones (a third is in flight): mean 1 cm.
    zmp = jnp.array([0.12, 0.05, 9.0])
    v = C.zc_violation(zmp, jnp.array([0.0, 0.0, 0.0]), jnp.array([0.1, 0.1, 0.1]),
                       jnp.array([True, True, False]))
    assert float(v) == pytest.approx(0.01)
    assert float(C.zc_violation(zmp, jnp.zeros(3), jnp.full(3, 0.1),
                                jnp.array([True, True, False]), margin=0.02)) == 0.0


def test_scuff_share_counts_swing_foot_contacts_in_mid_swing():
    found = jnp.array([[1, 0, 1, 1], [0, 0, 1, 1], [0, 1, 1, 1], [1, 1, 0, 0]], jnp.float32)
    swing_left = jnp.array([True, True, True, False])
    mid = jnp.array([True, True, False, True])
    # Mid-swing samples 0, 1, 3: the swing foot touches in 0 (left heel) and not in 1 or 3.
    assert float(C.scuff_share(found, swing_left, mid)) == pytest.approx(1 / 3)


def test_gc1_floor_slack_is_the_tolerance_on_a_swing_foot_below_the_floor():
    spec, gait = BipedSpec(), GaitConfig()
    nominal = jnp.asarray(BipedProblem(backend="mujoco").nominal(), jnp.float32)
    # Tilt the swing foot at toe-off (the swing role's ankle at key pose 0) toes-down by
    # 0.05 rad about its ankle: the toe sphere centre, 5.5 cm ahead of and 3.5 cm below the
    # ankle axis, drops by 0.055 sin(0.05) - 0.035 (1 - cos(0.05)) = 2.71 mm below the floor.
    x = nominal.at[2].add(-0.05)
    expected = 0.055 * math.sin(0.05) - 0.035 * (1 - math.cos(0.05))
    strict = float(C.make_key_pose_gc1(spec, gait, 0.8, 0.0)(x))
    assert float(C.make_key_pose_gc1(spec, gait, 0.8, 0.01)(x)) == 0.0  # within the slack
    assert float(C.make_key_pose_gc1(spec, gait, 0.8, 0.0)(nominal)) < 1e-6
    assert strict == pytest.approx(expected, rel=0.02)
    assert float(C.make_key_pose_gc1(spec, gait, 0.8, 0.001)(x)) == pytest.approx(
        expected - 0.001, rel=0.05)



@pytest.mark.parametrize("mass", [None, 4.6])
def test_nominal_gait_is_feasible_and_walks_100_steps(mass):
    prob = BipedProblem(spec=BipedSpec(total_mass=mass), backend="mujoco")
    prob.ensure_reference()
    fitness, m = prob.evaluate(np.tile(prob.nominal(), (2, 1)))
    assert float(m["violation"][0]) == 0.0
    assert float(fitness[0]) == pytest.approx(1.0, abs=1e-5)  # it is the reference
    res = Replay(prob.spec, prob.gait, 100)(prob.nominal()[None])
    assert res.walks[0], res.steps_walked


def test_an_infeasible_nominal_is_refused_in_one_line(capsys, tmp_path):
    # The 4.6 kg robot with the 2.0 kg servo gains sags and falls within two steps.
    rc = main(["optimize", "--set", "spec.total_mass=4.6", "--set",
               "spec.servo_scales_with_mass=false", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "nominal gait" in err and "infeasible" in err
    assert not (tmp_path / "r").exists()
