"""An MkDocs hook: the build fails when a page of docs/ is not in the nav of mkdocs.yml.

MkDocs itself only reports such pages (INFO, or a warning with ``validation.nav.omitted_files:
warn``, which mkdocs.yml also sets); this hook makes an orphaned page an error in every build,
``mkdocs serve`` included. Pages matched by ``not_in_nav`` in mkdocs.yml (the Markdown tables
among the raw data of docs/data and docs/benchmarks) are outside the nav on purpose and exempt.
"""

from __future__ import annotations

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import InclusionLevel


def orphaned_pages(nav, files) -> list[str]:
    """The documentation pages that are neither in ``nav`` nor marked ``not_in_nav``."""
    in_nav = {page.file.src_uri for page in nav.pages}
    return sorted(
        f.src_uri for f in files.documentation_pages()
        if f.inclusion is InclusionLevel.INCLUDED and f.src_uri not in in_nav
    )


def on_nav(nav, config, files, **kwargs):
    orphans = orphaned_pages(nav, files)
    if orphans:
        raise PluginError(
            "pages in docs/ that are not in the nav of mkdocs.yml (add each to nav:, or to "
            "not_in_nav: if it is raw data cited from a page): " + ", ".join(orphans))
    return nav
