"""Static checks of the notebooks in ``notebooks/`` (cheap; no kernel is started).

Executing them is a separate step, ``pytest --nbmake notebooks/`` with
``EDAGAIT_NB_GENERATIONS=3`` (see docs/notebooks.md); here we only check that they are committed
without outputs, parse as Python, take their budget from the environment and use only the plotting
and run-directory code of the package.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
EXPECTED = {"01_quickstart.ipynb", "02_gait_anatomy.ipynb"}


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def _code(nb: dict) -> list[str]:
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def test_the_notebooks_exist():
    assert EXPECTED <= {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_without_outputs(path):
    nb = _load(path)
    assert nb["nbformat"] == 4
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell.get("outputs", []) == [], f"{path.name}: clear the outputs before commit"
            assert cell.get("execution_count") is None, f"{path.name}: clear execution counts"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_code_cells_parse(path):
    for src in _code(_load(path)):
        lines = [ln for ln in src.splitlines() if not ln.lstrip().startswith(("%", "!"))]
        ast.parse("\n".join(lines))


def test_quickstart_budget_comes_from_the_environment():
    src = "\n".join(_code(_load(NOTEBOOKS[[p.name for p in NOTEBOOKS].index(
        "01_quickstart.ipynb")])))
    assert 'os.environ.get("EDAGAIT_NB_GENERATIONS"' in src
    assert "tempfile.mkdtemp" in src  # run directories never land in the repository tree
    assert "cli.main(" in src and "plots.FIGURE_FILES" in src
    assert "strategy.ask(" in src and "prob.evaluate(" in src and "strategy.tell(" in src
