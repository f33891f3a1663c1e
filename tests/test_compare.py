"""Tests of ``edagait compare`` (edagait_jax.runs.compare) and of the sweep's run directories.

Tiny real runs on the native MuJoCo backend (3 generations of 8 gaits), made once per module:
two seeds of one config, one run at another alpha, and a sweep of the same two seeds.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from edagait_jax.cli import main
from edagait_jax.runs import compare as C

TINY = ["--population", "8", "--selected", "4", "--checkpoint-every", "3", "--backend",
        "mujoco", "--no-progress", "--no-figures", "--generations", "3"]
SWEEP = ["sweep", "--populations", "8", "--learning-rates", "0.01", "--generations", "3",
         "--backend", "mujoco", "--no-progress"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _best_cost(run: Path) -> float:
    return json.loads((run / "best_gait.json").read_text())["metrics"]["cost"]


def _best_so_far(run: Path) -> list[float]:
    with (run / "metrics.csv").open(newline="") as f:
        return [float(r["best_so_far"]) for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Three optimize runs: seeds 0 and 1 at alpha 0.01, seed 0 at alpha 0.1."""
    root = tmp_path_factory.mktemp("compare")
    out = {"s0": root / "s0", "s1": root / "s1", "a01": root / "a01"}
    assert main(["optimize", *TINY, "--seed", "0", "--out", str(out["s0"])]) == 0
    assert main(["optimize", *TINY, "--seed", "1", "--out", str(out["s1"])]) == 0
    assert main(["optimize", *TINY, "--seed", "0", "--learning-rate", "0.1",
                 "--out", str(out["a01"])]) == 0
    return out


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A sweep of seeds 0 and 1 (vmapped together), the configs of runs s0 and s1."""
    out = tmp_path_factory.mktemp("sweep") / "sw"
    assert main([*SWEEP, "--seeds", "0,1", "--out", str(out)]) == 0
    return out


def _json(capsys, *argv: str) -> dict:
    capsys.readouterr()
    assert main(["compare", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


# ----------------------------------------------------------------------------------------------
# compare


def test_compare_writes_a_figure_and_a_table(runs, tmp_path, capsys):
    png = tmp_path / "cmp.png"
    capsys.readouterr()
    assert main(["compare", str(runs["s0"]), str(runs["s1"]), str(runs["a01"]),
                 "--out", str(png)]) == 0
    out = capsys.readouterr().out
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000
    lines = out.splitlines()
    header = lines[0].split()
    assert header[:2] == ["run", "strategy"] and "best_cost" in header
    rows = [ln.split() for ln in lines[1:4]]
    assert [r[0] for r in rows] == ["s0", "s1", "a01"]
    assert lines[4].startswith("walks_on: share of the robustness check") and lines[5] == ""
    col = header.index("best_cost")
    for r in rows:  # the real best cost of each run, as its gait file has it
        assert r[col] == f"{_best_cost(runs[r[0]]):.4f}"
    assert rows[2][header.index("alpha")] == "0.1"
    assert "groups of seeds" in out and "(seeds 0,1)" in out and str(png) in out


def test_compare_json_has_every_run(runs, tmp_path, capsys):
    doc = _json(capsys, str(runs["s0"]), str(runs["s1"]), str(runs["a01"]), "--out",
                str(tmp_path / "c.png"))
    assert [r["run"] for r in doc["runs"]] == ["s0", "s1", "a01"]
    for r in doc["runs"]:
        run = runs[r["run"]]
        assert r["best_cost"] == _best_cost(run)
        assert r["best_cost"] == pytest.approx(_best_so_far(run)[-1], rel=1e-6)
        assert (r["generations"], r["evaluations"], r["P"], r["Q"]) == (3, 24, 8, 4)
        assert r["replay_of"] == 100 and 0 <= r["replay_steps"] <= 100
        assert r["wall_s"] > 0 and r["wall_shared_by"] == 1
        assert r["zmp_dev_m2"] > 0 and r["torque_Nm"] > 0
        # The robustness check of the run's gait, as its best_gait.json stores it.
        check = json.loads((run / "best_gait.json").read_text())["robustness"]
        assert r["walks_on"] == check["share"] and r["walks_on_of"] == check["robots"]
    assert doc["figure"] == str(tmp_path / "c.png") and doc["warnings"] == []


def test_seeds_form_a_group_with_median_and_iqr(runs, tmp_path, capsys):
    doc = _json(capsys, str(runs["s0"]), str(runs["s1"]), str(runs["a01"]), "--out",
                str(tmp_path / "g.png"))
    groups = {g["seeds"]: g for g in doc["groups"]}
    assert sorted(groups) == [1, 2]
    pair = [_best_cost(runs["s0"]), _best_cost(runs["s1"])]
    g = groups[2]
    assert g["runs"] == ["s0", "s1"]
    assert g["best_cost_median"] == pytest.approx(float(np.median(pair)))
    assert g["best_cost_iqr"] == pytest.approx(abs(pair[1] - pair[0]) / 2)  # 2 values: q75-q25
    assert "learning_rate=0.01" in g["group"] and "learning_rate=0.1" in groups[1]["group"]
    alone = _json(capsys, str(runs["s0"]), str(runs["s1"]), "--no-groups", "--out",
                  str(tmp_path / "n.png"))
    assert [g["seeds"] for g in alone["groups"]] == [1, 1]


def _copy_run(src: Path, dest: Path, **eda) -> Path:
    """A copy of a run directory whose config.json's eda section is changed by ``eda``."""
    shutil.copytree(src, dest)
    doc = json.loads((dest / "config.json").read_text())
    doc["config"]["eda"].update(eda)
    (dest / "config.json").write_text(json.dumps(doc))
    return dest


