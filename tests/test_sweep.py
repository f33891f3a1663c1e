"""Vmapped sweeps: R runs in one loop give the runs made alone (same seeds, same alphas)."""

import jax
import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.eda import pbilc
from edagait_jax.optimize import optimize
from edagait_jax.problem import BipedProblem
from edagait_jax.sweep import vmapped_runs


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
