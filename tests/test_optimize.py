"""Tests of the loop (edagait_jax.optimize): metrics, aux, host objective, checkpoint/resume."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax import eda
from edagait_jax.checkpoint import checkpoint_steps
from edagait_jax.optimize import make_step, optimize, resume, run_scan

D, P, Q = 4, 10, 5
MEAN0 = np.full(D, 2.0, np.float32)


def sphere_aux(x):
    """Sphere cost with an aux dict: the cost is sum x^2, aux 'l1' is sum |x|."""
    return jnp.sum(x**2, axis=-1), {"l1": jnp.sum(jnp.abs(x), axis=-1)}


def max_abs_host(x):
    """Host objective (numpy in, numpy out); max |x| is exact in any evaluation order."""
    assert isinstance(x, np.ndarray)
    return np.max(np.abs(x), axis=-1)


def max_abs(x):
    return jnp.max(jnp.abs(x), axis=-1)


@pytest.fixture(scope="module")
def strategy():
    return eda.pbilc(D, P, Q, learning_rate=0.2)


def _assert_same(a, b):
    same = jax.tree.map(lambda x, y: np.array_equal(np.asarray(x), np.asarray(y)), a, b)
    assert all(jax.tree.leaves(same)), same


def _history_without_elapsed(history):
    return {k: v for k, v in history.items() if k != "elapsed"}


def test_metrics_and_aux_of_best(strategy):
    """History has one row per generation; aux is that of the generation's best individual."""
    res = optimize(sphere_aux, strategy, jax.random.key(0), MEAN0, 1.0, 12, progress=False)
    h = res.history
    assert len(res.records) == 12
    np.testing.assert_array_equal(h["generation"], np.arange(1, 13))
    np.testing.assert_array_equal(h["evaluations"], np.arange(1, 13) * P)
    assert np.all(np.diff(h["best_so_far"]) <= 0)
    assert np.all(h["best_so_far"] <= h["best_cost"])
    assert np.all(h["mean_cost"] >= h["best_cost"])
    assert np.all(h["aux_l1"] ** 2 >= h["best_cost"] - 1e-5)  # (sum|x|)^2 >= sum x^2
    assert np.all(h["aux_l1"] ** 2 <= D * h["best_cost"] + 1e-5)  # Cauchy-Schwarz
    assert float(res.state.best_fitness) == pytest.approx(h["best_so_far"][-1])
    assert np.all(np.diff(h["elapsed"]) >= 0)


