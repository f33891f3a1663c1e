"""Every study script of experiments/ runs end to end in its --quick mode.

The figures in docs/results.md come from these scripts at full size; here each runs in this
process (sharing the compiled problems of the other tests) at a tiny size, and what it wrote is
read back: the tables have a row per method / cell / P, the costs are those of real gaits (no
better than zero, and the emitted gaits walk the replay), and the figures exist.
"""

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
# experiments/ by kind: the studies behind docs/results.md, microbenchmarks, diagnostics, the
# repository's tools (gpu/ holds the GPU calls and the scripts only they use)
KINDS = ("studies", "bench", "diagnostics", "tools")
SCRIPTS = {p.stem: p for kind in KINDS for p in (EXPERIMENTS / kind).glob("*.py")}


def _main(name):
    spec = importlib.util.spec_from_file_location(f"_exp_{name}", SCRIPTS[name])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def test_the_scripts_import_the_package_and_name_what_they_make():
    """experiments/ holds no loose script, only its kinds and gpu/; no script puts a folder on
    sys.path (they import the installed package and edagait_jax.stats, their shared helpers);
    each study's, benchmark's and diagnostic's --help (its argparse epilog) names the docs
    figure or table it makes (the tools, fingerprint.py and draw_model.py, make none)."""
    assert not list(EXPERIMENTS.glob("*.py"))
    assert {p.name for p in EXPERIMENTS.iterdir() if p.is_dir()} >= {*KINDS, "gpu"}
    assert len(SCRIPTS) >= 25
    for name, path in sorted(SCRIPTS.items()):
        text = path.read_text()
        assert "sys.path" not in text, name
        if path.parent.name != "tools":
            assert "Makes " in text and "docs/" in text, name


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_baselines_functions_quick(tmp_path):
    assert _main("baselines_functions")(["--quick", "--out", str(tmp_path)]) == 0
    rows = _rows(tmp_path / "baselines_functions.csv")
    assert len(rows) == 8  # the sphere x 8 methods
    assert all(float(r["median_best"]) >= 0 for r in rows)  # all three have minimum 0
    assert (tmp_path / "baselines_functions.png").stat().st_size > 0


METHOD_LABELS = {"pbilc_paper": "PBILc, alpha 0.01 (paper)", "cma_es": "CMA-ES (evosax)",
                 "random": "random search"}


