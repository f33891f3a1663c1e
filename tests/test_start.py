"""Start-up of the command line: JAX's persistent compilation cache (edagait_jax.device, cli).

The real check runs ``edagait optimize`` (its ``main``) twice in fresh processes on a tiny run
and counts JAX's own cache events (``jax.monitoring``): a process compiles nothing that an
earlier one with the same cache directory compiled. Counting hits, not timing starts, keeps the
test from passing or failing by the load of the machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from edagait_jax import cli, device

REPO = Path(__file__).resolve().parents[1]

COUNTING_MAIN = """
import collections, json, sys
import jax.monitoring
events = collections.Counter()
jax.monitoring.register_event_listener(lambda name, **kw: events.update([name]))
from edagait_jax.cli import main
status = main(sys.argv[1:])
prefix = "/jax/compilation_cache/"
print("CACHE_EVENTS " + json.dumps({k[len(prefix):]: v for k, v in events.items()
                                   if k.startswith(prefix)}))
sys.exit(status)
"""
TINY = ["--generations", "2", "--population", "8", "--backend", "mujoco", "--no-figures",
        "--no-progress", "--set", "gait.num_steps=1"]


def test_where_the_cache_goes():
    """The command line caches in $JAX_COMPILATION_CACHE_DIR when set, else under
    $XDG_CACHE_HOME (or ~/.cache) in edagait_jax/jax; --no-compile-cache or
    EDAGAIT_COMPILE_CACHE=0 (false, no, off) turns it off; every command that compiles takes
    the option, benchmark (which measures compile times) does not."""
    home = os.path.expanduser("~")
    assert device.compile_cache_dir({}) == Path(home, ".cache", "edagait_jax", "jax")
    assert device.compile_cache_dir({"XDG_CACHE_HOME": "/x"}) == Path("/x/edagait_jax/jax")
    assert device.compile_cache_dir({"XDG_CACHE_HOME": "/x",
                                     "JAX_COMPILATION_CACHE_DIR": "/mine"}) == Path("/mine")
    for off in ("0", "false", "No", " off "):
        assert device.compile_cache_dir({"EDAGAIT_COMPILE_CACHE": off,
                                         "JAX_COMPILATION_CACHE_DIR": "/mine"}) is None
    assert device.compile_cache_dir({"EDAGAIT_COMPILE_CACHE": "1"}) is not None
    assert device.compile_cache_dir({}, enabled=False) is None
    parser = cli.build_parser()
    for argv in (["optimize"], ["resume", "r"], ["evaluate", "--nominal"], ["sweep"],
                 ["render", "g.json"]):
        assert parser.parse_args([*argv, "--no-compile-cache"]).no_compile_cache is True
        assert parser.parse_args(argv).no_compile_cache is False
    with pytest.raises(cli.UsageError):
        parser.parse_args(["benchmark", "--no-compile-cache"])


def _start(argv: list[str], **env: str) -> dict[str, int]:
    """``edagait ARGV`` in a fresh process; JAX's cache events."""
    environ = {k: v for k, v in os.environ.items()
               if k not in ("JAX_COMPILATION_CACHE_DIR", "EDAGAIT_COMPILE_CACHE", "XLA_FLAGS")
               and not k.startswith("JAX_PERSISTENT_CACHE")}
    environ.update(PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu", **env)
    proc = subprocess.run(
        [sys.executable, "-c", COUNTING_MAIN, *argv], capture_output=True, text=True,
        env=environ, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (line,) = [x for x in proc.stdout.splitlines() if x.startswith("CACHE_EVENTS ")]
    return json.loads(line.split(" ", 1)[1])


def _entries(path: Path) -> list[Path]:
    return [p for p in path.rglob("*") if p.is_file()] if path.exists() else []


def test_a_second_start_loads_what_the_first_compiled(tmp_path):
    """First start, fresh cache under $XDG_CACHE_HOME: every program compiled (no hit) and
    written there. Second start, that directory named by JAX_COMPILATION_CACHE_DIR and
    XDG_CACHE_HOME elsewhere: at least 90 % of the programs the first compiled are loaded
    (hits that can only come from the directory the user named), at most 10 % compiled again,
    nothing written under the other XDG_CACHE_HOME. (EDAGAIT_COMPILE_CACHE=0 turning the cache
    off, even one JAX_COMPILATION_CACHE_DIR names, is checked by the Ctrl-C test of
    test_reliability.py, whose processes run without a cache.)"""
    cache = tmp_path / "xdg" / "edagait_jax" / "jax"
    first = _start(["optimize", "--out", str(tmp_path / "a"), *TINY],
                   XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert first.get("cache_hits", 0) == 0 and first.get("cache_misses", 0) >= 10, first
    written = _entries(cache)
    assert written, "the first start wrote no cache entry"

    second = _start(["optimize", "--out", str(tmp_path / "b"), *TINY],
                    XDG_CACHE_HOME=str(tmp_path / "elsewhere"),
                    JAX_COMPILATION_CACHE_DIR=str(cache))
    misses = first["cache_misses"]
    assert second.get("cache_hits", 0) >= 0.9 * misses, (first, second)
    assert second.get("cache_misses", 0) <= 0.1 * misses, (first, second)
    assert not (tmp_path / "elsewhere").exists()
