"""``MUJOCO_GL`` as mujoco reads it, checked before mujoco is imported.

mujoco picks its OpenGL backend from ``MUJOCO_GL`` when it is imported and raises RuntimeError
for a value it does not know (``MUJOCO_GL=foo``): nothing that imports mujoco, edagait_jax
included, could be imported then, not even for work that renders nothing. The package calls
:func:`drop_invalid` first: a value mujoco would refuse is removed from the environment, with
one warning line on stderr, and kept in :data:`ignored`, so that what renders
(:func:`edagait_jax.runs.video.select_gl_backend`) refuses in one line instead of choosing a
backend the user did not ask for. This module imports nothing heavy.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import MutableMapping

#: The backends to suggest on this system (those mujoco knows, besides glfw).
BACKENDS = {"Linux": ("egl", "osmesa", "glfw"), "Darwin": ("cgl", "glfw"),
            "Windows": ("wgl", "glfw")}.get(platform.system(), ("glfw",))
#: Every value mujoco accepts here (mujoco/rendering/classic/gl_context.py), lower case; the
#: empty string is the variable unset.
ACCEPTED = frozenset({"", "disable", "disabled", "off", "false", "0", "enable", "enabled", "on",
                      "true", "1", "glfw", *BACKENDS, *(("glx",) if "egl" in BACKENDS else ())})

#: The value of MUJOCO_GL that :func:`drop_invalid` removed, or None.
ignored: str | None = None


def valid_values() -> str:
    """``egl, osmesa or glfw`` (this system's)."""
    return ", ".join(BACKENDS[:-1]) + f" or {BACKENDS[-1]}" if len(BACKENDS) > 1 else BACKENDS[0]


def invalid_message(value: str) -> str:
    """What a command that renders says about an invalid ``MUJOCO_GL``, in one line."""
    return (f"MUJOCO_GL={value!r} is invalid (not {valid_values()}); set it to one of them, or "
            f"unset it (edagait then renders with {BACKENDS[0]})")


def drop_invalid(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Removes ``MUJOCO_GL`` from ``environ`` (``os.environ``) where mujoco would refuse its
    value, says so in one line on stderr and notes it in :data:`ignored`; returns the value
    removed, or None. Call before mujoco is imported."""
    global ignored
    environ = os.environ if environ is None else environ
    value = environ.get("MUJOCO_GL")
    if value is None or value.strip().lower() in ACCEPTED:
        return None
    del environ["MUJOCO_GL"]
    ignored = value
    try:
        print(f"edagait: warning: MUJOCO_GL={value!r} ignored: it is not {valid_values()} (or "
              "unset); nothing is rendered until it is fixed", file=sys.stderr, flush=True)
    except (OSError, AttributeError):  # stderr closed
        pass
    return value
