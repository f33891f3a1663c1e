"""The Ctrl-C guard of edagait's start, standard library only: the console script
(``edagait.py``) imports the command line under it, and :mod:`edagait_jax` runs its own imports
under :func:`package_imports` (which acts only in a process started as ``python -m
edagait_jax.cli``).

Importing edagait_jax starts JAX and MuJoCo, a few seconds on a small machine; a Ctrl-C in that
time would end in a traceback of the import, raised before :func:`edagait_jax.cli.main` (which
turns a Ctrl-C into one line and status 130) exists, or would be lost where the import code it
lands in swallows it (JAX's garbage-collection callback, a library's ``except:`` around an
optional import) and the command would run anyway. This module stands outside the package, and
below it: it imports nothing of edagait's, so both the console script and the package's
``__init__`` can import it before anything heavy. Under :func:`starting` a Ctrl-C is one line,
status 130, nothing done.
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading

PROG = "edagait"
INTERRUPTED = 130  # the shell's status of a process ended by Ctrl-C (SIGINT)


def exit_interrupted() -> None:
    """Ends the process at once with status 130, stdout and stderr flushed first."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, AttributeError, ValueError):
            stream.flush()
    os._exit(INTERRUPTED)


@contextlib.contextmanager
def package_imports():
    """The guard of :mod:`edagait_jax`'s own imports in a process started as ``python -m
    edagait_jax.cli``: a Ctrl-C in them is one line on stderr and the end of the process with
    status 130. Elsewhere (a library's import, the console script, which guards the import
    itself) it does nothing."""
    if not _started_as_cli_module():
        yield
        return
    noted: list[int] = []
    headless_gl(sys.argv[1:])
    with starting(noted):
        yield
    if noted:
        exit_interrupted()


def headless_gl(argv: list[str]) -> None:
    """``MUJOCO_GL=egl`` on Linux where the user set none and mujoco is not imported yet (a
    process that imported it keeps its backend), except for ``edagait view`` (the interactive
    viewer's window is GLFW's): egl is the backend the
    command line renders with anyway (:func:`edagait_jax.runs.video.select_gl_backend`), and
    unlike mujoco's default (glfw) its import starts no child process. pyGLFW's import runs a
    ``python -c`` probe of every libglfw it finds; a Ctrl-C in the imports ended this process
    under the probe, which then printed a BrokenPipeError traceback (or, with the Ctrl-C of a
    terminal, which reaches the whole process group, a KeyboardInterrupt one)."""
    words = [w for w in argv if not w.startswith("-")]
    if (sys.platform.startswith("linux") and not os.environ.get("MUJOCO_GL")
            and words[:1] != ["view"] and "mujoco" not in sys.modules):
        os.environ["MUJOCO_GL"] = "egl"


def _started_as_cli_module() -> bool:
    """Whether the process is ``python [OPTIONS] -m edagait_jax.cli ...``."""
    argv = list(getattr(sys, "orig_argv", []))
    for i, word in enumerate(argv[1:-1], start=1):
        if word == "-m":
            return argv[i + 1] == "edagait_jax.cli"
        if not word.startswith("-"):  # a script or the end of the interpreter's options
            return False
    return False


@contextlib.contextmanager
def starting(noted: list[int]):
    """The block (the imports) under :func:`_interrupts_noted`; a Ctrl-C in it, also one
    that the imported code swallowed or turned into another error, ends the block with one
    line on stderr and a note in ``noted`` instead of an exception."""
    try:
        with _interrupts_noted(noted):
            yield
    except KeyboardInterrupt:
        noted.append(signal.SIGINT)
    except Exception:  # an import that failed because the Ctrl-C landed in it (numpy turns
        if not noted:  # one inside its C extensions into an ImportError)
            raise
    if noted:
        _say_interrupted()


def end_children() -> None:
    """SIGKILL to every child of this process (Linux: the processes whose parent, in
    ``/proc/PID/stat``, is this one; elsewhere nothing). A Ctrl-C during the imports can land
    while an import waits on a probe of its own: pyGLFW's import (MuJoCo's default GL backend,
    the viewer's) runs ``python -c`` for each libglfw it finds and reads its answer from a pipe.
    A probe left running when this process ends writes to a pipe that nobody reads and prints a
    BrokenPipeError traceback on the terminal after the one line; killed, it says nothing. At
    the start nothing else of ours runs as a child."""
    if not sys.platform.startswith("linux"):
        return
    me = os.getpid()
    with contextlib.suppress(OSError):
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/stat", "rb") as f:
                    ppid = int(f.read().rsplit(b")", 1)[1].split()[1])
                if ppid == me:
                    os.kill(int(entry.name), signal.SIGKILL)
            except (OSError, ValueError, IndexError):
                continue  # gone meanwhile, or not ours to read


def _say_interrupted() -> None:
    """The children first (:func:`end_children`: none of them prints after it), then the line."""
    end_children()
    with contextlib.suppress(OSError, AttributeError, ValueError):  # stderr closed: nowhere
        print(f"{PROG}: interrupted while starting (nothing was done)", file=sys.stderr,
              flush=True)


@contextlib.contextmanager
def _interrupts_noted(noted: list[int]):
    """Within the block, a Ctrl-C ends the process at once with the one line and status 130
    (where SIGINT has Python's default handler, below). A KeyboardInterrupt raised in the block
    all the same is noted in ``noted``; one that lands in a callback whose exceptions are only
    reported (JAX's garbage-collection callback) is noted too, and delivered again in the main
    thread a moment later, instead of being printed as "Exception ignored". Where SIGINT has a
    handler of the program's own or is ignored (a background job), or outside the main thread,
    SIGINT is left as it is."""
    ours = (signal.getsignal(signal.SIGINT) is signal.default_int_handler
            and threading.current_thread() is threading.main_thread())
    previous_hook = sys.unraisablehook
    timers: list[threading.Timer] = []

    def on_sigint(signum, frame):
        # The process ends here, at the first bytecode after the signal, with its one line:
        # a KeyboardInterrupt raised into the imports can leave a C extension half set up, and
        # the process then crashed (SIGSEGV or SIGABRT) instead of ending with status 130
        # (measured on a 2-core machine under load, `python -m edagait_jax.cli evaluate`
        # interrupted 0.3 to 1.0 s after its start: 3 of 32 runs crashed when the handler
        # raised, 0 of 40 with this one). Nothing was done yet: nothing is lost by not unwinding.
        noted.append(signum)
        _say_interrupted()
        exit_interrupted()

    def hook(unraisable) -> None:
        if unraisable.exc_type is not None and issubclass(unraisable.exc_type,
                                                          KeyboardInterrupt):
            noted.append(signal.SIGINT)
            timers.append(redeliver_soon())
        else:
            previous_hook(unraisable)

    if ours:
        signal.signal(signal.SIGINT, on_sigint)
    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        for timer in timers:
            timer.cancel()
        if ours:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def redeliver_soon(delay_s: float = 0.005) -> threading.Timer:
    """Raises KeyboardInterrupt in the main thread ``delay_s`` from now, from another thread:
    raised from the callback that swallowed it, it would be swallowed again (Python runs the
    SIGINT handler at the main thread's next instruction, the callback's own). Returns the
    timer (``cancel()`` to call it off)."""
    timer = threading.Timer(delay_s, _thread.interrupt_main)
    timer.daemon = True
    timer.start()
    return timer
