"""Tests of the ``edagait`` command line (edagait_jax.cli), run directories and gait files.

Tiny real runs on the native MuJoCo backend (a few generations of 8-16 gaits); the compiled
functions are shared between runs of one process, so only the first run pays for compilation.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from plain_replay import replay_qpos

from edagait_jax.cli import main
from edagait_jax.config import PRESETS, ConfigError, EDAConfig, RunConfig

TINY = ["--population", "8", "--selected", "4", "--checkpoint-every", "1", "--backend",
        "mujoco", "--no-progress", "--sigma0", "0.02"]
RUN_FILES = ("config.json", "metrics.csv", "distribution.csv", "model.xml", "best_gait.json")
FIGURES = ("fig4_q1_distribution.png", "fig5_torque.png", "fig6_zmp.png", "sticks.png",
           "convergence.png")


def _metrics(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _optimize(out: Path, generations: int, *extra: str) -> int:
    return main(["optimize", *TINY, "--generations", str(generations), "--out", str(out),
                 *extra])


@pytest.fixture(scope="module")
def run3(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "run3"
    assert _optimize(out, 3, "--degrees") == 0
    return out


# ----------------------------------------------------------------------------------------------
# Config.


def test_config_roundtrip_and_overrides():
    cfg = RunConfig().with_overrides({"spec.total_mass": "4.6", "eda.population": "80",
                                      "spec.hip_range": "-1,1", "objective.beta_f": "0.3"})
    assert cfg.spec.total_mass == 4.6 and cfg.eda.population == 80
    assert cfg.spec.hip_range == (-1.0, 1.0)
    assert cfg.objective.beta_g == pytest.approx(0.7)
    assert RunConfig.from_dict(json.loads(cfg.to_json())) == cfg
    paper = PRESETS["paper"].eda
    assert (paper.population, paper.selected, paper.learning_rate, paper.generations) == (
        40, 20, 0.01, 200)
    # the studies' pick (docs/results.md sections 4-5): CMA-ES, 4,000 evaluations, native
    best = PRESETS["best"]
    assert (best.eda.strategy, best.eda.population, best.eda.generations, best.eda.backend) == (
        "cma_es", 40, 100, "mujoco")
    same_problem = PRESETS["paper"]  # the same robot, gait and objective as the paper preset
    assert (best.spec, best.gait, best.objective) == (
        same_problem.spec, same_problem.gait, same_problem.objective)


@pytest.mark.parametrize("overrides, needle", [
    ({"eda.nope": "1"}, "eda.nope"),
    ({"eda.selected": "41"}, "eda.selected"),
    ({"eda.selected": "1"}, "eda.selected"),
    ({"eda.learning_rate": "0"}, "eda.learning_rate"),
    ({"eda.learning_rate": "1.5"}, "eda.learning_rate"),
    ({"eda.sigma0": "-0.1"}, "eda.sigma0"),
    ({"eda.generations": "0"}, "eda.generations"),
    ({"eda.population": "1"}, "eda.population"),
    ({"eda.population": "many"}, "eda.population"),
    ({"spec.total_mass": "-3"}, "total_mass"),
    ({"gait.samples_per_step": "7"}, "samples_per_step"),
    ({"gait.hip_height": "0.3"}, "gait.hip_height"),  # nominal key poses out of reach
    ({"spec.knee_range": "0.0,0.5"}, "joint range"),  # nominal key poses outside GC2
])
def test_config_rejects(overrides, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        RunConfig().with_overrides(overrides)


def test_settings_the_strategy_ignores():
    """A setting away from its default that the strategy has no parameter for is named; a
    default one (every config carries selected, learning_rate, min_std) is not, nor is the
    selected that follows --population (P/2)."""
    e = EDAConfig(strategy="cma_es", learning_rate=0.3)
    assert e.ignored_settings() == {"learning_rate": 0.3}
    with pytest.raises(ConfigError, match=r"^cma_es ignores eda\.learning_rate = 0\.3 \(it has "
                                          r"no such parameter\); drop eda\.learning_rate$"):
        e.strategy_kwargs()
    assert EDAConfig(strategy="ga", selected=10, min_std=0.1).ignored_settings() == {
        "selected": 10, "min_std": 0.1}
    for fine in (dict(population=80), dict(population=80, selected=40),
                 dict(population=16, selected=8), dict(population=3, selected=2)):
        assert EDAConfig(strategy="cma_es", **fine).ignored_settings() == {}, fine
    assert EDAConfig(strategy="cma_es").strategy_kwargs() == {}
    assert EDAConfig(learning_rate=0.3, min_std=0.1).strategy_kwargs() == {
        "num_selected": 20, "learning_rate": 0.3, "min_std": 0.1}
    assert EDAConfig(strategy="pbilc", learning_rate=0.3).ignored_settings() == {}


def test_cma_es_with_a_learning_rate_is_one_line_and_exit_2(tmp_path: Path, capsys):
    out = tmp_path / "never"
    rc = main(["optimize", "--strategy", "cma_es", "--learning-rate", "0.3", "--generations",
               "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err == ("edagait: error: cma_es ignores --learning-rate 0.3 (it has no "
                               "such parameter); drop --learning-rate\n"), err
    assert not out.exists()


def test_every_preset_builds_its_strategy():
    """The presets (best and robust are CMA-ES) and their --population variants pass the
    ignored-settings rule and build their strategy."""
    from types import SimpleNamespace

    from edagait_jax import runs
    from edagait_jax.biped.gait import decision_bounds
    from edagait_jax.cli import build_parser, config_from_args

    for name in PRESETS:
        for extra in ([], ["--population", "80"], ["--population", "24", "--selected", "12"]):
            args = build_parser().parse_args(["optimize", "--preset", name, *extra])
            cfg = config_from_args(args)
            lower, upper = decision_bounds(cfg.spec)  # the problem's (the strategy cache's key)
            strategy = runs.strategy_from_config(cfg, SimpleNamespace(lower=lower, upper=upper))
            assert (strategy.name, strategy.population_size) == (cfg.eda.strategy,
                                                                 cfg.eda.population)


def test_unknown_key_names_the_closest_keys():
    """An unknown key's error suggests the closest valid keys, not all of them."""
    with pytest.raises(ConfigError) as e:
        RunConfig().with_overrides({"spec.mass_total": "1"})
    assert "did you mean" in str(e.value) and "spec.total_mass" in str(e.value)
    assert "eda.population" not in str(e.value)
    with pytest.raises(ConfigError):
        EDAConfig(population=10, selected=11)


