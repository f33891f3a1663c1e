"""The optional dependencies: figures and video need the ``viz`` extra.

The core (the problem, the EDAs, the runs, the command line) imports none of matplotlib,
Pillow, imageio or tqdm; the code that draws a figure or writes a video imports them when it
runs, through :func:`pyplot` or :func:`require`, and without them says so in one line that
names the extra (:class:`ExtraMissing`, an ImportError; the command line prints it as
``edagait: error: ...`` with status 2). The progress bar uses tqdm where it is installed and
writes plain lines where it is not.
"""

from __future__ import annotations

import importlib
import importlib.util

__all__ = ["VIZ_INSTALL", "ExtraMissing", "missing", "require", "pyplot"]

VIZ_INSTALL = "pip install 'edagait_jax[viz]'"

#: The modules a figure needs and those a video needs (mp4: imageio and imageio-ffmpeg, gif:
#: Pillow); all of them come with the viz extra.
NEEDS = {"figures": ("matplotlib",), "videos": ("imageio", "imageio_ffmpeg", "PIL")}


class ExtraMissing(ImportError):
    """A figure or a video was asked for without the viz extra; the message is one line that
    names the extra: ``figures need the viz extra: pip install 'edagait_jax[viz]'``."""


def missing(what: str = "figures", modules: tuple[str, ...] | None = None) -> str | None:
    """None where ``modules`` (default: those ``what`` needs, :data:`NEEDS`) can be imported,
    else the one line of :class:`ExtraMissing`. Imports nothing."""
    for name in NEEDS[what] if modules is None else modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a parent that is not a package, a broken entry
            found = False
        if not found:
            return f"{what} need the viz extra: {VIZ_INSTALL}"
    return None


def require(what: str = "figures", modules: tuple[str, ...] | None = None) -> None:
    """Raises :class:`ExtraMissing` unless :func:`missing` finds everything."""
    if why := missing(what, modules):
        raise ExtraMissing(why)


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (files, no display), imported on first use;
    :class:`ExtraMissing` without the viz extra."""
    try:
        import matplotlib
    except ImportError:
        raise ExtraMissing(f"figures need the viz extra: {VIZ_INSTALL}") from None
    matplotlib.use("Agg")
    return importlib.import_module("matplotlib.pyplot")
