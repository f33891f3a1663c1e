"""Test-session settings shared by every test file.

The command line turns on JAX's persistent compilation cache by default (under the user's cache
directory). Tests that run the command line in-process or in subprocesses should neither write to
the user's cache nor depend on what an earlier run left there, so the cache is off for the test
session unless a test asks for it (tests/test_start.py builds its own environment for that).
"""

import os

os.environ.setdefault("EDAGAIT_COMPILE_CACHE", "0")
