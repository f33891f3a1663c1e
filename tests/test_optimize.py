"""Tests of the loop (edagait_jax.optimize): metrics, aux, host objective, checkpoint/resume,
progress, the choice of host or jitted objective, the printed result."""

import io
import warnings
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax import eda
from edagait_jax.checkpoint import checkpoint_steps
from edagait_jax.loop import (
    HostObjective,
    HostObjectiveWarning,
    is_host_objective,
    make_step,
    run_scan,
)
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.optimize import optimize, resume
from edagait_jax.progress import Progress

D, P, Q = 4, 10, 5
MEAN0 = np.full(D, 2.0, np.float32)


def sphere_aux(x):
    """Sphere cost with an aux dict: the cost is sum x^2, aux 'l1' is sum |x|."""
    return jnp.sum(x**2, axis=-1), {"l1": jnp.sum(jnp.abs(x), axis=-1)}


def max_abs_host(x):
    """Host objective (numpy in, numpy out); max |x| is exact in any evaluation order."""
    assert isinstance(x, np.ndarray)
    return np.max(np.abs(x), axis=-1)


def sum_sq_numpy(x):
    """A numpy objective that JAX cannot trace (np.asarray of a tracer raises)."""
    return np.sum(np.asarray(x) ** 2, axis=-1)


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
    from edagait_jax.loop import generation_metrics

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


# ----------------------------------------------------------------------------------------------
# Progress where stderr is a log, and the Python API as the README shows it.


class _Clock:
    """A settable clock for Progress."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def _record(g):
    return {"generation": g, "best_so_far": 1.0 / g, "mean_sigma": 0.5}


def test_progress_in_a_log_is_a_few_plain_lines(strategy, capsys):
    """A 60-generation run with progress on and stderr not a terminal (as under pytest) writes
    plain lines, no tqdm updates (no carriage returns), at most one per 5 s plus the last
    generation's: here, a handful at most."""
    optimize(sphere_aux, strategy, jax.random.key(0), MEAN0, 1.0, 60, progress=True)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert "\r" not in err and 1 <= len(lines) <= 4, err
    assert all(line.startswith("EDA: generation ") for line in lines), lines
    assert lines[-1].startswith("EDA: generation 60/60, best ")


def test_progress_lines_every_5_s_with_the_recent_rate():
    """With a clock: the first generation takes 10 s (compilation), the next 39 take 0.5 s
    each. A line comes at most every 5 s (generations 1, 11, 21, 31) and at the last (40); its
    rate is over the generations since the previous line, without the compile (2 generations/s
    = 20 evaluations/s at P = 10, not the 40/29.5 s of a cumulative mean); with every=20, lines
    come every 20 generations instead, the rarer of the two."""
    for every, gens in ((1, [1, 11, 21, 31, 40]), (20, [20, 40])):
        clock, out = _Clock(), io.StringIO()
        bar = Progress(40, 0, 10, stream=out, every=every, clock=clock)
        for g in range(1, 41):
            clock.t = 10.0 + 0.5 * (g - 1)
            bar.update(_record(g))
        bar.close()
        lines = out.getvalue().splitlines()
        assert [int(line.split()[2].split("/")[0].rstrip(",")) for line in lines] == gens, lines
        assert bar.lines == len(gens)
        assert all(" 20 evals/s" in line for line in lines[1:]), lines
    clock, out = _Clock(), io.StringIO()
    first = Progress(40, 0, 10, stream=out, every=1, clock=clock)
    clock.t = 10.0
    first.update(_record(1))  # only the first generation so far: its rate, compile included
    assert ", 1 evals/s, 10 s, about 6 min 30 s left" in out.getvalue()


def test_progress_bar_on_a_terminal_shows_the_recent_rate():
    """On a terminal a tqdm bar; its evals/s is over the last 10 generations (0.1 s each at
    P = 10: 100), not a mean that includes the 10 s of the first generation (about 17)."""
    clock, out = _Clock(), _Terminal()
    bar = Progress(20, 0, 10, stream=out, clock=clock)
    for g in range(1, 21):
        clock.t = 10.0 + 0.1 * (g - 1)
        bar.update(_record(g))
    bar.close()
    text = out.getvalue()
    assert "\r" in text and "20/20" in text and bar.lines == 0
    assert text.rstrip().rsplit("evals_s=", 1)[1].startswith("100,"), text[-200:]


class _Problem:
    """A stand-in problem declaring the objective contract (DeclaredObjective): JAX on "mjx",
    numpy on "mujoco"; it notes what it was called with and whether it was prepared."""

    takes_best_so_far = False

    def __init__(self, backend):
        self.backend, self.seen, self.prepared = backend, [], []

    @property
    def host(self):
        return self.backend == "mujoco"

    def prepare(self, population_size):
        self.prepared.append(population_size)

    def __call__(self, x):
        self.seen.append(type(x))
        if self.backend == "mjx":
            return jnp.sum(x**2, axis=-1)
        return np.sum(np.asarray(x) ** 2, axis=-1)


