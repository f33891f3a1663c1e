"""A griffe extension: the docstrings' Sphinx roles read as code in the Markdown API pages.

The package's docstrings are Google style with a few reStructuredText habits:
``:class:`Strategy```, ``:func:`~edagait_jax.eda.pbilc```, ``:mod:`edagait_jax.optimize```
and a paragraph ending in ``::`` before an indented example. mkdocstrings renders docstrings as
Markdown, where a role would show as ``:class:`` followed by code; this extension rewrites each
role to the code span of its target (``~`` keeps the last name, as in Sphinx) and ``::`` to
``:``. It changes only the text mkdocstrings renders, never the package.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|mod|data|meth|attr|obj|exc|const):`([^`]+)`")
LITERAL_MARK = re.compile(r"(?m)(\S)::$")
LONE_MARK = re.compile(r"(?m)^\s*::\s*$")


def _target(match: re.Match) -> str:
    text = match.group(1).strip()
    if "<" in text and text.endswith(">"):  # :func:`label <target>`
        text = text.split("<", 1)[0].strip()
    if text.startswith("~"):
        text = text[1:].rsplit(".", 1)[-1]
    return f"`{text.lstrip('.')}`"


def rewrite(text: str) -> str:
    """The docstring ``text`` with its roles as code spans and its ``::`` markers as ``:``."""
    text = ROLE.sub(_target, text)
    text = LONE_MARK.sub("", text)
    return LITERAL_MARK.sub(r"\1:", text)


class SphinxRoles(griffe.Extension):
    """Rewrite every loaded object's docstring with :func:`rewrite`."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:  # noqa: D102
        if obj.docstring is not None:
            obj.docstring.value = rewrite(obj.docstring.value)
