"""One objective for the library and the command line.

Law checked: a :class:`~edagait_jax.problem.BipedProblem` built in Python from a config ranks
gaits exactly as ``edagait optimize`` with that config does. ``search_objective(problem,
cfg.robust, cfg.confirm)`` (eq. 12
with the feasibility-first rule, ranked over K perturbed robots redrawn every generation, the
long-replay confirmation on the exact model and on perturbed robots), driven by
:func:`edagait_jax.optimize` with the config's strategy, seed, mean and sigma0, gives the same
best cost every generation and hands over the gait the CLI's ``best_gait.json`` holds, bit for
bit.
"""

import csv
import json

import jax
import numpy as np

from edagait_jax import BipedProblem, optimize, pbilc, search_objective
from edagait_jax.cli import main
from edagait_jax.config import preset

OVERRIDES = {"eda.population": "8", "eda.selected": "4", "eda.generations": "3",
             "eda.backend": "mujoco", "gait.num_steps": "1", "objective.replay_steps": "10",
             "objective.robust_models": "2", "objective.robust_redraw": "true",
             "objective.confirm_robots": "2", "objective.check_robots": "0"}


def test_the_library_objective_ranks_as_edagait_optimize(tmp_path):
    sets = [a for k, v in OVERRIDES.items() for a in ("--set", f"{k}={v}")]
    assert main(["optimize", "--preset", "paper", *sets, "--no-progress", "--no-figures",
                 "--out", str(tmp_path / "cli")]) == 0
    gait = json.loads((tmp_path / "cli" / "best_gait.json").read_text())
    with open(tmp_path / "cli" / "metrics.csv", newline="") as f:
        cli_best = [float(r["best_so_far"]) for r in csv.DictReader(f)]

    cfg = preset("paper").with_overrides(OVERRIDES)
    problem = BipedProblem(spec=cfg.spec, gait=cfg.gait, objective=cfg.objective,
                           backend=cfg.eda.backend)
    e = cfg.eda
    strategy = pbilc(num_dims=problem.num_dims, population_size=e.population,
                     num_selected=e.selected, learning_rate=e.learning_rate,
                     lower=problem.lower, upper=problem.upper, min_std=e.min_std)
    objective = search_objective(problem, cfg.robust, cfg.confirm)
    result = optimize(objective, strategy, jax.random.key(e.seed),
                      np.asarray(problem.nominal(), np.float32), e.sigma0, e.generations,
                      progress=False)
    np.testing.assert_array_equal(np.asarray(result.history["best_so_far"], np.float32),
                                  np.asarray(cli_best, np.float32))
    np.testing.assert_array_equal(np.asarray(result.state.best_solution, np.float64),
                                  np.asarray(gait["decision"], np.float64))


def test_the_problem_cache_keys_on_the_physics_section():
    """Only the physics section (``objective``, what the compiled metrics read) keys the problem
    cache: a config that differs in its confirmation, robust or check sections reuses the
    simulator and its programs; a physics field builds another problem."""
    from edagait_jax import runs

    cfg = preset("paper").with_overrides({"eda.backend": "mujoco", "gait.num_steps": "1"})
    a = runs.make_problem(cfg)
    other = cfg.with_overrides({"check.seed": "7", "confirm.robots": "4",
                                "confirm.min_robustness": "0.9", "robust.ranges.mass": "0.2"})
    assert (other.check.seed, other.confirm.robots, other.robust.ranges.mass) == (7, 4, 0.2)
    b = runs.make_problem(other)
    assert b is a and b.simulator is a.simulator and b.gait_metrics is a.gait_metrics
    c = runs.make_problem(cfg.with_overrides({"objective.w_fall": "11"}))
    assert c.simulator is not a.simulator