def test_auto_picks_host_or_jit_by_what_the_objective_is(strategy):
    """jit_objective="auto" follows the declared contract: an objective declaring host=True (a
    problem on the native backend) is called on the host with numpy arrays (no warning, no
    trace attempt); one declaring host=False (MJX) is traced into the jitted step; both are
    prepared once, before the first generation, with the population size; a plain function
    declares nothing: it is traced, and one that cannot be falls back to the host once, with
    one HostObjectiveWarning, giving what jit_objective=False gives (or what HostObjective
    declares)."""
    native, mjx = _Problem("mujoco"), _Problem("mjx")
    assert is_host_objective(native) is True and is_host_objective(mjx) is False
    assert is_host_objective(sum_sq_numpy) is None
    assert is_host_objective(HostObjective(sum_sq_numpy)) is True
    with warnings.catch_warnings():
        warnings.simplefilter("error", HostObjectiveWarning)
        optimize(native, strategy, jax.random.key(1), MEAN0, 1.0, 3, progress=False)
        optimize(mjx, strategy, jax.random.key(1), MEAN0, 1.0, 3, progress=False)
        declared = optimize(HostObjective(sum_sq_numpy), strategy, jax.random.key(1), MEAN0,
                            1.0, 5, progress=False)
    assert native.seen == [np.ndarray] * 3
    assert len(mjx.seen) == 1 and issubclass(mjx.seen[0], jax.core.Tracer)  # traced once
    assert native.prepared == mjx.prepared == [strategy.population_size]
    with pytest.warns(HostObjectiveWarning, match="cannot be traced") as rec:
        auto = optimize(sum_sq_numpy, strategy, jax.random.key(1), MEAN0, 1.0, 5, progress=False)
    assert len(rec) == 1
    host = optimize(sum_sq_numpy, strategy, jax.random.key(1), MEAN0, 1.0, 5, progress=False,
                    jit_objective=False)
    _assert_same(auto.state, host.state)
    _assert_same(declared.state, host.state)


def test_readme_python_api_on_the_native_backend():
    """The README's ``edagait_jax.optimize(problem, eda, key, mean, std, generations)``
    runs as written on the native backend (a host function, detected without a warning), at
    P = 8 and one walking step; the result prints as a few lines, no arrays."""
    import edagait_jax
    from edagait_jax import BipedProblem, GaitConfig, pbilc

    problem = BipedProblem(backend="mujoco", gait=GaitConfig(num_steps=1))
    eda_ = pbilc(num_dims=problem.num_dims, population_size=8, num_selected=4,
                 learning_rate=0.01, lower=problem.lower, upper=problem.upper)
    with warnings.catch_warnings():
        warnings.simplefilter("error", HostObjectiveWarning)
        result = edagait_jax.optimize(problem, eda_, jax.random.key(0),
                                      problem.nominal(), 0.02, 2, progress=False)
    assert len(result.records) == 2 and float(result.state.best_fitness) < INFEASIBLE
    text = repr(result)
    assert str(result) == text and len(text.splitlines()) <= 5 and len(text) < 500, text
    assert text.startswith("OptimizeResult: 2 generations, 16 evaluations, ")
    assert f"best fitness {float(result.state.best_fitness):.6g}" in text
    assert "array" not in text and "run_dir: none" in text


def _readme_block(needle: str) -> str:
    """The Python code block that contains ``needle``, in the README or in docs/quickstart.md
    (where the README's longer examples live)."""
    root = Path(__file__).resolve().parents[1]
    text = "".join((root / name).read_text() for name in ("README.md", "docs/quickstart.md"))
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    (block,) = [b for b in blocks if needle in b]
    return block


def test_readme_checkpointed_snippet_runs_twice_in_a_row(tmp_path, monkeypatch, capsys):
    """The quick start's ``optimize(..., run_dir="runs/api", resume=True)`` snippet
    (docs/quickstart.md, linked from the README), exactly as written (its ``problem`` and
    ``eda`` those of the snippet before it, at P = 8 and one walking step), runs twice in a row
    in one folder: the first call runs the 50 generations, the second finds them checkpointed
    and returns the same run at once, instead of refusing the folder."""
    from edagait_jax import BipedProblem, GaitConfig, pbilc

    code = _readme_block('run_dir="runs/api"')
    problem = BipedProblem(backend="mujoco", gait=GaitConfig(num_steps=1))
    eda_ = pbilc(num_dims=problem.num_dims, population_size=8, num_selected=4,
                 learning_rate=0.01, lower=problem.lower, upper=problem.upper)
    monkeypatch.chdir(tmp_path)
    results = []
    for _ in range(2):
        scope = {"jax": jax, "problem": problem, "eda": eda_}
        exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - the README's own code
        results.append(scope["result"])
    first, second = results
    assert checkpoint_steps(tmp_path / "runs" / "api")[-1] == 50
    assert len(second.records) == 50 and second.wall_time < first.wall_time
    _assert_same(first.state, second.state)
    np.testing.assert_array_equal(first.history["best_so_far"], second.history["best_so_far"])
    printed = capsys.readouterr().out.split("OptimizeResult: ")[1:]
    assert len(printed) == 2 and all(p.startswith("50 generations, 400 evaluations, ")
                                     for p in printed), printed
    assert "run_dir: runs/api" in printed[1]


def test_readme_python_api_on_mjx():
    """The same call on MJX: the problem is traced into the jitted step (no fallback
    warning), its normalization reference computed before the trace."""
    import edagait_jax
    from edagait_jax import BipedProblem, GaitConfig, pbilc

    problem = BipedProblem(backend="mjx", gait=GaitConfig(num_steps=1))
    eda_ = pbilc(num_dims=problem.num_dims, population_size=4, num_selected=2,
                 learning_rate=0.01, lower=problem.lower, upper=problem.upper)
    with warnings.catch_warnings():
        warnings.simplefilter("error", HostObjectiveWarning)
        result = edagait_jax.optimize(problem, eda_, jax.random.key(0),
                                      problem.nominal(), 0.02, 2, progress=False)
    assert len(result.records) == 2 and float(result.state.best_fitness) < INFEASIBLE
    assert problem.reference is not None
