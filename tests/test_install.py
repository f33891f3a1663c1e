"""The lean install: the core alone runs, and figures or videos without the viz extra say so.

The core's dependencies (pyproject.toml ``dependencies``) are what the core imports; figures,
video and the progress bar are the ``viz`` extra, imported only by the code that draws
(edagait_jax/_extras.py). Here: no module of the package imports a viz module when it is
imported; asking for a figure or a video without them is one line that names the extra (status 2
through the command line); an optimization without them writes everything but the figures; and
(slow) the package installed without extras into a fresh virtual environment runs the README's
Python example.
"""

import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edagait_jax import _extras, plots
from edagait_jax.biped.gait import nominal_decision
from edagait_jax.biped.model import build_mjcf
from edagait_jax.cli import main
from edagait_jax.config import RunConfig
from edagait_jax.progress import Progress
from edagait_jax.runs.gaitfile import gait_document, write_gait

ROOT = Path(__file__).resolve().parents[1]
VIZ_MODULES = ("matplotlib", "PIL", "imageio", "imageio_ffmpeg", "tqdm")
NOT_LOADED = ("matplotlib", "imageio", "imageio_ffmpeg", "tqdm")  # by the core's run, ever
FIGURES_LINE = "figures need the viz extra: pip install 'edagait_jax[viz]'"
VIDEOS_LINE = "videos need the viz extra: pip install 'edagait_jax[viz]'"


@pytest.fixture
def no_viz(monkeypatch):
    """The viz modules made unimportable in this process for the test (None in sys.modules:
    ``import matplotlib`` raises ImportError, ``find_spec`` finds nothing)."""
    for name in [m for m in sys.modules if m.split(".")[0] in VIZ_MODULES] + list(VIZ_MODULES):
        monkeypatch.setitem(sys.modules, name, None)


@pytest.fixture(scope="module")
def gait_file(tmp_path_factory) -> Path:
    """The default robot's nominal gait as a gait file, with its model.xml (no run needed)."""
    cfg = RunConfig()
    folder = tmp_path_factory.mktemp("gait")
    write_gait(folder / "best_gait.json",
               gait_document(cfg, nominal_decision(cfg.spec, cfg.gait), source="test"))
    (folder / "model.xml").write_text(build_mjcf(cfg.spec))
    return folder / "best_gait.json"


def test_no_module_of_the_package_imports_a_viz_module():
    """Every module of edagait_jax (and the console script's edagait.py) imports with
    matplotlib, Pillow, imageio and tqdm unimportable: they are imported where a figure is drawn
    or a video written, not at import time."""
    code = f"""
import importlib, importlib.abc, pkgutil, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {VIZ_MODULES!r}:
            raise ImportError(f"blocked: {{name}}")
sys.meta_path.insert(0, Block())
import edagait, edagait_jax
names = [m.name for m in pkgutil.walk_packages(edagait_jax.__path__, "edagait_jax.")]
for name in names:
    importlib.import_module(name)
print(len(names))
"""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert int(out.stdout.split()[-1]) > 30  # every module, the subpackages' included


def test_the_core_requires_no_viz_package():
    """pyproject.toml: matplotlib, Pillow, imageio, imageio-ffmpeg and tqdm are the viz extra's
    (dev and notebooks pull it in), not the core's; evosax at the 0.3 API the adapter uses."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = lambda reqs: {re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0].lower() for r in reqs}  # noqa: E731
    viz = {"matplotlib", "pillow", "imageio", "imageio-ffmpeg", "tqdm"}
    assert not names(project["dependencies"]) & viz
    extras = project["optional-dependencies"]
    assert names(extras["viz"]) == viz
    assert "edagait_jax[viz]" in extras["dev"] and "edagait_jax[viz]" in extras["notebooks"]
    assert "evosax>=0.3.1" in project["dependencies"]


def test_a_figure_or_a_video_without_viz_is_one_line_naming_the_extra(
        no_viz, gait_file, tmp_path, capsys):
    """The library raises ExtraMissing (an ImportError) with the one line; the command line
    prints it as its error line with status 2, before any work (nothing is written)."""
    history = {k: np.arange(3.0) + 1 for k in ("generation", "mean_cost", "best_cost",
                                               "best_so_far")}
    with pytest.raises(_extras.ExtraMissing) as e:
        plots.fig_convergence(history, tmp_path / "c.png")
    assert str(e.value) == FIGURES_LINE and isinstance(e.value, ImportError)
    capsys.readouterr()
    commands = {
        "render --out": (["render", str(gait_file), "--out", str(tmp_path / "s.png")],
                         FIGURES_LINE),
        "render --video mp4": (["render", str(gait_file), "--video", str(tmp_path / "v.mp4")],
                               f"--video {tmp_path / 'v.mp4'}: {VIDEOS_LINE}"),
        "render --video gif": (["render", str(gait_file), "--video", str(tmp_path / "v.gif")],
                               f"--video {tmp_path / 'v.gif'}: {VIDEOS_LINE}"),
        "robustness --out": (["robustness", str(gait_file), "--num", "2", "--out",
                              str(tmp_path / "r.png")], FIGURES_LINE),
        "compare": (["compare", str(tmp_path), "--out", str(tmp_path / "cmp.png")],
                    FIGURES_LINE),
    }
    for what, (argv, line) in commands.items():
        assert main(argv) == 2, what
        captured = capsys.readouterr()
        assert captured.err == f"edagait: error: {line}\n", what
        assert captured.out == "", what
    assert sorted(p.name for p in tmp_path.iterdir()) == []


class _Terminal:
    """A stream that says it is a terminal."""

    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_without_tqdm_writes_plain_lines_on_a_terminal(no_viz):
    stream, now = _Terminal(), [0.0]
    p = Progress(3, 0, 8, stream=stream, interval_s=0.0, every=1, clock=lambda: now[0])
    for g in (1, 2, 3):
        now[0] += 1.0
        p.update({"generation": g, "best_so_far": 0.5, "mean_sigma": 0.02})
    p.close()
    assert p.lines == 3 and stream.text.startswith("EDA: generation 1/3, best 0.5")


def test_optimize_without_viz_writes_everything_but_the_figures(no_viz, tmp_path, capsys):
    """`edagait optimize` without the viz extra: status 0, every file of a run but figures/,
    and one line, once, that names the extra (as --no-figures, with the reason)."""
    out = tmp_path / "run"
    assert main(["optimize", "--population", "8", "--selected", "4", "--generations", "1",
                 "--backend", "mujoco", "--no-progress", "--check", "0", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("viz extra") == 1
    assert f"edagait: {FIGURES_LINE}; this run writes no figures and no video\n" in err
    for name in ("config.json", "metrics.csv", "distribution.csv", "model.xml",
                 "best_gait.json"):
        assert (out / name).is_file(), name
    assert not (out / "figures").exists()
    assert json.loads((out / "config.json").read_text())["status"] == "done"


# ----------------------------------------------------------------------------------------------
# The core alone in a fresh virtual environment.


def readme_example() -> str:
    """The README's Python example: its first ```python block that asks, evaluates and tells."""
    blocks = re.findall(r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(),
                        flags=re.M | re.S)
    for code in blocks:
        if all(s in code for s in (".ask(", ".evaluate(", ".tell(")):
            return code
    raise AssertionError("README.md has no ```python block with ask, evaluate and tell")


