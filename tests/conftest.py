"""Test-session settings shared by every test file.

The command line turns on JAX's persistent compilation cache by default (under the user's cache
directory). Tests should neither write to the user's cache nor depend on what an earlier run left
there, so the test session has a compilation cache of its own: a fresh temporary directory made
by the first process of the session (pytest-xdist's workers and the command lines the tests
start inherit it through ``JAX_COMPILATION_CACHE_DIR``), removed at the session's end. Every
program is written to it (device.enable_compile_cache), so a program that several test files
compile (the same model, gait and batch shape) is compiled once a session: most of the suite's
time is XLA compiling. A test of the cache itself builds its own environment
(tests/test_start.py, tests/test_reliability.py).

XLA compiles the session's CPU programs with its backend (LLVM) at -O0
(``EDAGAIT_TEST_XLA_FLAGS``, appended to ``XLA_FLAGS``; set it to an empty string to test at
XLA's default): an MJX program compiles in about 60 % of the time (36 s -> 22 s measured on a
2-core EPYC) and runs about 3x slower, which the suite's short rollouts do not feel. Every law is
checked the same way: results compared bit for bit come from programs built with the same flags
(the test session's subprocesses inherit them, or name them: tests/xla_level.py), and the
tolerances against native MuJoCo hold at either level. The command lines that a few tests run
with an environment of their own (test_start's fresh starts) compile at XLA's default.

Ctrl-C is handled as in a terminal even when the suite was started with SIGINT ignored.
"""

import os
import shutil
import signal
import tempfile

_CACHE_ENV = "EDAGAIT_TEST_COMPILE_CACHE"  # the session's cache directory, set by its first process
if _CACHE_ENV not in os.environ:
    os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="edagait-test-jax-cache-")
    _OWN_CACHE = os.environ[_CACHE_ENV]  # made here: removed here at the session's end
else:
    _OWN_CACHE = None
os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[_CACHE_ENV]
os.environ.pop("EDAGAIT_COMPILE_CACHE", None)  # the command line caches there too
os.environ.setdefault("EDAGAIT_TEST_XLA_FLAGS", "--xla_backend_optimization_level=0")
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = " ".join(
        f for f in (os.environ.get("XLA_FLAGS", ""), os.environ["EDAGAIT_TEST_XLA_FLAGS"]) if f)

from edagait_jax import device  # noqa: E402  (after the environment: JAX reads it once)

device.enable_compile_cache(os.environ[_CACHE_ENV])


def pytest_unconfigure(config):
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)

# The robustness check that ends every run replays the gait on 200 robots (about 8 s on two
# cores); the suite's many small runs check on 4 (the same code), tests of the check itself
# name their size with --check.
os.environ.setdefault("EDAGAIT_CHECK_ROBOTS", "4")

# A shell that starts the suite in the background (``pytest &`` in a script) leaves SIGINT
# ignored, and Python then installs no KeyboardInterrupt handler, in this process or in the
# subprocesses it starts (an ignored signal is inherited across exec). The Ctrl-C tests need the
# usual handling: restore it (a Python handler is reset to the default at exec).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
