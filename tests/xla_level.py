"""The test session's XLA compile level (tests/conftest.py sets ``EDAGAIT_TEST_XLA_FLAGS``), for
the command lines that tests start with an environment of their own: results they compare bit
for bit with the session's come from programs built at the same level."""

import os


def xla_flags(*more: str) -> str:
    """The session's XLA flags, then ``more`` (e.g. a forced host device count)."""
    return " ".join(f for f in (os.environ.get("EDAGAIT_TEST_XLA_FLAGS", ""), *more) if f)
