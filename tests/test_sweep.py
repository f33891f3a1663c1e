"""Vmapped sweeps: R runs in one loop give the runs made alone (same seeds, same alphas)."""

import jax
import numpy as np
import pytest

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.eda import make_strategy, pbilc
from edagait_jax.optimize import optimize
from edagait_jax.problem import BipedProblem
from edagait_jax.sweep import RunGroup, vmapped_groups, vmapped_runs


def test_vmapped_runs_equal_lone_runs():
    problem = BipedProblem(backend="mujoco", gait=GaitConfig(num_steps=1))

    def objective(x):
        return np.asarray(problem.evaluate(x)[0])

    eda = pbilc(18, 8, 4, learning_rate=0.01, lower=problem.lower, upper=problem.upper)
    seeds, alphas = [0, 1, 0], [0.01, 0.01, 0.2]
    states, history = vmapped_runs(objective, eda, seeds, alphas, problem.nominal(), 0.02, 4)
    assert history.shape == (4, 3)
    assert np.all(np.diff(history, axis=0) <= 0)  # best-so-far never gets worse
    for r, (seed, alpha) in enumerate(zip(seeds, alphas, strict=True)):
        alone = optimize(objective, eda, jax.random.key(seed), problem.nominal(), 0.02, 4,
                         progress=False, jit_objective=False, learning_rate=alpha)
        # Same keys, so the same populations; the fitness of a gait may differ in the last
        # float32 bits with its batch, hence a tolerance (measured: equal or ~1e-7 relative).
        np.testing.assert_allclose(np.asarray(states.mean)[r], np.asarray(alone.state.mean),
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(history[-1, r], float(alone.state.best_fitness), rtol=1e-5)


def _sphere(x):
    return np.sum(np.asarray(x, np.float64) ** 2, axis=-1).astype(np.float32)


def test_vmapped_runs_of_an_evosax_strategy():
    """CMA-ES has no alpha (registry: traced_alpha False) but its runs vmap: the learning rates
    are ignored, and run r equals the same seed run alone."""
    es = make_strategy("cma_es", num_dims=3, population_size=6)
    states, history = vmapped_runs(_sphere, es, [0, 1], [0.01, 0.5], np.ones(3), 0.5, 5)
    assert history.shape == (5, 2)
    for r, seed in enumerate([0, 1]):
        alone = optimize(_sphere, es, jax.random.key(seed), np.ones(3), 0.5, 5, progress=False,
                         jit_objective=False)
        np.testing.assert_allclose(history[-1, r], float(alone.state.best_fitness), rtol=1e-5)


def test_vmapped_runs_refuses_an_unregistered_strategy():
    eda = pbilc(3, 6, 3)._replace(name="not_registered")
    with pytest.raises(ValueError, match="does not vmap"):
        vmapped_runs(_sphere, eda, [0], [0.1], np.ones(3), 0.5, 1)


def test_vmapped_runs_with_per_run_stds_equal_lone_runs():
    """Runs of different sigma0 in one program: run r equals the run of seed r alone with
    sigma0 = stds[r] (same keys, same initial Gaussian, so the same populations)."""
    eda = pbilc(3, 6, 3, learning_rate=0.2)
    seeds, stds = [0, 0, 1], [0.1, 0.5, 1.0]
    states, history = vmapped_runs(_sphere, eda, seeds, [0.2] * 3, np.ones(3), 0.0, 5,
                                   stds=stds)
    for r, (seed, s) in enumerate(zip(seeds, stds, strict=True)):
        alone = optimize(_sphere, eda, jax.random.key(seed), np.ones(3), s, 5, progress=False,
                         jit_objective=False)
        np.testing.assert_allclose(np.asarray(states.std)[r], np.asarray(alone.state.std),
                                   rtol=1e-6)
        np.testing.assert_allclose(history[-1, r], float(alone.state.best_fitness), rtol=1e-6)
    assert not np.allclose(np.asarray(states.std)[0], np.asarray(states.std)[1])
    with pytest.raises(ValueError, match="one entry per run"):
        vmapped_runs(_sphere, eda, [0, 1], [0.2, 0.2], np.ones(3), 0.5, 1, stds=[0.1])


class _CountingSphere:
    """The sphere objective, recording the batch size of every call and the ``best_so_far`` it
    was handed (the confirmation's per-run split needs one entry per run of every group)."""

    host, takes_best_so_far = True, True  # the contract it declares (loop.DeclaredObjective)

    def __init__(self):
        self.calls = []

    def prepare(self, population_size: int) -> None:
        pass

    def __call__(self, x, best_so_far=None):
        self.calls.append((len(x), np.asarray(best_so_far).shape))
        return _sphere(x), {}


def test_vmapped_groups_equal_each_group_run_alone():
    """Two strategies' runs in one program: one objective call a generation over every run of
    both groups, and each group's runs sample and update exactly as in their own vmapped_runs
    (the sphere is evaluated row by row, so the batch cannot change a fitness)."""
    pb = pbilc(3, 6, 3, learning_rate=0.3)
    es = make_strategy("cma_es", num_dims=3, population_size=6)
    groups = [RunGroup(pb, [0, 1], [0.3, 0.3], np.ones(3), 0.5),
              RunGroup(es, [2, 3, 4], [0.0] * 3, np.ones(3), 0.5)]
    objective = _CountingSphere()
    hists = vmapped_groups(objective, groups, 5)
    assert objective.calls == [(5 * 6, (5,))] * 5  # (2 + 3) runs x P = 6, one call a generation
    for grp, hist, (strategy, seeds) in zip(groups, hists, [(pb, [0, 1]), (es, [2, 3, 4])],
                                            strict=True):
        states, alone = vmapped_runs(_sphere, strategy, seeds, [0.3] * len(seeds), np.ones(3),
                                     0.5, 5)
        np.testing.assert_array_equal(hist, alone)
        np.testing.assert_array_equal(grp.best_solution, np.asarray(states.best_solution))
        assert np.all(np.diff(hist, axis=0) <= 0)  # best-so-far never gets worse


def test_vmapped_groups_refuses_unequal_populations():
    groups = [RunGroup(pbilc(3, 6, 3), [0], [0.1], np.ones(3), 0.5),
              RunGroup(pbilc(3, 8, 4), [0], [0.1], np.ones(3), 0.5)]
    with pytest.raises(ValueError, match="same population"):
        vmapped_groups(_sphere, groups, 1)
    with pytest.raises(ValueError, match="at least one group"):
        vmapped_groups(_sphere, [], 1)