# ----------------------------------------------------------------------------------------------
# optimize: the run directory.


def test_run_dir_files(run3: Path):
    for name in RUN_FILES + ("best_gait_degrees.json",):
        assert (run3 / name).is_file(), name
    for name in FIGURES:
        p = run3 / "figures" / name
        assert p.is_file() and p.stat().st_size > 5000, name
    assert sorted(int(p.name) for p in (run3 / "checkpoints").iterdir() if p.name.isdigit())
    cfg_doc = json.loads((run3 / "config.json").read_text())
    assert cfg_doc["backend"] == "mujoco" and cfg_doc["edagait_version"]
    assert cfg_doc["device"] and len(cfg_doc["reference"]) == 2
    cfg = RunConfig.from_dict(cfg_doc["config"])
    assert cfg.eda.population == 8 and cfg.eda.generations == 3
    rows = _metrics(run3)
    assert [int(r["generation"]) for r in rows] == [1, 2, 3]
    for col in ("evaluations", "best_cost", "best_so_far", "mean_cost", "mean_sigma",
                "best_zmp_dev", "best_torque", "elapsed_s"):
        assert np.isfinite(float(rows[-1][col])), col
    with (run3 / "distribution.csv").open(newline="") as f:
        dist = list(csv.DictReader(f))
    assert [int(float(r["generation"])) for r in dist] == [0, 1, 2, 3]
    mujoco.MjModel.from_xml_path(str(run3 / "model.xml"))


def test_best_gait_schema(run3: Path):
    g = json.loads((run3 / "best_gait.json").read_text())
    assert g["joint_names"] == ["hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"]
    assert g["cycle_time"] == pytest.approx(2 * g["step_time"])
    targets = np.asarray(g["targets"])
    assert targets.shape == (round(g["cycle_time"] / g["dt"]), 6)
    assert len(g["key_poses"]["values"]) == 18
    assert np.asarray(g["key_poses"]["nested"]).shape == (3, 2, 3)
    assert len(g["initial_qpos"]) == 9 and len(g["initial_qvel"]) == 9
    for k in ("cost", "zmp_dev", "torque", "steps_walked", "distance"):
        assert k in g["metrics"] and k in g["nominal_metrics"]
    assert g["nominal_metrics"]["cost"] == pytest.approx(1.0, abs=1e-4)
    assert np.allclose(np.degrees(targets), np.asarray(g["targets_deg"]))
    deg = json.loads((run3 / "best_gait_degrees.json").read_text())
    assert np.allclose(np.asarray(deg["targets"]), np.degrees(targets))


