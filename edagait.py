"""``edagait``, the console script: :func:`main` imports the command line
(:mod:`edagait_jax.cli`) under the Ctrl-C guard of :mod:`_edagait_guard`, runs it and ends the
process with its status. It stands outside the package and imports nothing heavy itself, so that
a Ctrl-C during the package's imports (JAX, MuJoCo: a few seconds on a small machine) is one
line and status 130. ``python -m edagait`` runs it as the console script does; ``python -m
edagait_jax.cli`` is guarded by the package itself (:func:`_edagait_guard.package_imports`).
"""

from __future__ import annotations

import sys

from _edagait_guard import INTERRUPTED, exit_interrupted, headless_gl, starting


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``edagait`` console script: :func:`run`, then the end of the process
    (at once after a Ctrl-C: :func:`edagait_jax.cli.exit_process`)."""
    status = run(argv)
    if status == INTERRUPTED:
        exit_interrupted()
    return status


def run(argv: list[str] | None = None) -> int:
    """Imports the command line and runs it on ``argv``; returns the exit status: that of
    :func:`edagait_jax.cli.main`, or 130 with one line on stderr for a Ctrl-C during the
    imports (also one that the imported code swallowed, or turned into another error)."""
    noted: list[int] = []
    headless_gl(sys.argv[1:] if argv is None else argv)
    with starting(noted):
        from edagait_jax.cli import main as cli_main
    if noted:
        return INTERRUPTED
    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
