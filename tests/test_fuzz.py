"""Adversarial gaits: fuzz the evaluator (native MuJoCo backend, one walking step).

Counts (kept in docs/reliability.md): 16 hand-made extreme vectors, 4 x 16 random uniform in
[-10, 10], 4 x 16 per-coordinate mixtures of extremes, 16 single-coordinate poisonings of the
nominal gait (208 vectors in all), and 4 kinds of bad individuals x 2 positions for batch
isolation, 3 of them genuine simulator blow-ups injected into the rollout's input.

Every batch has P = 16 rows so the evaluator compiles once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax import eda
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.objective.bands import FEASIBLE_CAP, INFEASIBLE
from edagait_jax.optimize import optimize
from edagait_jax.problem import BipedProblem

P = 16
EXTREMES = (1e6, -1e6, np.nan, np.inf, -np.inf, 1e30, -1e30, np.finfo(np.float32).max,
            np.finfo(np.float32).tiny, -0.0)


@pytest.fixture(autouse=True)
def _log_elsewhere(tmp_path, monkeypatch):
    """MuJoCo appends its blow-up warnings to ./MUJOCO_LOG.TXT: keep it out of the repo."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def problem():
    prob = BipedProblem(backend="mujoco", gait=GaitConfig(num_steps=1))
    prob.ensure_reference(P)
    return prob


def _nominal_batch(problem):
    return np.tile(problem.nominal(), (P, 1)).astype(np.float32)


def _hand_made(problem):
    lo, hi = problem.lower.astype(np.float32), problem.upper.astype(np.float32)
    nom = problem.nominal().astype(np.float32)
    rows = [np.full(18, v, np.float32) for v in EXTREMES]  # 10 rows
    rows += [lo, hi, np.where(np.arange(18) % 2 == 0, lo, hi), nom,
             np.nextafter(hi, np.float32(np.inf)), np.nextafter(lo, np.float32(-np.inf))]
    return np.stack(rows)


def _random_uniform(seed):
    return np.random.default_rng(seed).uniform(-10, 10, (P, 18)).astype(np.float32)


def _mixture(problem, seed):
    rng = np.random.default_rng(seed)
    lo, hi, nom = problem.lower, problem.upper, problem.nominal()
    choices = np.stack([np.broadcast_to(np.float32(v), (18,)) for v in EXTREMES[:5]]
                       + [lo, hi, nom, rng.uniform(-10, 10, 18)]).astype(np.float32)
    pick = rng.integers(0, choices.shape[0], (P, 18))
    return choices[pick, np.arange(18)]


def _poisoned_nominal(problem):
    """Row i: the nominal gait with coordinate i (mod 18) set to NaN, +-inf or +-1e6."""
    x = _nominal_batch(problem)
    for i in range(P):
        x[i, (5 * i) % 18] = (np.nan, np.inf, -np.inf, 1e6, -1e6)[i % 5]
    return x


def _check_batch(problem, x):
    fitness, metrics = problem.evaluate(x)
    f = np.asarray(fitness)
    assert f.shape == (P,)
    assert not np.any(np.isnan(f)), f
    assert np.all(np.isfinite(f) | (f == np.inf)), f
    for k, v in metrics.items():
        v = np.asarray(v)
        assert v.shape == (P,) and np.all(np.isfinite(v)), (k, v)
    viol = np.asarray(metrics["violation"])
    feasible = f < INFEASIBLE
    np.testing.assert_array_equal(feasible, viol <= 0)  # feasible iff no violation
    assert np.all(f[feasible] <= FEASIBLE_CAP)
    assert np.all(f[~feasible] >= INFEASIBLE)
    # The EDA's ranking puts every feasible gait before every infeasible one.
    order, _, _ = eda.rank(jnp.asarray(f))
    ranked = feasible[np.asarray(order)]
    assert not np.any(ranked[1:] & ~ranked[:-1]), ranked
    return f, metrics


BATCHES = (["hand_made", "poisoned_nominal"] + [f"uniform_{s}" for s in range(4)]
           + [f"mixture_{s}" for s in range(4)])


@pytest.mark.parametrize("batch", BATCHES)
def test_adversarial_batches_score_finite_and_rank_feasible_first(problem, batch):
    if batch == "hand_made":
        x = _hand_made(problem)
    elif batch == "poisoned_nominal":
        x = _poisoned_nominal(problem)
    elif batch.startswith("uniform"):
        x = _random_uniform(int(batch[-1]))
    else:
        x = _mixture(problem, 100 + int(batch[-1]))
    assert x.shape == (P, 18)
    f, _ = _check_batch(problem, x)
    if batch == "hand_made":
        assert f[13] == pytest.approx(1.0, abs=1e-5)  # the nominal gait, next to the extremes
        assert np.all(f[:10] >= INFEASIBLE)  # constant vectors violate the bounds (GC2)