def test_baselines_gait_quick(tmp_path):
    main = _main("baselines_gait")
    assert main(["--quick", "--out", str(tmp_path), "--methods", "pbilc_paper,cma_es,random"]) == 0
    rows = _rows(tmp_path / "baselines_gait.csv")
    assert [r["slug"] for r in rows] == ["pbilc_paper", "cma_es", "random"]
    z = np.load(tmp_path / "curves" / "random.npz")
    assert z["history"].shape == (3, 2)  # [generations, seeds]
    assert np.all(np.diff(z["history"], axis=0) <= 0)  # best so far never worsens
    assert np.all(z["cost"] > 0)
    # Each run's gait is checked for robustness at every budget (here the last generation).
    assert z["check_share"].shape == (1, 2) and np.all((0 <= z["check_share"])
                                                        & (z["check_share"] <= 1))
    assert all(0 <= float(r["median_robustness"]) <= 1 for r in rows)
    # --resume loads the finished methods instead of running them again
    assert main(["--quick", "--out", str(tmp_path), "--methods", "pbilc_paper,random",
                 "--resume"]) == 0
    with pytest.raises(SystemExit):
        main(["--quick", "--out", str(tmp_path), "--methods", "nope"])
    # --batch: the methods in one program (one batch a generation) give the runs made method by
    # method: same samples, so the same best-so-far up to the float32 rounding of evaluating a
    # gait in another batch (measured: at most 1 ulp)
    b = tmp_path / "batch"
    assert main(["--quick", "--batch", "--out", str(b), "--methods", "pbilc_paper,cma_es,random",
                 "--check-num", "0"]) == 0
    for slug in ("pbilc_paper", "cma_es", "random"):
        one = np.load(tmp_path / "curves" / f"{slug}.npz")
        all_ = np.load(b / "curves" / f"{slug}.npz")
        np.testing.assert_allclose(all_["history"], one["history"], rtol=1e-6)
        assert bool(all_["batched"]) and not bool(one["batched"])
    assert all(r["batched"] == "True" for r in _rows(b / "baselines_gait.csv"))
    # study_agreement.py: a study against itself has the same final costs per method, so
    # Mann-Whitney finds no difference (p = 1 for equal samples) and the ranks are equal; against
    # the batched study it reads every common method
    agree = _main("study_agreement")
    assert agree([str(tmp_path), str(tmp_path), "--out", str(b / "self.md")]) == 0
    rows = [r.split("|") for r in (b / "self.md").read_text().splitlines()[2:5]]
    assert [float(r[4]) for r in rows] == [1.0, 1.0, 1.0]
    assert all(r[5].split("/")[0].strip() == r[5].split("/")[1].strip() for r in rows)
    assert agree([str(tmp_path), str(b), "--out", str(b / "agree.md")]) == 0
    rows = [r.split("|") for r in (b / "agree.md").read_text().splitlines()[2:5]]
    assert [r[1].strip() for r in rows] == [METHOD_LABELS[s] for s in ("pbilc_paper", "cma_es",
                                                                         "random")]
    assert all(0 < float(r[4]) <= 1 for r in rows)


def test_hparam_study_quick(tmp_path):
    assert _main("hparam_study")(["--quick", "--out", str(tmp_path)]) == 0
    runs = _rows(tmp_path / "hparam_study.csv")
    studies = [r["study"] for r in runs]
    assert studies.count("alpha_q") == 4 and studies.count("population") == 2
    cells = _rows(tmp_path / "hparam_cells.csv")
    assert {c["study"] for c in cells} == {"alpha_q", "sigma0", "population"}
    assert (tmp_path / "hparam_study.png").exists()


def test_population_sweep_quick(tmp_path):
    assert _main("population_sweep")(["--quick", "--out", str(tmp_path)]) == 0
    rows = _rows(tmp_path / "population_sweep.csv")
    assert [(r["design"], int(r["population"]), int(r["evaluations"])) for r in rows] == [
        ("fixed generations", 8, 16), ("fixed generations", 16, 32),
        ("fixed budget", 8, 32), ("fixed budget", 16, 32)]
    assert all(float(r["replay_walks"]) == 1.0 for r in rows)


def test_pareto_front_quick(tmp_path):
    assert _main("pareto_front")(["--quick", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "pareto_front.json").read_text())
    assert len(doc["gaits"]) == 4  # 2 betas x 2 seeds
    assert {g["beta_f"] for g in doc["gaits"]} == {0.0, 1.0}
    for name in ("least_torque", "knee", "least_zmp"):
        assert (tmp_path / f"sticks_{name}.png").exists()


def test_robust_preset_study_quick(tmp_path):
    """One `--preset robust` run and its robustness check, through the command line as the
    study runs them (subprocesses): a results row, the table and the front figure."""
    main = _main("robust_preset_study")
    assert main(["--quick", "--out", str(tmp_path), "--designs", "preset", "--seeds", "0"]) == 0
    (row,) = _rows(tmp_path / "results.csv")
    assert row["design"] == "preset" and 0 <= float(row["share"]) <= 1
    assert float(row["lo"]) <= float(row["share"]) <= float(row["hi"])
    assert "| preset | --preset robust | 1 |" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "front.png").stat().st_size > 5000