def test_resume_matches_straight_run(run3: Path, tmp_path: Path):
    """A resumed run ends where a straight run of the same length ends; its check's size
    (resume --check 3, the straight run's 4) is the gait's, after the search, and moves no
    result of it."""
    resumed = tmp_path / "resumed"
    shutil.copytree(run3, resumed)
    assert main(["resume", str(resumed), "--generations", "5", "--no-progress",
                 "--no-figures", "--check", "3"]) == 0
    straight = tmp_path / "straight"
    assert _optimize(straight, 5, "--no-figures") == 0
    a, b = _metrics(resumed), _metrics(straight)
    assert [int(r["generation"]) for r in a] == [1, 2, 3, 4, 5]
    assert [r["best_cost"] for r in a] == [r["best_cost"] for r in b]
    assert [r["mean_cost"] for r in a] == [r["mean_cost"] for r in b]
    with (resumed / "distribution.csv").open(newline="") as f:
        gens = [int(float(r["generation"])) for r in csv.DictReader(f)]
    assert gens == [0, 1, 2, 3, 4, 5]
    ga = json.loads((resumed / "best_gait.json").read_text())
    gb = json.loads((straight / "best_gait.json").read_text())
    assert ga["decision"] == gb["decision"]
    saved = json.loads((resumed / "config.json").read_text())["config"]
    assert saved["eda"]["generations"] == 5
    assert ga["robustness"]["robots"] == saved["check"]["robots"] == 3
    assert gb["robustness"]["robots"] == 4


