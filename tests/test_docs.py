"""The documentation site: it builds with warnings as errors, its API reference documents every
name of ``edagait_jax.__all__``, and every page of docs/ is in the nav.

The build is the one ``make docs`` runs (``mkdocs build --strict``), into a temporary folder; the
API check reads the objects inventory mkdocstrings writes there (``objects.inv``, Sphinx's
format: one line per documented object, its dotted path and its page), so it checks what the
site shows, not a second reading of the ``::: module`` directives. The documentation tools come
with the ``dev`` extra.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import yaml

import edagait_jax

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
# Raw data and logs, built as pages outside the nav on purpose (``not_in_nav`` in mkdocs.yml).
RAW = ("data", "benchmarks")


def _read_inventory(path: Path) -> dict[str, str]:
    """``{dotted name: page uri}`` of a Sphinx v2 ``objects.inv``."""
    raw = path.read_bytes()
    header_end = 0
    for _ in range(4):  # the four header lines, then zlib-compressed entries
        header_end = raw.index(b"\n", header_end) + 1
    assert raw.startswith(b"# Sphinx inventory version 2"), raw[:40]
    entries = {}
    for line in zlib.decompress(raw[header_end:]).decode().splitlines():
        name, _domain_role, _priority, uri = line.split(" ", 4)[:4]
        entries[name] = uri
    return entries


def _resolve(dotted: str):
    """The object a dotted path names: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def test_every_public_name_is_on_an_api_page(site):
    inventory = _read_inventory(site / "objects.inv")
    missing = []
    for name in edagait_jax.__all__:
        obj = getattr(edagait_jax, name)
        pages = [uri for path, uri in inventory.items()
                 if path.rsplit(".", 1)[-1] == name and uri.startswith("api/")
                 and _resolve(path) is obj]
        if not pages:
            missing.append(name)
    assert not missing, (
        f"names of edagait_jax.__all__ on no API page: {missing}; add a `::: module` directive "
        "for the module that defines them under docs/api/ (docs/about.md)")


def test_api_overview_lists_every_public_name():
    text = (DOCS / "api" / "index.md").read_text()
    assert [n for n in edagait_jax.__all__ if f"`{n}`" not in text] == []


def _nav_files(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return [f for v in node.values() for f in _nav_files(v)]
    return [f for v in node for f in _nav_files(v)]


def test_every_page_is_in_the_nav():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    nav = _nav_files(config["nav"])
    assert sorted(set(nav)) == sorted(nav), "a page is in the nav twice"
    assert [f for f in nav if not (DOCS / f).is_file()] == []
    pages = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")
                   if p.relative_to(DOCS).parts[0] not in RAW)
    assert [p for p in pages if p not in nav] == [], "pages of docs/ missing from the nav"
    assert config["validation"]["nav"]["omitted_files"] == "warn"
    assert "docs_hooks/nav_check.py" in config["hooks"]


def test_every_raw_data_page_is_linked_from_a_page():
    """The Markdown tables among the raw data (outside the nav on purpose) are each reached
    through a link from a page of the nav, so that no page of the site is unreachable."""
    text = "".join(p.read_text() for p in DOCS.glob("*.md"))
    raw = sorted(p.relative_to(DOCS).as_posix() for top in RAW for p in (DOCS / top).rglob("*.md"))
    assert raw, "no raw data pages found"
    assert [r for r in raw if f"]({r})" not in text and f"]({r}#" not in text] == []


def test_reproduction_block_lives_in_the_docs():
    """experiments/studies/reproduce_paper.py rewrites the block between these markers of
    docs/reproduction.md; the README holds none (it links to the page)."""
    start = "<!-- reproduction:start (written by experiments/studies/reproduce_paper.py) -->"
    end = "<!-- reproduction:end -->"
    page = (DOCS / "reproduction.md").read_text()
    assert page.count(start) == 1 and page.count(end) == 1
    assert page.index(start) < page.index(end)
    script = (ROOT / "experiments" / "studies" / "reproduce_paper.py").read_text()
    assert start in script and end in script and '"reproduction.md"' in script
    assert start not in (ROOT / "README.md").read_text()


def _resolve(dotted: str):
    """The object a dotted ``edagait_jax...`` name names: the longest importable module of its
    prefix, then attributes. None when that module needs an optional package that is absent
    (Drake, MuJoCo Warp). Raises AttributeError or ModuleNotFoundError for a name that is not."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        name = ".".join(parts[:i])
        try:
            obj = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name and not e.name.startswith("edagait_jax"):
                return None  # an optional dependency of that module
            continue
        break
    for p in parts[i:]:
        obj = getattr(obj, p)
    return obj


def test_every_dotted_name_the_docs_and_the_code_mention_exists():
    """No reference to a name that does not exist: every ``edagait_jax.a.b`` written in the
    docs, the README, the package's docstrings and comments, and the experiments resolves to a
    module or an attribute (a renamed or removed function fails here with the files that still
    name it)."""
    import re

    pattern = re.compile(r"(?<![\w.])(edagait_jax(?:\.\w+)+)")
    files = [*DOCS.rglob("*.md"), ROOT / "README.md", *(ROOT / "edagait_jax").rglob("*.py"),
             *(ROOT / "experiments").rglob("*.py")]
    named: dict[str, set[str]] = {}
    for f in files:
        for m in pattern.finditer(f.read_text()):
            named.setdefault(m.group(1), set()).add(str(f.relative_to(ROOT)))
    assert len(named) > 100  # the pattern finds the references
    missing = {}
    for name, where in sorted(named.items()):
        try:
            _resolve(name)
        except (AttributeError, ModuleNotFoundError):
            missing[name] = sorted(where)
    assert not missing, missing
