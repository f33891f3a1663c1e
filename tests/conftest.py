"""Test-session settings shared by every test file.

The command line turns on JAX's persistent compilation cache by default (under the user's cache
directory). Tests that run the command line in-process or in subprocesses should neither write to
the user's cache nor depend on what an earlier run left there, so the cache is off for the test
session unless a test asks for it (tests/test_start.py builds its own environment for that).
Ctrl-C is handled as in a terminal even when the suite was started with SIGINT ignored.
"""

import os
import signal

os.environ.setdefault("EDAGAIT_COMPILE_CACHE", "0")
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