def test_exact_limits_are_inside_the_bounds(problem):
    """A gait exactly at the joint limits has no GC2 (bounds) violation; one ulp outside has."""
    _, m = problem.evaluate(_hand_made(problem))
    gc2 = np.asarray(m["gc2"])
    assert gc2[10] == 0 and gc2[11] == 0 and gc2[12] == 0
    assert gc2[14] > 0 and gc2[15] > 0


def _perturbed_nominal(problem, seed=0):
    rng = np.random.default_rng(seed)
    x = _nominal_batch(problem)
    return (x + rng.normal(0, 0.02, x.shape)).astype(np.float32)


@pytest.mark.parametrize("kind", ["qvel_1e12", "qpos_1e6", "ctrl_nan", "decision_nan_inf"])
@pytest.mark.parametrize("index", [0, 9])
def test_one_bad_individual_leaves_the_others_unchanged(problem, kind, index):
    """A simulator blow-up (or an absurd decision) in one individual changes no other row:
    the batch with the bad individual equals, row for row, the batch without it."""
    x = _perturbed_nominal(problem)
    rollout = problem.simulator.rollout

    def poisoned(ctrl, qpos, qvel):
        ctrl, qpos, qvel = np.array(ctrl), np.array(qpos), np.array(qvel)
        if kind == "qvel_1e12":
            qvel[index] = 1e12
        elif kind == "qpos_1e6":
            qpos[index] = 1e6
        elif kind == "ctrl_nan":
            ctrl[index, ctrl.shape[1] // 3] = np.nan
        return rollout(ctrl, qpos, qvel)

    f_ref, m_ref = problem.evaluate(x)
    bad = x.copy()
    if kind == "decision_nan_inf":
        bad[index] = np.where(np.arange(18) % 2 == 0, np.nan, np.inf)
        f_bad, m_bad = problem.evaluate(bad)
    else:
        problem.simulator.rollout = poisoned
        try:
            f_bad, m_bad = problem.evaluate(bad)
        finally:
            problem.simulator.rollout = rollout
        assert float(np.asarray(m_bad["unstable"])[index]) == 1.0  # a genuine blow-up
    f_bad = np.asarray(f_bad)
    assert not np.isnan(f_bad[index]) and f_bad[index] >= INFEASIBLE
    others = np.arange(P) != index
    np.testing.assert_array_equal(np.asarray(f_bad)[others], np.asarray(f_ref)[others])
    for k in m_ref:
        np.testing.assert_array_equal(np.asarray(m_bad[k])[others],
                                      np.asarray(m_ref[k])[others], err_msg=k)


def test_native_biped_run_is_bit_reproducible(problem):
    """Same seed, same backend, same device: the whole optimization is identical bit for bit
    (state, key, and every history metric except 'elapsed')."""
    strategy = eda.pbilc(18, P, 8, learning_rate=0.05, lower=problem.lower, upper=problem.upper)

    def objective(x):
        fitness, m = problem.evaluate(x)
        return np.asarray(fitness), {"torque": np.asarray(m["torque"])}

    runs = [optimize(objective, strategy, jax.random.key(3), problem.nominal(), 0.05, 3,
                     progress=False, jit_objective=False) for _ in range(2)]
    a, b = runs
    for x, y in zip(jax.tree.leaves(a.state), jax.tree.leaves(b.state), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(jax.random.key_data(a.key), jax.random.key_data(b.key))
    for k in a.history:
        if k != "elapsed":
            np.testing.assert_array_equal(a.history[k], b.history[k], err_msg=k)
    assert np.all(np.isfinite(a.history["best_so_far"]))


def test_native_simulator_pads_smaller_batches_to_the_compiled_one(problem):
    """The simulator pads a smaller batch to the largest it has run (copies of the last gait)
    and drops the padding: its rows equal those of the full batch, bit for bit; and the
    problem's metrics are its per-gait metrics of the simulator's trajectories."""
    sim = problem.simulator
    x = _perturbed_nominal(problem, seed=1)
    full = jax.device_get(problem.raw_metrics(x))
    assert sim.batch == P
    part = jax.device_get(problem.raw_metrics(x[:5]))
    assert sim.batch == P  # padded, not recompiled for 5
    traj = sim.trajectories(x)
    again = jax.device_get(jax.jit(jax.vmap(problem.gait_metrics))(jnp.asarray(x), traj))
    for k in full:
        assert part[k].shape == (5,)
        np.testing.assert_array_equal(part[k], full[k][:5], err_msg=k)
        np.testing.assert_array_equal(again[k], full[k], err_msg=k)
    samples = sim.simulate(x[:3])
    n = problem.gait.samples_per_step * problem.gait.num_steps
    assert samples.qpos.shape == (3, n, 9) and samples.unstable.shape == (3,)
