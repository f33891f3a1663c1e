"""Static checks of the notebooks in ``notebooks/`` (cheap; no kernel is started).

Executing them is a separate step, ``pytest --nbmake notebooks/`` with
``EDAGAIT_NB_GENERATIONS=3`` (see docs/notebooks.md; nbmake runs a copy, so the stored outputs
stay); here we only check that they are committed executed with their default settings (so their
figures show on a code host) and small, parse as Python, take their budget from the environment
and use only the plotting and run-directory code of the package.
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


MAX_BYTES = 1_000_000  # per notebook; beyond it docs/notebooks.md says to keep figures apart
OUTPUT_TYPES = {"image/png", "text/plain"}  # PNG figures and text only: no widgets, HTML, SVG


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_executed_and_small(path):
    """Executed top to bottom in one kernel (counts 1, 2, ...), without errors, PNG figures and
    text only, no widget state, under MAX_BYTES."""
    nb = _load(path)
    assert nb["nbformat"] == 4
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    assert "widgets" not in nb["metadata"], f"{path.name}: strip the widget state"
    assert path.stat().st_size < MAX_BYTES, f"{path.name}: {path.stat().st_size} bytes"
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert [c.get("execution_count") for c in code] == list(range(1, len(code) + 1)), (
        f"{path.name}: execute it in one go (docs/notebooks.md) before commit")
    for cell in code:
        for out in cell.get("outputs", []):
            assert out["output_type"] != "error", f"{path.name}: a cell failed"
            assert set(out.get("data", {})) <= OUTPUT_TYPES, f"{path.name}: {set(out['data'])}"
    assert any("image/png" in out.get("data", {}) for c in code for out in c["outputs"])


def test_quickstart_outputs_come_from_the_default_budget():
    nb = _load(NOTEBOOKS[[p.name for p in NOTEBOOKS].index("01_quickstart.ipynb")])
    first = next(c for c in nb["cells"] if c["cell_type"] == "code")
    text = "".join("".join(o.get("text", "")) for o in first["outputs"])
    assert text.startswith("60 generations of P=40 (keep 20)"), text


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