def _constraints(path: Path) -> Path:
    """This environment's versions of what it installed from an index, as pip constraints: the
    fresh environment gets the versions the rest of the suite tests (and the cached wheels)."""
    pins = []
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        if not name or name.lower().replace("-", "_") == "edagait_jax":
            continue
        if dist.read_text("direct_url.json"):  # a local or VCS install: no index has it
            continue
        pins.append(f"{name}=={dist.version}")
    path.write_text("\n".join(sorted(set(pins))) + "\n")
    return path


@pytest.mark.slow
def test_the_core_alone_installs_and_runs_the_readme_example(tmp_path):
    """`pip install .` (no extras) into a fresh virtual environment, then the README's Python
    example with that environment's python: it runs without matplotlib, imageio or tqdm being
    imported, and imageio and tqdm are not even installed. (matplotlib and Pillow are: evosax
    requires matplotlib, which requires Pillow; the package itself requires neither, and imports
    neither: test_no_module_of_the_package_imports_a_viz_module. Pillow is imported, by trimesh,
    which mujoco-mjx imports, where it is installed.)"""
    t0 = time.perf_counter()
    src = tmp_path / "src"  # a copy: the build writes build/ and *.egg-info next to its sources
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "build", "*.egg-info", "__pycache__", ".pytest_cache",
        ".ruff_cache", "notebooks", "docs", "tests", "experiments"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = str(venv / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME",
                                                            "VIRTUAL_ENV")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    # --no-compile: no bytecode for every installed module (jax, scipy, ...) up front; the
    # example compiles what it imports, as any first import does
    pip = subprocess.run([py, "-m", "pip", "install", "-q", "--no-compile", "-c",
                          str(_constraints(tmp_path / "constraints.txt")), str(src)],
                         capture_output=True, text=True, env=env, timeout=1500)
    assert pip.returncode == 0, pip.stdout[-2000:] + pip.stderr[-3000:]
    t_install = time.perf_counter() - t0
    check = f"""
import importlib.util, json, sys
print(json.dumps({{"loaded": sorted(m for m in {NOT_LOADED!r} if m in sys.modules),
                   "installed": sorted(m for m in ("imageio", "imageio_ffmpeg", "tqdm")
                                       if importlib.util.find_spec(m) is not None)}}))
"""
    work = tmp_path / "work"
    work.mkdir()
    t0 = time.perf_counter()
    run = subprocess.run([py, "-c", readme_example() + check], capture_output=True, text=True,
                         env=env, cwd=work, timeout=900)
    print(f"fresh environment: venv and pip install {t_install:.0f} s, the README example "
          f"{time.perf_counter() - t0:.0f} s")
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    lines = run.stdout.strip().splitlines()
    assert json.loads(lines[-1]) == {"loaded": [], "installed": []}
    best = float(lines[-2].split()[0])  # print(state.best_fitness, problem.decision_names[:3])
    assert 0 < best < 1  # a real search: better than the nominal gait (cost 1)
    cli = subprocess.run([str(venv / "bin" / "edagait"), "--version"], capture_output=True,
                         text=True, env=env, cwd=work, timeout=300)
    assert cli.returncode == 0, cli.stderr[-2000:]