def test_robustness_study_quick(tmp_path):
    assert _main("robustness_study")(["--quick", "--out", str(tmp_path), "nominal"]) == 0
    doc = json.loads((tmp_path / "robustness.json").read_text())
    (row,) = doc["rows"]
    assert 0 <= row["ci95"][0] <= row["success_rate"] <= row["ci95"][1] <= 1
    assert row["exact_cost"] == pytest.approx(1.0, abs=1e-5)  # the nominal normalizes eq. 12
    assert (tmp_path / "robustness.png").exists()


def test_robust_front_reports_the_committed_study(tmp_path, monkeypatch):
    """robust_front.py --report-only on the committed study (docs/results.md section 10): the
    table it makes is the committed front.md, its medians are numpy's of the CSV rows, its
    designs come in order (the R levels rising, then the presets and the nominal gait), and the
    figure is written."""
    import shutil
    import sys

    data = Path(__file__).resolve().parents[1] / "docs" / "data" / "robust_front"
    shutil.copy(data / "front.csv", tmp_path / "front.csv")
    monkeypatch.setattr(sys, "argv", ["robust_front.py", "--out", str(tmp_path), "--report-only",
                                      "--add", str(data / "presets.csv"),
                                      "--add", str(data / "robust_200.csv"),
                                      "--add", str(data / "robust.csv")])
    assert _main("robust_front")() == 0
    table = (tmp_path / "front.md").read_text()
    assert table == (data / "front.md").read_text()
    designs = [line.split("|")[1].strip() for line in table.splitlines()[4:]]
    assert designs == ["R=0.8", "R=0.9", "R=0.95", "R=0.98", "R=0.99", "best", "robust_mean",
                       "robust_200", "robust", "nominal"]
    best = [float(r["cost"]) for r in _rows(data / "presets.csv") if r["design"] == "best"]
    assert f"| best | {len(best)} | {np.median(best):.3f} [" in table
    assert (tmp_path / "front.png").stat().st_size > 5000


#: The commit before the robust preset came to rank by the exact model's cost (37cf4cd): its
#: preset ranked by the mean over the robots, so its search differs from today's.
BEFORE_EXACT_RISK = "37cf4cd^"


def test_fingerprint_against_a_revision_runs_its_package_and_this_trees():
    """``fingerprint.py --against REV`` runs the same runs on this machine with REV's package
    and with the working tree's and names each hash that moved: against the code before the
    exact risk, the robust preset's search (its strategy state, distribution and metrics)
    moved, and the fixed-robot run with pushes moved too, by eq. 9's push moment (the only
    change to it since: the restructuring of the robust path moved none of its results). The
    two sides run on the same machine with the same dependencies, so this holds on any
    machine."""
    import os
    import shutil
    import subprocess
    import sys

    root = EXPERIMENTS.parent
    if shutil.which("git") is None or not (root / ".git").exists():
        pytest.skip("not a git checkout")
    have = subprocess.run(["git", "-C", str(root), "rev-parse", "--verify", "--quiet",
                           f"{BEFORE_EXACT_RISK}^{{commit}}"], capture_output=True)
    if have.returncode:
        pytest.skip(f"no commit {BEFORE_EXACT_RISK} here (a shallow clone)")
    out = subprocess.run([sys.executable, str(SCRIPTS["fingerprint"]), "--against",
                          BEFORE_EXACT_RISK, "--only",
                          "native_robust_preset,native_robust_fixed_push"],
                         capture_output=True, text=True, env=dict(os.environ), timeout=600)
    last = out.stdout.strip().splitlines()[-1]
    assert out.returncode == 1 and last.startswith("DIFFERENT: "), (last, out.stderr[-2000:])
    moved = last.removeprefix("DIFFERENT: ").split(", ")
    assert {m.split(".")[0] for m in moved} == {"native_robust_preset",
                                                 "native_robust_fixed_push"}, moved
    assert "native_robust_preset.checkpoint_state" in moved
    assert "native_robust_fixed_push.checkpoint_state" in moved
    assert "with the package of" in out.stderr
