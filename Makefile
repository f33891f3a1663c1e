# Two commands on a fresh machine:  `make demo`  and  `make test`.
# Both bootstrap a virtual environment in .venv (Python >= 3.11) on first use.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint venv clean notebooks docs docs-serve

# The dev extra brings the viz extra (figures, video, progress bar), which the demo draws with,
# and the test tools; the core alone is `pip install .` (tests/test_install.py installs it).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

## The main job: a real EDA optimization of the biped gait on the CPU; results in runs/demo.
demo: $(STAMP)
	$(BIN)/edagait optimize --out runs/demo --overwrite

## Lint, the documentation site, the whole test suite, and both notebooks executed headless at a
## small budget (what CI runs). tests/test_install.py's slow test installs the core into a fresh
## virtual environment (from PyPI, or pip's cache); `-m "not slow"` leaves it out of a run by hand.
## The suite runs on every core (pytest-xdist), a test file to a worker, so that each file's
## module fixtures compile once: much of a test's time is one thread compiling (JAX, XLA).
## One test or file alone: .venv/bin/python -m pytest -q tests/test_eda.py
test: $(STAMP)
	$(BIN)/ruff check .
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet
	$(BIN)/python -m pytest -q -n auto --dist loadfile
	EDAGAIT_NB_GENERATIONS=3 $(BIN)/python -m pytest --nbmake --nbmake-timeout=300 -q -n auto notebooks/

## JupyterLab on notebooks/, in .venv with the notebooks extra (jupyterlab, ipykernel) added.
notebooks: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[notebooks]'
	$(BIN)/jupyter lab notebooks/

## The documentation site (mkdocs.yml, docs/, the docstrings) into site/, every warning an error.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

## The site at http://127.0.0.1:8000, rebuilt on every edit.
docs-serve: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs serve

clean:
	rm -rf $(VENV) runs .pytest_cache site