def test_evaluate_and_render(run3: Path, tmp_path: Path, capsys):
    capsys.readouterr()
    assert main(["evaluate", str(run3 / "best_gait.json"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    saved = json.loads((run3 / "best_gait.json").read_text())["metrics"]
    assert out["metrics"]["cost"] == pytest.approx(saved["cost"], rel=1e-5)
    assert main(["evaluate", str(run3 / "best_gait.json")]) == 0
    assert "steps_walked" in capsys.readouterr().out
    png = tmp_path / "strip.png"
    assert main(["render", str(run3 / "best_gait.json"), "--out", str(png)]) == 0
    assert png.is_file() and png.stat().st_size > 5000


def test_sweep(tmp_path: Path, capsys, monkeypatch):
    """A sweep with a relative --out and eda.deterministic: run_dir in sweep.csv is a path
    from the working directory, the deterministic flag is set (before JAX computes; here, on
    the CPU, only recorded) and in each run's config.json, and stderr (not a terminal under
    pytest) has the progress line of the program's last generation."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # restored afterwards
    assert main(["sweep", "--seeds", "0", "--learning-rates", "0.01,0.1", "--populations", "8",
                 "--generations", "2", "--backend", "mujoco", "--out", "sweep",
                 "--set", "eda.deterministic=true"]) == 0
    with (tmp_path / "sweep" / "sweep.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and {r["learning_rate"] for r in rows} == {"0.01", "0.1"}
    captured = capsys.readouterr()
    assert "best_cost" in captured.out
    assert ("sweep P=8, 2 runs (program 1/1): generation 2/2, best so far: median "
            in captured.err), captured.err
    assert "--xla_gpu_deterministic_ops=true" in os.environ["XLA_FLAGS"]
    # Every run's gait is checked on the same fresh robots (4 in the suite): its share and
    # interval in the table and in its best_gait.json.
    for r in rows:
        assert r["run_dir"] == f"sweep/runs/P8_alpha{r['learning_rate']}_seed0"
        run_dir = Path(r["run_dir"])  # from the working directory
        gait = json.loads((run_dir / "best_gait.json").read_text())["robustness"]
        assert gait["robots"] == 4 and float(r["robust_share"]) == gait["share"]
        assert float(r["robust_lo"]) <= gait["share"] <= float(r["robust_hi"])
        doc = json.loads((run_dir / "config.json").read_text())
        assert doc["config"]["eda"]["deterministic"] is True
        assert doc["numerics"]["deterministic_ops"] is True


def test_sweep_refuses_deterministic_once_a_gpu_backend_is_up(monkeypatch, tmp_path, capsys):
    """eda.deterministic where a GPU backend already started without the flag (a sweep called
    from a program): one line, exit status 2, nothing written."""
    from edagait_jax import device

    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(device, "initialized_platforms", lambda: ["cpu", "cuda"])
    out = tmp_path / "sw"
    assert main(["sweep", "--set", "eda.deterministic=true", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "deterministic mode must be chosen before JAX initializes" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


class _Log(io.StringIO):
    """stderr redirected to a file: notes, with each line written, how many run directories
    the sweep had written then (a sweep writes them when its program has ended)."""

    def __init__(self, runs: Path):
        super().__init__()
        self.runs, self.dirs_then = runs, []

    def write(self, text):
        self.dirs_then.append(len(list(self.runs.iterdir())))
        return super().write(text)


def test_sweep_reports_while_its_program_runs(tmp_path: Path):
    """With lines at most every 0 s, a 3-generation program of 2 vmapped runs writes one plain
    line per generation (besides the heartbeat's while it compiles), each before any run
    directory exists (while the program runs): the
    generation, the median and the best of the runs' best-so-far costs (those of their
    metrics.csv), the evaluations/s of the program, an ETA but on the last."""
    from edagait_jax.config import preset
    from edagait_jax.runs import sweeps

    out = tmp_path / "sw"
    base = preset("paper").with_overrides({"eda.generations": 3, "eda.backend": "mujoco",
                                           "objective.check_robots": 0})
    log = _Log(out / "runs")
    rows = sweeps.run_sweep(base, [8], [0.01], [0, 1], out, progress_stream=log,
                            progress_interval_s=0.0)
    said = [(ln, d) for ln, d in zip(log.getvalue().splitlines(), log.dirs_then, strict=True)
            if "under way" not in ln and ln.startswith("sweep ")]  # not the heartbeat's
    lines = [ln for ln, _ in said]
    assert len(lines) == 3 and [d for _, d in said] == [0, 0, 0], (lines, log.dirs_then)
    curves = [[float(m["best_so_far"]) for m in _metrics(Path(r["run_dir"]))] for r in rows]
    for g, line in enumerate(lines, 1):
        best = np.array([c[g - 1] for c in curves])
        assert line.startswith(f"sweep P=8, 2 runs (program 1/1): generation {g}/3, best so "
                               f"far: median {np.median(best):.4g}, best {best.min():.4g} of "
                               f"2 runs, "), line
        assert " evals/s, " in line and line.endswith(" left") == (g < 3), line


def test_sweep_progress_bar_on_a_terminal():
    """On a terminal the program's progress is a tqdm bar (no plain lines) with the median and
    the best over the runs and the evaluations/s of all of them."""
    from edagait_jax.runs.sweeps import SweepProgress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    t, out = [0.0], Terminal()
    bar = SweepProgress(5, 3, 10, stream=out, desc="sweep P=10", clock=lambda: t[0],
                        heartbeat=False)
    for g in range(1, 6):
        t[0] = float(g)  # 1 generation/s of 3 runs x 10 gaits: 30 evaluations/s
        bar.update({"generation": g, "best_so_far": np.array([3.0, 1.0, 2.0]) / g})
    bar.close()
    text = out.getvalue()
    assert "\r" in text and "5/5" in text and bar.lines == 0
    assert "best=0.2, evals_s=30, median=0.4]" in text, text[-300:]  # tqdm sorts them


# ----------------------------------------------------------------------------------------------
# Bad input: one line on stderr, exit status 2, nothing written.


def _bad_cases(tmp: Path) -> list[list[str]]:
    out = str(tmp / "never")
    bad_json = tmp / "bad.json"
    bad_json.write_text("{not json")
    short = tmp / "short.json"
    short.write_text(json.dumps({"decision": [0.1, 0.2]}))
    nan = tmp / "nan.json"
    nan.write_text('{"decision": [' + ", ".join(["NaN"] * 18) + "]}")
    future = tmp / "future.json"
    future.write_text(json.dumps({"format": "edagait-gait/2", "decision": [0.0] * 18}))
    return [
        ["optimize", "--bogus", "--out", out],
        ["optimize", "--set", "eda.nope=1", "--out", out],
        ["optimize", "--set", "nokey", "--out", out],
        ["optimize", "--selected", "50", "--out", out],
        ["optimize", "--population", "1", "--out", out],
        ["optimize", "--learning-rate", "0", "--out", out],
        ["optimize", "--sigma0", "-1", "--out", out],
        ["optimize", "--beta-f", "1.5", "--out", out],
        ["optimize", "--generations", "0", "--out", out],
        ["optimize", "--generations", "ten", "--out", out],
        ["optimize", "--backend", "gpu", "--out", out],
        ["optimize", "--set", "spec.timestep=0.007", "--out", out],
        ["optimize", "--set", "spec.total_mass=heavy", "--out", out],
        ["optimize", "--strategy", "cma_es", "--learning-rate", "0.3", "--out", out],
        ["optimize", "--preset", "best", "--set", "eda.min_std=0.01", "--out", out],
        ["sweep", "--preset", "best", "--learning-rates", "0.3", "--seeds", "0", "--out", out],
        ["frobnicate"],
        ["evaluate", str(tmp / "missing.json")],
        ["evaluate", str(bad_json)],
        ["evaluate", str(short)],
        ["evaluate", str(nan)],
        ["evaluate", str(tmp)],
        ["evaluate", str(future)],
        ["evaluate"],
        ["evaluate", "--nominal", str(short)],
        ["evaluate", str(short), "--set", "spec.total_mass=4.6"],
        ["evaluate", "--nominal", "--set", "spec.nope=1"],
        ["benchmark", "--time-budget", "soon"],
        ["render", str(tmp / "missing.json"), "--out", str(tmp / "never.png")],
        ["resume", str(tmp / "no_run")],
    ]


def test_bad_inputs(tmp_path: Path, capsys):
    for argv in _bad_cases(tmp_path):
        before = sorted(p.name for p in tmp_path.iterdir())
        capsys.readouterr()
        rc = main(argv)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2, (argv, rc, err)
        assert len(lines) == 1 and lines[0].startswith("edagait: error: "), (argv, err)
        assert "Traceback" not in err
        assert sorted(p.name for p in tmp_path.iterdir()) == before, argv


def test_out_holding_a_run(run3: Path, capsys):
    stamp = (run3 / "config.json").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["optimize", *TINY, "--generations", "1", "--out", str(run3)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("edagait: error: ") and "--overwrite" in err and "\n" not in err
    assert (run3 / "config.json").stat().st_mtime_ns == stamp
    assert main(["resume", str(run3), "--generations", "2", "--no-progress"]) == 2
    capsys.readouterr()
    assert main(["resume", str(run3), "--check", "-1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("edagait: error: ") and "--check" in err and "\n" not in err
    assert (run3 / "config.json").stat().st_mtime_ns == stamp


@pytest.mark.parametrize("cmd", [[], ["optimize"], ["resume"], ["evaluate"], ["sweep"],
                                 ["render"], ["benchmark"]])
def test_help(cmd, capsys):
    assert main([*cmd, "--help"]) == 0
    out = capsys.readouterr().out
    assert "usage: edagait" in out and "example" in out


# ----------------------------------------------------------------------------------------------
# Acceptance: best_gait.json replays on model.xml with plain mujoco only.


def test_best_gait_replays_without_falling(tmp_path: Path):
    out = tmp_path / "walk"
    assert main(["optimize", "--population", "16", "--selected", "8", "--generations", "3",
                 "--sigma0", "0.01", "--backend", "mujoco", "--no-progress", "--no-figures",
                 "--out", str(out)]) == 0
    gait = json.loads((out / "best_gait.json").read_text())
    assert gait["metrics"]["cost"] < 1.0  # feasible and better than the nominal
    qpos = replay_qpos(out, 10)
    z0 = qpos[0, 1]
    assert np.all(qpos[:, 1] > 0.7 * z0), qpos[:, 1].min() / z0
    assert np.all(np.abs(qpos[:, 2]) < np.radians(45)), np.degrees(np.abs(qpos[:, 2]).max())
    assert qpos[-1, 0] - qpos[0, 0] > 0.25