def test_same_seed_same_result_and_scan_agrees(strategy):
    """Two eager runs with one seed are identical; run_scan follows the same key stream."""
    a = optimize(sphere_aux, strategy, jax.random.key(7), MEAN0, 1.0, 10, progress=False)
    b = optimize(sphere_aux, strategy, jax.random.key(7), MEAN0, 1.0, 10, progress=False)
    _assert_same(a.state, b.state)
    c = optimize(sphere_aux, strategy, jax.random.key(8), MEAN0, 1.0, 10, progress=False)
    assert not np.array_equal(a.state.mean, c.state.mean)
    state, metrics = jax.jit(lambda k: run_scan(strategy, sphere_aux, k, MEAN0, 1.0, 10))(
        jax.random.key(7)
    )
    np.testing.assert_allclose(state.mean, a.state.mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(metrics["best_so_far"], a.history["best_so_far"], rtol=1e-5)


def test_make_step_no_retrace(strategy):
    """The jitted generation step traces the objective once over many generations."""
    step = make_step(strategy, chex.assert_max_traces(sphere_aux, n=1))
    carry = (strategy.init(None, MEAN0, 1.0), jax.random.key(0))
    for _ in range(6):
        carry, metrics = step(carry)
    assert int(metrics["generation"]) == 6


def test_host_objective_path(strategy):
    """A numpy host objective (jit_objective=False) runs and matches the JAX objective."""
    seen = []
    host = optimize(max_abs_host, strategy, jax.random.key(1), MEAN0, 1.0, 15, progress=True,
                    jit_objective=False, callback=seen.append)
    jx = optimize(max_abs, strategy, jax.random.key(1), MEAN0, 1.0, 15, progress=False)
    assert [r["generation"] for r in seen] == list(range(1, 16))
    assert host.history["best_so_far"][-1] < 2.0
    np.testing.assert_allclose(host.state.mean, jx.state.mean, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(host.history["best_so_far"], jx.history["best_so_far"])


@pytest.mark.parametrize("jit_objective", [True, False])
def test_resume_is_bit_exact(strategy, tmp_path, jit_objective):
    """Stopping at generation 13 and resuming to 30 equals the straight 30-generation run,
    bit for bit, in the strategy state, the carried key and the metrics history."""
    objective = sphere_aux if jit_objective else (
        lambda x: (np.sum(x**2, -1), {"l1": np.sum(np.abs(x), -1)}))
    kw = dict(checkpoint_every=5, progress=False, jit_objective=jit_objective)
    straight = optimize(objective, strategy, jax.random.key(3), MEAN0, 1.0, 30,
                        run_dir=tmp_path / "straight", **kw)
    optimize(objective, strategy, jax.random.key(3), MEAN0, 1.0, 13,
             run_dir=tmp_path / "stopped", **kw)
    steps = sorted(int(p.name) for p in (tmp_path / "stopped" / "checkpoints").iterdir()
                   if p.name.isdigit())
    assert steps[-1] == 13  # a checkpoint at the end of the stopped run
    assert checkpoint_steps(tmp_path / "stopped") == steps  # orbax's list is the directories'
    resumed = resume(tmp_path / "stopped", objective, strategy, 30, **kw)
    _assert_same(straight.state, resumed.state)
    np.testing.assert_array_equal(jax.random.key_data(straight.key),
                                  jax.random.key_data(resumed.key))
    hs, hr = _history_without_elapsed(straight.history), _history_without_elapsed(resumed.history)
    assert hs.keys() == hr.keys()
    for k in hs:
        np.testing.assert_array_equal(hs[k], hr[k], err_msg=k)
    assert len(resumed.records) == 30
    final = sorted(int(p.name) for p in (tmp_path / "stopped" / "checkpoints").iterdir()
                   if p.name.isdigit())
    assert final[-1] == 30


def test_resume_evosax_state(tmp_path):
    """Resume also restores an evosax (CMA-ES) state exactly."""
    s = eda.make_strategy("cma_es", num_dims=D, population_size=P)
    kw = dict(checkpoint_every=4, progress=False)
    straight = optimize(sphere_aux, s, jax.random.key(4), MEAN0, 1.0, 10, **kw)
    optimize(sphere_aux, s, jax.random.key(4), MEAN0, 1.0, 6, run_dir=tmp_path, **kw)
    resumed = resume(tmp_path, sphere_aux, s, 10, **kw)
    _assert_same(straight.state, resumed.state)


def test_resume_without_checkpoint_raises(strategy, tmp_path):
    """resume() on an empty run directory raises FileNotFoundError."""
    with pytest.raises(FileNotFoundError):
        resume(tmp_path, sphere_aux, strategy, 10)


def test_counts_of_feasible_and_infeasible_costs(strategy):
    """num_feasible / num_infeasible count the costs below / not below INFEASIBLE (a NaN is
    infeasible) and add up to P; num_failed counts only the non-finite costs."""
    from edagait_jax.objective.cost import INFEASIBLE
    from edagait_jax.optimize import generation_metrics

    fitness = jnp.array([0.5, INFEASIBLE, INFEASIBLE + 3.0, jnp.nan, 2.0, jnp.inf, 600.0,
                         INFEASIBLE - 1.0, 0.1, 1e9])
    state = strategy.init(None, MEAN0, 1.0)
    m = generation_metrics(state, jnp.zeros((P, D)), fitness, {})
    assert (int(m["num_feasible"]), int(m["num_infeasible"]), int(m["num_failed"])) == (5, 5, 2)


def test_history_of_a_resumed_older_run_keeps_new_metrics():
    """Records restored from a checkpoint written before a metric existed lack it: the history
    keeps the metric, NaN in those generations, instead of dropping it."""
    from edagait_jax.optimize import _records_to_history

    h = _records_to_history([{"generation": 1}, {"generation": 2, "num_feasible": 7}])
    np.testing.assert_array_equal(h["generation"], [1, 2])
    assert np.isnan(h["num_feasible"][0]) and h["num_feasible"][1] == 7
