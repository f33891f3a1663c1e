"""What a user reads: honest counts and summaries, gait-file formats, help and error messages.

Tiny real runs on the native MuJoCo backend (2 generations of 8 gaits) through
:func:`edagait_jax.cli.main`, as in tests/test_cli.py.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from edagait_jax import plots
from edagait_jax.biped.gait import DECISION_NAMES
from edagait_jax.cli import build_parser, main
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.runs import driver, handover
from edagait_jax.runs.files import METRICS_COLUMNS, read_csv

P = 8
TINY = ["--population", str(P), "--selected", "4", "--checkpoint-every", "1", "--backend",
        "mujoco", "--no-progress"]


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


class _Recording:
    """The run's host objective, keeping the fitness of every generation it scored."""

    takes_best_so_far = True

    def __init__(self, inner):
        self.inner, self.fitness = inner, []

    def __call__(self, x, best_so_far=None):
        fitness, aux = self.inner(x, best_so_far=best_so_far)
        self.fitness.append(np.array(fitness))
        return fitness, aux

    @property
    def num_replays(self):
        return self.inner.num_replays


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A 2-generation run at sigma0 = 0.05 rad (a mix of feasible and infeasible samples) with
    the fitness values it handed to the strategy, and what it printed."""
    out = tmp_path_factory.mktemp("runs") / "counted"
    seen = []
    real = driver.host_objective

    def recording(prob, cfg):
        seen.append(_Recording(real(prob, cfg)))
        return seen[-1]

    mp = pytest.MonkeyPatch()
    mp.setattr(driver, "host_objective", recording)
    try:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(["optimize", *TINY, "--sigma0", "0.03", "--generations", "2", "--out",
                       str(out), "--no-figures"])
    finally:
        mp.undo()
    assert rc == 0
    (objective,) = seen
    return out, objective.fitness, buf.getvalue()


# ----------------------------------------------------------------------------------------------
# A. Honest summaries and counts.


def test_metrics_counts_feasible_and_infeasible_gaits(recorded_run):
    """metrics.csv: num_feasible + num_infeasible = P in every generation, and they equal the
    counts of costs below / not below INFEASIBLE among the fitness values the run handed to
    the strategy; num_failed stays the count of non-finite costs."""
    out, fitness, _ = recorded_run
    header, rows = _rows(out / "metrics.csv")
    assert header == list(METRICS_COLUMNS)
    assert len(rows) == len(fitness) == 2
    for row, f in zip(rows, fitness, strict=True):
        assert f.shape == (P,)
        assert int(row["num_feasible"]) + int(row["num_infeasible"]) == P
        assert int(row["num_feasible"]) == int(np.sum(f < INFEASIBLE))
        assert int(row["num_infeasible"]) == int(np.sum(~(f < INFEASIBLE)))
        assert int(row["num_failed"]) == int(np.sum(~np.isfinite(f)))
    everything = np.concatenate(fitness)
    # The run is informative: some samples infeasible, some not (so num_failed alone, 0 here,
    # would not have told them apart).
    assert np.any(everything >= INFEASIBLE) and np.any(everything < INFEASIBLE)


def test_distribution_header_names_the_decisions(recorded_run):
    """distribution.csv's columns carry the decision names (mean_toe_off.swing.hip, ...)."""
    out, _, _ = recorded_run
    header, rows = _rows(out / "distribution.csv")
    assert header == (["generation"] + [f"mean_{n}" for n in DECISION_NAMES]
                      + [f"std_{n}" for n in DECISION_NAMES])
    assert [int(r["generation"]) for r in rows] == [0, 1, 2]


def test_summary_lists_only_what_exists(recorded_run):
    """Under --no-figures the end-of-run summary lists no figures/ folder (there is none), and
    it lists the files that are there."""
    out, _, printed = recorded_run
    assert not (out / "figures").exists()
    files = printed.split("Files in ")[1]
    assert "figures/" not in files
    for name in ("config.json", "metrics.csv", "distribution.csv", "model.xml",
                 "best_gait.json", "checkpoints/"):
        assert name in files, name
    assert "best_gait_degrees.json" not in files  # written only with --degrees


