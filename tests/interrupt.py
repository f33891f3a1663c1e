"""Ctrl-C a real process once it is ready (shared by the tests that interrupt a run)."""

import signal
import subprocess
import time
from collections.abc import Callable


def sigint_when(proc: subprocess.Popen, ready: Callable[[], bool], timeout: float = 120) -> str:
    """Waits until ``ready()`` (or ``timeout`` s), sends SIGINT to the still-running ``proc``,
    and returns its stderr; the process is killed if it outlives the test."""
    return interrupted(proc, ready, timeout)[1]


def interrupted(proc: subprocess.Popen, ready: Callable[[], bool], timeout: float = 120
                ) -> tuple[str, str]:
    """:func:`sigint_when`, returning ``(stdout, stderr)``."""
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and proc.poll() is None:
            if ready():
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return out, err