def test_legend_names_runs_by_folder(runs, tmp_path):
    """Each run alone is named in the legend by its folder: two native runs, one asked for
    backend auto, are not told apart as "backend=auto" and "backend=mujoco" (auto ran as
    mujoco); a setting in which the runs differ follows the name where the name does not show
    it; two folders of one name are named by their paths."""
    auto = _copy_run(runs["s1"], tmp_path / "native_auto", backend="auto")
    labels = [g.label for g in C.compare([runs["s0"], auto], by_seed=False).groups]
    assert labels == ["s0", "native_auto"], labels
    labels = [g.label for g in C.compare([runs["s0"], runs["a01"]], by_seed=False).groups]
    assert labels == ["s0 (learning_rate=0.01)", "a01 (learning_rate=0.1)"], labels
    shown = _copy_run(runs["a01"], tmp_path / "alpha0.1")
    labels = [g.label for g in C.compare([runs["s0"], shown], by_seed=False).groups]
    assert labels == ["s0 (learning_rate=0.01)", "alpha0.1"], labels
    twins = [_copy_run(runs["s0"], tmp_path / d / "run") for d in ("a", "b")]
    labels = [g.label for g in C.compare(twins, by_seed=False).groups]
    assert labels == [str(t) for t in twins], labels


def test_group_curve_median_and_quartiles(runs):
    """Hand-made curves: the median and quartiles per generation, and the seconds grid."""
    base = C.load_run(runs["s0"])

    def fake(best, elapsed):
        m = dict(base.metrics, best_so_far=np.asarray(best, float),
                 elapsed_s=np.asarray(elapsed, float))
        return C.Run(path=base.path, cfg=base.cfg, doc=base.doc, metrics=m, best={},
                     wall_s=1.0, wall_shared_by=1)

    group = C.Group("g", (fake([3, 2, 1], [1, 2, 3]), fake([5, 4, 3], [1, 2, 3]),
                          fake([1, 1, 1], [2, 4, 6])))
    x, med, q25, q75 = C.group_curve(group, "generations")
    np.testing.assert_array_equal(x, [1, 2, 3])
    np.testing.assert_allclose(med, [3, 2, 1])
    np.testing.assert_allclose(q25, [2, 1.5, 1])
    np.testing.assert_allclose(q75, [4, 3, 2])
    t, med, _, _ = C.group_curve(group, "seconds")
    assert t[0] == 2 and t[-1] == 6  # all runs started; until the last one ends
    np.testing.assert_allclose(med[-1], 1.0)  # finished runs keep their final best: 1, 3, 1


