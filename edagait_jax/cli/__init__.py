"""``edagait``: the command line of edagait_jax (optimize, resume, evaluate, sweep, compare,
render, view, robustness, benchmark).

Every bad input (unknown option or config key, value out of range, missing or malformed gait
file, an ``--out`` that already holds a run or cannot be written) prints one line ``edagait:
error: ...`` on stderr and exits with status 2, before anything is written; Ctrl-C is one line
and status 130, a reader of stdout that left ends it quietly with status 141 (:func:`main`).
The console script runs :func:`main` through ``edagait.py``, which guards the imports too;
``python -m edagait_jax.cli`` runs it as well (the package guards its imports then).

The package: :mod:`~edagait_jax.cli.parser` (options and their value types),
:mod:`~edagait_jax.cli.config_args` (the config of the options), :mod:`~edagait_jax.cli.commands`
(one function per subcommand; the work itself is :mod:`edagait_jax.runs`'s), and here
:func:`main`, which turns every outcome into a status and at most one line.
"""

from __future__ import annotations

import _thread
import argparse
import contextlib
import os
import sys
from typing import NoReturn

from edagait_jax.cli.commands import COMMANDS
from edagait_jax.cli.config_args import apply_compile_cache, config_from_args
from edagait_jax.cli.parser import PROG, SWEEP_SEARCH, UsageError, build_parser
from edagait_jax.config import ConfigError

__all__ = ["PROG", "SWEEP_SEARCH", "UsageError", "build_parser", "config_from_args",
           "exit_process", "main"]

#: What ``main`` returns when the reader of stdout left (``edagait ... | head``): the shell's
#: status of a process ended by SIGPIPE, quietly, as ``yes | head`` ends.
BROKEN_PIPE_STATUS = 141


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``edagait`` console script; returns the exit status.

    Nothing the user can cause ends in a traceback: a bad input or an output that cannot be
    written is one line ``edagait: error: ...`` and status 2, before the command's work starts
    (a file operation that fails later, e.g. on a full disk, is one line and status 2 too);
    Ctrl-C is one line and status 130; a closed pipe on stdout ends quietly with status 141.
    """
    try:
        status = _main(argv)
        if sys.stdout is not None:  # what is still buffered (a --help) fails here, not in
            sys.stdout.flush()      # Python's exit with "Exception ignored" and status 120
        return status
    except BrokenPipeError:  # `edagait ... | head`: the reader left; no traceback, no line
        try:  # Python's flush of stdout at exit would raise again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, AttributeError, ValueError):  # not a file (a program's own stdout)
            pass
        return BROKEN_PIPE_STATUS


def _main(argv: list[str] | None) -> int:
    """:func:`main` but for a closed pipe."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        command = args.command
        if args.command is None:  # bare `edagait`: a short usage, not the whole help
            print(f"{parser.format_usage().strip()}\n{PROG}: a command is needed, one of "
                  f"{', '.join(sorted(_commands(parser)))} (`{PROG} --help` tells more)",
                  file=sys.stderr, flush=True)
            return 2
        if sys.stdout is None:  # started with stdout closed (`edagait ... >&-`)
            raise UsageError("stdout is closed, so nothing could be printed; redirect it to a "
                             "file or to /dev/null instead")
        apply_compile_cache(args)  # before the command's first compilation
        with _interrupts_delivered(), _plain_warnings():
            return COMMANDS[args.command](args, argv)
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    except (UsageError, ConfigError) as e:
        _error_line(f"error: {_one_line(e)}")
        return 2
    except ImportError as e:  # a figure or a video without the viz extra: the line names it
        from edagait_jax._extras import ExtraMissing

        if not isinstance(e, ExtraMissing):
            raise
        _error_line(f"error: {_one_line(e)}")
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C: one line, no traceback, the shell's status 130
        driver = sys.modules.get("edagait_jax.runs.driver")
        if driver is not None and isinstance(e, driver.RunInterrupted):
            line = e.line(PROG)  # config.json records it; the progress bar is closed by now
        elif command in ("optimize", "resume"):
            line = f"interrupted (a run continues with `{PROG} resume RUN_DIR`)"
        else:
            line = "interrupted"
        _error_line(line)
        return 130
    except OSError as e:  # a file that could not be read or written after the checks
        if e.filename is None or isinstance(e, BrokenPipeError):
            raise
        _error_line(f"error: {_os_error(e)}")
        return 2


@contextlib.contextmanager
def _plain_warnings():
    """The package's own warnings (a corrupt checkpoint moved aside, an objective called on the
    host) as one line ``edagait: warning: ...`` on stderr, as the command line's other warnings
    read, instead of Python's ``FILE:LINE: Category: message`` and the source line under it.
    Other libraries' warnings keep Python's format."""
    import warnings

    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if not category.__module__.startswith("edagait_jax"):
            previous(message, category, filename, lineno, file, line)
            return
        _error_line(f"warning: {' '.join(str(message).split())}")

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


@contextlib.contextmanager
def _interrupts_delivered():
    """A Ctrl-C that lands where Python cannot raise it, in a callback whose exceptions are
    only reported (JAX's garbage-collection callback runs at any allocation), is raised again
    in the main thread a moment later, once it has left the callback, instead of ending as an
    "Exception ignored" traceback while the command goes on."""
    import threading

    previous = sys.unraisablehook
    timers: list[threading.Timer] = []

    def hook(unraisable) -> None:
        if unraisable.exc_type is not None and issubclass(unraisable.exc_type,
                                                          KeyboardInterrupt):
            # From another thread: raised from the callback itself, it would be lost again.
            timer = threading.Timer(0.005, _thread.interrupt_main)
            timer.daemon = True
            timer.start()
            timers.append(timer)
        else:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous
        for timer in timers:
            timer.cancel()


def exit_process(status: int) -> NoReturn:
    """Ends the process with ``status``, as the console script does with :func:`main`'s: after
    a Ctrl-C (130) at once, with stdout and stderr flushed but without Python's shutdown, in
    which JAX can crash with a segmentation fault when the interrupt came during an XLA
    compilation (jax 0.10)."""
    if status != 130:
        sys.exit(status)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, AttributeError, ValueError):
            stream.flush()
    os._exit(130)


def _error_line(text: str) -> None:
    """``edagait: TEXT`` on stderr; nothing where stderr itself is closed."""
    try:
        print(f"{PROG}: {text}", file=sys.stderr, flush=True)
    except (OSError, AttributeError):
        pass


def _os_error(e: OSError) -> str:
    """``runs/x/metrics.csv: No space left on device``: the path and what went wrong."""
    path = e.filename if e.filename2 is None else f"{e.filename} -> {e.filename2}"
    return f"{path}: {e.strerror or _one_line(e)}"


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    """The subcommand names of the parser."""
    return [name for a in parser._actions if isinstance(a, argparse._SubParsersAction)
            for name in a.choices]