def test_counts_of_one_are_singular(tmp_path, capsys):
    """A run of one generation of one step says "1 generation" and "1 step", not "1
    generations" (the start line, the summary, evaluate's first line, the printed result of
    the Python API)."""
    import jax

    from edagait_jax.eda import pbilc
    from edagait_jax.optimize import optimize

    run = tmp_path / "one"
    capsys.readouterr()
    assert main(["optimize", *TINY, "--generations", "1", "--out", str(run), "--no-figures",
                 "--set", "gait.num_steps=1", "--check", "0"]) == 0
    out = capsys.readouterr().out
    assert ", 1 generation, backend mujoco)" in out and "Done: 1 generation (" in out, out
    assert main(["evaluate", str(run / "best_gait.json"), "--no-check"]) == 0
    assert "(1 step simulated, " in capsys.readouterr().out
    result = optimize(lambda x: (x**2).sum(axis=1), pbilc(4, P, 4, learning_rate=0.1),
                      jax.random.key(0), np.ones(4, np.float32), 0.1, 1, progress=False)
    assert repr(result).startswith("OptimizeResult: 1 generation, 8 evaluations, ")


def test_start_line_shows_the_settings_of_the_strategy(recorded_run, tmp_path, capsys):
    """PBILc's start line shows Q and alpha; a CMA-ES run's shows neither (it takes neither)."""
    _, _, printed = recorded_run
    first = printed.splitlines()[0]
    assert "pbilc" in first and "Q=4" in first and "alpha=" in first
    capsys.readouterr()
    assert main(["optimize", *TINY, "--strategy", "cma_es", "--generations", "1", "--out",
                 str(tmp_path / "cma"), "--no-figures"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("edagait: optimizing into") and "cma_es" in first
    assert "alpha" not in first and "Q=" not in first and "P=8" in first


def _make_old_format(run: Path) -> None:
    """Rewrites a run's CSVs as older versions wrote them: metrics.csv without the feasible and
    infeasible counts, distribution.csv with mean_0..std_17 column names."""
    header, rows = _rows(run / "metrics.csv")
    old = [c for c in header if c not in ("num_feasible", "num_infeasible")]
    with (run / "metrics.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    header, rows = _rows(run / "distribution.csv")
    rename = {f"{s}_{n}": f"{s}_{i}" for s in ("mean", "std") for i, n in enumerate(DECISION_NAMES)}
    with (run / "distribution.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([rename.get(c, c) for c in header])
        w.writerows([[r[c] for c in header] for r in rows])


def test_old_run_files_still_load_and_resume_consistently(recorded_run, tmp_path):
    """A run written before the new columns: its distribution.csv still draws Fig. 4, and a
    resume rewrites both CSVs with today's header, so every row has every column (the old
    generations' counts are nan, the new ones' add up to P)."""
    run = tmp_path / "old"
    shutil.copytree(recorded_run[0], run)
    _make_old_format(run)
    assert plots.fig_q1_distribution(read_csv(run / "distribution.csv"),
                                     tmp_path / "fig4.png").is_file()
    assert main(["resume", str(run), "--generations", "3", "--no-progress",
                 "--no-figures"]) == 0
    header, rows = _rows(run / "metrics.csv")
    assert header == list(METRICS_COLUMNS)
    assert [int(r["generation"]) for r in rows] == [1, 2, 3]
    assert all(None not in r and len(r) == len(header) for r in rows)
    assert rows[0]["num_feasible"] == rows[1]["num_feasible"] == "nan"
    assert int(rows[2]["num_feasible"]) + int(rows[2]["num_infeasible"]) == P
    header, rows = _rows(run / "distribution.csv")
    assert header[1] == f"mean_{DECISION_NAMES[0]}" and len(header) == 1 + 2 * len(DECISION_NAMES)
    assert [int(r["generation"]) for r in rows] == [0, 1, 2, 3]
    assert all(r[f"std_{DECISION_NAMES[-1]}"] not in ("", "nan", None) for r in rows)


def test_resume_appends_the_same_counts_as_a_straight_run(recorded_run, tmp_path):
    """Resumed from generation 2 to 3, metrics.csv holds the counts a straight 3-generation run
    of the same seed writes."""
    resumed = tmp_path / "resumed"
    shutil.copytree(recorded_run[0], resumed)
    assert main(["resume", str(resumed), "--generations", "3", "--no-progress",
                 "--no-figures"]) == 0
    assert main(["optimize", *TINY, "--sigma0", "0.03", "--generations", "3", "--out",
                 str(tmp_path / "straight"), "--no-figures"]) == 0
    a, b = _rows(resumed / "metrics.csv")[1], _rows(tmp_path / "straight" / "metrics.csv")[1]
    for col in ("num_feasible", "num_infeasible", "num_failed", "best_cost"):
        assert [r[col] for r in a] == [r[col] for r in b], col


def test_evaluate_nominal_scores_cost_one_with_units(capsys):
    """evaluate --nominal scores the nominal gait without a file: cost 1 (eq. 12 is normalized
    by that gait), each metric printed with its unit and meaning; --json keeps the names and
    values and adds the units."""
    capsys.readouterr()
    assert main(["evaluate", "--nominal", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["gait"] == "nominal"
    assert doc["metrics"]["cost"] == pytest.approx(1.0, abs=1e-6)
    assert doc["units"]["zmp_dev"] == "m^2" and doc["units"]["torque"] == "N*m"
    assert set(doc["units"]) == set(doc["metrics"])
    assert main(["evaluate", "--nominal"]) == 0
    table = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()[1:]}
    assert float(table["cost"].split()[1]) == pytest.approx(1.0, abs=1e-6)
    assert " m^2 " in table["zmp_dev"] and "eq. 12" in table["zmp_dev"]
    assert " N*m " in table["torque"]


def test_evaluate_nominal_of_a_chosen_robot(capsys):
    """--set picks the robot: the nominal of the 4.6 kg robot also costs 1 (its own
    normalization), with a larger torque than the 2 kg robot's."""
    capsys.readouterr()
    assert main(["evaluate", "--nominal", "--json"]) == 0
    light = json.loads(capsys.readouterr().out)["metrics"]
    assert main(["evaluate", "--nominal", "--json", "--set", "spec.total_mass=4.6"]) == 0
    heavy = json.loads(capsys.readouterr().out)["metrics"]
    assert heavy["cost"] == pytest.approx(1.0, abs=1e-6)
    assert heavy["torque"] > 1.5 * light["torque"]


def test_evaluate_takes_precision_for_mjx(recorded_run, monkeypatch, capsys):
    """evaluate --precision sets the MJX numerics of the problem it builds (eda.precision, as
    optimize --precision does), for a gait file (over its run's) and for --nominal; without it
    the file's own applies. (The problems are built on the native backend here: MJX compiles
    for ~30 s on a CPU; the real MJX call is the EDAGAIT_MJX_TESTS test below.)"""
    from edagait_jax import runs

    real, asked = runs.make_problem, []

    def make_problem(cfg, reference=None, backend=None):
        asked.append((cfg.eda.precision, backend))
        return real(cfg, reference=reference, backend="mujoco")

    monkeypatch.setattr(runs, "make_problem", make_problem)
    gait = str(recorded_run[0] / "best_gait.json")
    capsys.readouterr()
    for argv in ([gait], ["--nominal"]):
        assert main(["evaluate", *argv, "--backend", "mjx", "--precision", "float64",
                     "--no-check", "--json"]) == 0
    assert main(["evaluate", gait, "--backend", "mjx", "--no-check", "--json"]) == 0
    assert asked == [("float64", "mjx"), ("float64", "mjx"), ("auto", "mjx")], asked
    line = _error(["evaluate", gait, "--precision", "double"], capsys)
    assert "--precision" in line and "float64" in line, line


@pytest.mark.skipif(os.environ.get("EDAGAIT_MJX_TESTS") != "1",
                    reason="MJX compile is ~40 s on CPU; set EDAGAIT_MJX_TESTS=1")
def test_evaluate_precision_on_mjx(capsys):
    """evaluate --nominal --backend mjx --precision float64: the MJX problem runs in float64,
    its JSON says so, and the nominal gait costs 1."""
    capsys.readouterr()
    assert main(["evaluate", "--nominal", "--backend", "mjx", "--precision", "float64",
                 "--set", "gait.num_steps=1", "--no-check", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["backend"] == "mjx" and doc["precision"] == "float64"
    assert doc["metrics"]["cost"] == pytest.approx(1.0, abs=1e-6)


def test_fig5_says_the_best_so_far_gait_is_chosen_by_cost(monkeypatch, tmp_path):
    """Fig. 5 labels the best-so-far torque as that of the gait chosen by eq. 12 cost, draws
    that gait's cost beside it and prints why its torque can rise while the cost falls."""
    drawn = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: drawn.append(fig) or Path(path))
    cost = np.array([1002.0, 0.9, 0.8, 0.85, 0.7, 0.7])
    history = dict(generation=np.arange(1, 7), best_cost=cost,
                   aux_torque=np.array([1.7, 1.5, 1.6, 1.4, 1.62, 1.3]))
    plots.fig_torque(history, tmp_path / "fig5.png", nominal_torque=1.65)
    (fig,) = drawn
    top, bottom = fig.axes[:2]
    labels = [t.get_text() for t in top.get_legend().get_texts()]
    assert "best-so-far gait (chosen by eq. 12 cost)" in labels
    assert "cost" in bottom.get_ylabel() and "eq. 12" in bottom.get_ylabel()
    (line,) = [ln for ln in bottom.get_lines() if ln.get_label().startswith("best-so-far")]
    y = np.asarray(line.get_ydata(), float)
    assert np.isnan(y[0])  # no feasible gait yet in generation 1
    np.testing.assert_allclose(y[1:], [0.9, 0.8, 0.8, 0.7, 0.7])
    assert any("torque can rise while its cost falls" in t.get_text() for t in fig.texts)


def test_gait_file_of_an_unknown_format_is_refused(recorded_run, tmp_path, capsys):
    """A gait file whose format is not edagait-gait/1 is refused in one line naming it."""
    doc = json.loads((recorded_run[0] / "best_gait.json").read_text())
    doc["format"] = "edagait-gait/99"
    path = tmp_path / "future.json"
    path.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["evaluate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("edagait: error: ")
    assert "edagait-gait/99" in err and "format" in err


class _StopAt(_Recording):
    """The run's host objective, interrupted (a KeyboardInterrupt, as Ctrl-C raises) at its
    ``at``-th call, i.e. in generation ``at``."""

    def __init__(self, inner, at):
        super().__init__(inner)
        self.at, self.calls = at, 0

    def __call__(self, x, best_so_far=None):
        self.calls += 1
        if self.calls == self.at:
            raise KeyboardInterrupt
        return super().__call__(x, best_so_far)


def _interrupted_gait(run: Path) -> dict:
    doc = json.loads((run / "best_gait.json").read_text())
    assert doc["status"] == "interrupted", doc.get("status")
    assert f"edagait resume {run}" in doc["note"] and "long replay" in doc["note"]
    assert doc["long_replay"] is None and doc["robustness"] is None
    assert np.isfinite(doc["metrics"]["cost"]) and doc["metrics"]["steps_walked"] >= 0
    return doc


def test_interrupted_run_leaves_its_best_gait(tmp_path, monkeypatch, capsys):
    """Ctrl-C in generation 3 of 5: best_gait.json holds the best gait of the 2 complete
    generations (the checkpoint's best_solution, what resume continues from), marked
    ``status: "interrupted"`` with a note of what its metrics are and how to finish, and it
    loads and plays like a finished run's; the last line names it and the resume command. A
    resume finishes the run and rewrites the file as complete."""
    from edagait_jax import runs
    from edagait_jax.checkpoint import latest_valid

    real = driver.host_objective
    monkeypatch.setattr(driver, "host_objective", lambda prob, cfg: _StopAt(real(prob, cfg), 3))
    run = tmp_path / "stopped"
    capsys.readouterr()
    assert main(["optimize", *TINY, "--generations", "5", "--out", str(run), "--no-figures",
                 "--set", "gait.num_steps=1"]) == 130
    err = capsys.readouterr().err.strip()
    assert err == (f"edagait: interrupted at generation 2 of 5; the best gait so far is in "
                   f"{run / 'best_gait.json'}; continue with: edagait resume {run}"), err
    doc = _interrupted_gait(run)
    assert "interrupted at generation 2 of 5" in doc["note"]
    saved = latest_valid(run, quarantine=False)
    assert saved.generation == 2
    np.testing.assert_array_equal(np.asarray(doc["decision"]),
                                  np.asarray(saved.state["best_solution"], np.float64))
    decision, cfg, ref, _ = runs.load_gait(run / "best_gait.json")  # targets and state valid
    assert ref == tuple(json.loads((run / "config.json").read_text())["reference"])
    monkeypatch.setattr(driver, "host_objective", real)
    assert main(["resume", str(run), "--no-progress", "--no-figures"]) == 0
    done = json.loads((run / "best_gait.json").read_text())
    assert done["status"] == "complete" and "note" not in done
    assert done["long_replay"] is not None


def test_interrupted_after_the_loop_leaves_its_best_gait(tmp_path, monkeypatch, capsys):
    """Ctrl-C during the robustness check after the last generation, before best_gait.json is
    written: the file holds the run's best gait as interrupted, and the line says to finish."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(handover, "check_gaits", interrupted)
    run = tmp_path / "after"
    capsys.readouterr()
    assert main(["optimize", *TINY, "--generations", "2", "--out", str(run), "--no-figures",
                 "--set", "gait.num_steps=1", "--check", "2"]) == 130
    err = capsys.readouterr().err.strip()
    assert err == (f"edagait: interrupted after generation 2 of 2, during the robustness "
                   f"check; the best gait so far is in {run / 'best_gait.json'}; finish with: "
                   f"edagait resume {run}"), err
    assert "during the robustness check" in _interrupted_gait(run)["note"]


# ----------------------------------------------------------------------------------------------
# B. Help and errors that read well.

CLASS_NAMES = ("BipedSpec", "GaitConfig", "ObjectiveConfig", "EDAConfig", "RunConfig",
               "ValueError", "TypeError", "<class", "invalid int", "invalid float")


def _parsers():
    parser = build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return [("edagait", parser), *subs[0].choices.items()]


def test_every_option_has_help_and_one_honest_default(capsys):
    """Every option of every command has a help text; --help shows no
    '(default: None)', '(default: False)', '(default: [])' or '1000000000.0', and no option
    states its default twice."""
    for name, parser in _parsers():
        formatter = parser._get_formatter()
        for action in parser._actions:
            assert action.help or not action.option_strings, (name, action.dest)
            text = formatter._get_help_string(action)
            assert text.count("(default") <= 1, (name, text)
        capsys.readouterr()
        assert main([] if name == "edagait" else [name, "--help"]) in (0, 2)
        out = capsys.readouterr().out if name != "edagait" else parser.format_help()
        for bad in ("(default: None)", "(default: False)", "(default: [])", "1000000000.0",
                    "1e+09"):
            assert bad not in out, (name, bad)
    assert "(default: 3)" in _help_of("benchmark") and "(default: no limit)" in _help_of(
        "benchmark")


def test_benchmark_prints_words_not_dicts_or_nan(tmp_path, capsys):
    """A tiny native benchmark (P = 8, one timed call): its physics check is a sentence, not a
    Python dict, and no row says "peak nan MB" where the device reports no memory (a CPU, the
    native backend); a device that reports it gets its peak at the end of the row."""
    from edagait_jax import benchmark

    capsys.readouterr()
    assert main(["benchmark", "--populations", "8", "--backends", "mujoco", "--reps", "1",
                 "--out", str(tmp_path / "bench")]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    (check,) = [ln for ln in lines if ln.startswith("physics")]
    assert check.startswith("physics check, mujoco Newton 2/4: the nominal gait walks 10 of 10 "
                            "steps (") and "feasible" in check, check
    rows = [ln for ln in lines if "evals/s" in ln]
    assert len(rows) == 2, out  # mujoco and raw
    for bad in ("{", "}", "nan", "'"):
        assert bad not in out, (bad, out)
    row = dict(benchmark._row("mjx", "Newton2/4", 8, 400, 0.5, 1.0, 0.1, 2.0, peak=12.0),
               solver="Newton2/4")
    assert benchmark.format_row(row).endswith("peak       12 MB")


def _options(parser) -> dict[str, argparse.Action]:
    return {flag: a for a in parser._actions for flag in a.option_strings}


def test_sweep_declares_each_search_option_once():
    """The options sweep shares with optimize (--generations, --sigma0, --beta-f, --backend,
    --check, --no-check, --set) come from optimize's one declaration: the same dest, type,
    choices, default and help, so the two commands take and describe them alike (evaluate's
    --check too, and its --precision but for what the help says applies without it); and
    sweep turns them into its config as optimize does."""
    from edagait_jax.cli import SWEEP_SEARCH, config_from_args

    parsers = dict(_parsers())
    optimize, sweep, evaluate = (_options(parsers[c]) for c in ("optimize", "sweep", "evaluate"))
    shared = {f for f, a in sweep.items() if a.dest in SWEEP_SEARCH}
    assert shared == {"--generations", "--sigma0", "--beta-f", "--backend", "--check",
                      "--no-check", "--set"}, shared
    fields = ("dest", "type", "choices", "default", "const", "help", "metavar")
    for others, flags in ((sweep, shared), (evaluate, {"--check", "--no-check"})):
        for flag in flags:
            a, b = optimize[flag], others[flag]
            assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields], flag
    a, b = optimize["--precision"], evaluate["--precision"]
    assert [getattr(a, f) for f in fields[:5]] == [getattr(b, f) for f in fields[:5]]
    assert a.help.split("): ", 1)[1] == b.help.split("): ", 1)[1]
    args = build_parser().parse_args(["sweep", "--generations", "3", "--sigma0", "0.03",
                                      "--beta-f", "0.7", "--backend", "mujoco", "--no-check",
                                      "--set", "gait.num_steps=2"])
    cfg = config_from_args(args)
    assert (cfg.eda.generations, cfg.eda.sigma0, cfg.objective.beta_f, cfg.eda.backend,
            cfg.check.robots, cfg.gait.num_steps) == (3, 0.03, 0.7, "mujoco", 0, 2)


def _help_of(command: str) -> str:
    return dict(_parsers())[command].format_help()


def test_bare_edagait_prints_a_short_usage(capsys):
    """`edagait` alone: a usage line and the commands on stderr, exit status 2, no traceback."""
    capsys.readouterr()
    assert main([]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert lines[0].startswith("usage: edagait") and len(lines) <= 3, cap.err
    assert "optimize" in cap.err and "benchmark" in cap.err and "Traceback" not in cap.err
    assert cap.out == ""


def _error(argv: list[str], capsys) -> str:
    capsys.readouterr()
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("edagait: error: "), err
    for name in CLASS_NAMES:
        assert name not in err, (argv, err)
    return lines[0]


def test_unknown_set_key_suggests_the_closest_keys(tmp_path, capsys):
    """An unknown --set key: a short line with "did you mean" and at most the three closest
    keys (difflib), not the list of every key."""
    line = _error(["optimize", "--set", "spec.mass_total=4.6", "--out", str(tmp_path / "x")],
                  capsys)
    assert "did you mean" in line and "spec.total_mass" in line
    suggested = line.split("did you mean")[1]
    assert 1 <= suggested.count(".") <= 3 + 1  # three dotted keys and the closing '?'
    assert "eda.population" not in line and len(line) < 160, line
    line = _error(["optimize", "--set", "zzz.qqq=1", "--out", str(tmp_path / "x")], capsys)
    assert "spec, gait, objective, robust, confirm, check, eda" in line and len(line) < 180, line


@pytest.mark.parametrize("key, suggested", [
    ("eda.populaton", ["eda.population"]),
    ("objective.beta", ["objective.beta_f", "objective.beta_g"]),
    ("eda.generation", ["eda.generations"]),  # not spec.iterations of another section
    ("eda.seeds", ["eda.seed"]),
    ("spec.mass_total", ["spec.total_mass"]),
    ("spec.hip", ["spec.hip_width", "spec.hip_range"]),
    ("objetive.beta_f", ["objective.beta_f"]),  # a misspelt section
    ("beta_f", ["objective.beta_f"]),  # no section
    ("spec.num_steps", ["gait.num_steps"]),  # another section's field
])
def test_did_you_mean_puts_the_closest_keys_first(key, suggested):
    """The suggestions for an unknown key are the closest ones, closest first, without the
    keys that only look a little alike behind them."""
    from edagait_jax.config import ConfigError, RunConfig

    with pytest.raises(ConfigError) as e:
        RunConfig().with_overrides({key: "1"})
    assert str(e.value) == (f"unknown config key {key!r}; did you mean "
                            f"{', '.join(suggested)}?"), str(e.value)


@pytest.mark.parametrize("argv, option, key", [
    (["optimize", "--population", "1"], "--population", "eda.population"),
    (["optimize", "--selected", "50"], "--selected", "eda.selected"),
    (["optimize", "--learning-rate", "0"], "--learning-rate", "eda.learning_rate"),
    (["optimize", "--beta-f", "1.5"], "--beta-f", "objective.beta_f"),
    (["optimize", "--population", "x"], "--population", "eda.population"),
    (["sweep", "--sigma0", "-1"], "--sigma0", "eda.sigma0"),
    (["sweep", "--seeds", "a,b"], "--seeds", "eda.seed"),
])
def test_option_errors_name_the_option_typed(argv, option, key, tmp_path, capsys):
    """A bad value of a named option: the error names that option, not its config key, and no
    Python class."""
    line = _error([*argv, "--out", str(tmp_path / "x")], capsys)
    assert option in line and key not in line, line
    if "--seeds" in argv:
        assert "list of integers" in line, line  # not "of int"


@pytest.mark.parametrize("item, key", [
    ("objective.beta_f=1.5", "objective.beta_f"),
    ("spec.total_mass=-3", "spec.total_mass"),
    ("spec.iterations=0", "spec.iterations"),
    ("gait.clearance=0.2", "gait.clearance"),
])
def test_set_errors_name_the_key_typed(item, key, tmp_path, capsys):
    """A bad --set value: the error names the dotted key typed, never the class behind it."""
    line = _error(["optimize", "--set", item, "--out", str(tmp_path / "x")], capsys)
    assert key in line, line


def _set_nan(doc: dict) -> None:
    doc["targets"][3][2] = float("nan")


@pytest.mark.parametrize("spoil, needle", [
    (_set_nan, "targets must be finite numbers (1 of its"),
    (lambda d: d["targets"][0].pop(), "targets must be a list of rows of 6 numbers"),
    (lambda d: d.update(targets=[["a"] * 6]), "targets must be a list of rows of 6 numbers"),
    (lambda d: d.update(targets=[]), "targets must be a list of rows of 6 numbers"),
    (lambda d: d["targets"].pop(), "num_targets says"),
    (lambda d: d["initial_qvel"].__setitem__(4, float("inf")), "initial_qvel must be finite"),
    (lambda d: d.update(initial_qpos=d["initial_qpos"][:8]), "initial_qpos must be a list of 9"),
])
def test_gait_file_with_unplayable_targets_is_refused(recorded_run, tmp_path, capsys, spoil,
                                                      needle):
    """What the file's ``playback`` tells a plain-MuJoCo player to play is checked on load: a
    NaN or infinite target or initial state, a row of the wrong width, no rows, or a row count
    that disagrees with num_targets is one line naming the field, exit 2 (the commands simulate
    the key poses, so such a file would otherwise pass unnoticed)."""
    doc = json.loads((recorded_run[0] / "best_gait.json").read_text())
    spoil(doc)
    path = tmp_path / "spoiled.json"
    path.write_text(json.dumps(doc))  # NaN and Infinity as Python's json writes them
    line = _error(["evaluate", str(path), "--no-check"], capsys)
    assert needle in line and str(path) in line, line


def test_gait_file_without_targets_still_loads(recorded_run, tmp_path, capsys):
    """A hand-written gait file may leave out the targets and the initial state (the commands
    simulate its key poses)."""
    doc = json.loads((recorded_run[0] / "best_gait.json").read_text())
    for name in ("targets", "initial_qpos", "initial_qvel", "num_targets"):
        doc.pop(name)
    path = tmp_path / "key_poses_only.json"
    path.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["evaluate", str(path), "--no-check", "--json"]) == 0