def _error(capsys, argv) -> str:
    capsys.readouterr()
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (argv, err)
    assert len(lines) == 1 and lines[0].startswith("edagait: error: "), (argv, err)
    return lines[0]


def test_bad_paths_exit_2_with_one_line(runs, tmp_path, capsys):
    s0 = str(runs["s0"])
    png = tmp_path / "never.png"
    empty = tmp_path / "empty_run"
    shutil.copytree(runs["s0"], empty)
    header = (empty / "metrics.csv").read_text().splitlines()[0]
    (empty / "metrics.csv").write_text(header + "\n")
    blank = tmp_path / "blank_run"
    shutil.copytree(runs["s0"], blank)
    (blank / "metrics.csv").write_text("")
    (tmp_path / "not_a_run").mkdir()
    cases = {
        "no such directory": [s0, str(tmp_path / "missing")],
        "not a run directory": [s0, str(runs["s0"] / "metrics.csv")],
        "no config.json": [s0, str(tmp_path / "not_a_run")],
        "is empty": [s0, str(empty)],
        "metrics.csv is empty": [str(blank)],
        "given twice": [s0, s0],
        "PNG": [s0, "--out", str(tmp_path / "c.jpg")],
        "does not exist": [s0, "--out", str(tmp_path / "nowhere" / "c.png")],
    }
    for needle, args in cases.items():
        out = args if "--out" in args else [*args, "--out", str(png)]
        assert needle in _error(capsys, ["compare", *out]), needle
    assert _error(capsys, ["compare"]).startswith("edagait: error: ")
    assert not png.exists()


def test_runs_of_different_problems_need_force(runs, tmp_path, capsys):
    heavy = tmp_path / "heavy"
    shutil.copytree(runs["s1"], heavy)
    doc = json.loads((heavy / "config.json").read_text())
    doc["config"]["spec"]["total_mass"] = 4.6
    (heavy / "config.json").write_text(json.dumps(doc))
    png = tmp_path / "p.png"
    line = _error(capsys, ["compare", str(runs["s0"]), str(heavy), "--out", str(png)])
    assert "spec.total_mass" in line and "--force" in line and not png.exists()
    capsys.readouterr()
    assert main(["compare", str(runs["s0"]), str(heavy), "--out", str(png), "--force"]) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("edagait: warning: ") and "\n" not in err and png.is_file()


@pytest.mark.parametrize("axis", ["generations", "seconds"])
def test_x_axes(runs, tmp_path, capsys, axis):
    png = tmp_path / f"{axis}.png"
    doc = _json(capsys, str(runs["s0"]), str(runs["s1"]), "--x", axis, "--out", str(png))
    assert doc["x"] == axis and png.read_bytes()[:8] == PNG_MAGIC


# ----------------------------------------------------------------------------------------------
# sweep: run directories compare reads, refusals, --overwrite


def test_sweep_runs_can_be_compared(sweep, runs, capsys):
    with (sweep / "sweep.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["run_dir"] for r in table] == [str(sweep / "runs" / f"P8_alpha0.01_seed{s}")
                                            for s in (0, 1)]
    assert {r["runs_in_program"] for r in table} == {"2"}
    assert len({r["program_wall_s"] for r in table}) == 1  # one program: one shared time
    doc = _json(capsys, str(sweep), "--out", str(sweep / "c.png"))
    assert len(doc["runs"]) == 2 and [g["seeds"] for g in doc["groups"]] == [2]
    for r, row in zip(doc["runs"], table, strict=True):
        assert r["best_cost"] == pytest.approx(float(row["best_cost"]), rel=1e-9)
        assert r["wall_shared_by"] == 2 and r["generations"] == 3
    # Each run's curve is that run's: the same seed run alone by optimize gives it.
    for seed in (0, 1):
        np.testing.assert_allclose(_best_so_far(sweep / "runs" / f"P8_alpha0.01_seed{seed}"),
                                   _best_so_far(runs[f"s{seed}"]), rtol=1e-5)
    globbed = sorted(str(p) for p in (sweep / "runs").iterdir())
    mixed = _json(capsys, *globbed, str(runs["s0"]), "--out", str(sweep / "d.png"))
    assert [r["wall_shared_by"] for r in mixed["runs"]] == [2, 2, 1]
    capsys.readouterr()
    assert main(["compare", str(sweep), "--out", str(sweep / "e.png")]) == 0
    assert "shared by them" in capsys.readouterr().out  # the starred wall time is explained


def test_sweep_refuses_an_empty_grid(tmp_path, capsys):
    out = tmp_path / "sw"
    for option in ("--seeds", "--learning-rates", "--populations"):
        line = _error(capsys, [*SWEEP, "--seeds", "0", option, "", "--out", str(out)])
        assert option in line and "empty" in line
    assert not out.exists()


@pytest.mark.parametrize("strategy", ["cma_es", "ga"])
def test_sweep_refuses_learning_rates_of_a_strategy_without_one(strategy, tmp_path, capsys):
    out = tmp_path / "sw"
    line = _error(capsys, [*SWEEP, "--seeds", "0", "--learning-rates", "0.01,0.1", "--set",
                           f"eda.strategy={strategy}", "--out", str(out)])
    assert f"--learning-rates 0.01,0.1: strategy {strategy} takes no learning rate" in line
    assert not out.exists()


def test_sweep_without_learning_rates_sweeps_one_for_a_strategy_without_one(monkeypatch,
                                                                             tmp_path):
    """No --learning-rates: 0.01 and 0.05 for PBILc, the preset's one rate for CMA-ES (the
    robust preset's strategy), whose runs at two rates would repeat each other."""
    from edagait_jax.runs import sweeps

    seen = []
    monkeypatch.setattr(sweeps, "run_sweep", lambda base, p, rates, *a, **k: seen.append(rates)
                        or [])
    for preset_name in ("paper", "robust"):
        assert main(["sweep", "--preset", preset_name, "--seeds", "0",
                     "--out", str(tmp_path / preset_name)]) == 0
    assert seen == [[0.01, 0.05], [0.01]]


def test_sweep_refuses_a_run_dir_as_out(runs, capsys):
    before = sorted(p.name for p in runs["a01"].iterdir())
    stamp = (runs["a01"] / "config.json").stat().st_mtime_ns
    for extra in ([], ["--overwrite"]):
        line = _error(capsys, [*SWEEP, "--seeds", "0", "--out", str(runs["a01"]), *extra])
        assert "optimize run" in line
    assert sorted(p.name for p in runs["a01"].iterdir()) == before
    assert (runs["a01"] / "config.json").stat().st_mtime_ns == stamp


def test_sweep_overwrite(sweep, tmp_path, capsys):
    out = tmp_path / "sw"
    shutil.copytree(sweep, out)
    (out / "notes.txt").write_text("mine")
    line = _error(capsys, [*SWEEP, "--seeds", "2", "--generations", "1", "--out", str(out)])
    assert "--overwrite" in line
    assert main([*SWEEP, "--seeds", "2", "--generations", "1", "--out", str(out),
                 "--overwrite"]) == 0
    quiet = capsys.readouterr()  # --no-progress: nothing on stderr, no per-run lines
    assert quiet.err == "" and "[1/1]" not in quiet.out and "best_cost" in quiet.out
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["P8_alpha0.01_seed2"]
    with (out / "sweep.csv").open(newline="") as f:
        assert [r["seed"] for r in csv.DictReader(f)] == ["2"]
    assert json.loads((out / "sweep.json").read_text())["status"] == "done"
    assert (out / "notes.txt").read_text() == "mine"  # only the sweep's own files are replaced
    assert not math.isnan(_best_so_far(out / "runs" / "P8_alpha0.01_seed2")[-1])


def test_help(capsys):
    assert main(["compare", "--help"]) == 0
    out = capsys.readouterr().out
    assert "usage: edagait compare" in out and "example" in out and "--force" in out
