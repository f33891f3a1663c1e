"""Process-level settings of JAX: deterministic GPU kernels, the persistent compilation cache,
and what a run records.

XLA reads ``XLA_FLAGS`` once, when JAX initializes its backends (the first device use: creating
an array, a jit call, ``jax.devices()``). Deterministic mode therefore has to be requested before
that, which is what :func:`enable_deterministic` checks:

>>> from edagait_jax import device
>>> device.enable_deterministic()       # before any JAX computation
>>> problem = BipedProblem(backend="mjx")

With ``--xla_gpu_deterministic_ops=true`` XLA:GPU rewrites scatter operations into a
deterministic form (no floating-point atomics) and autotunes only among deterministic kernels,
taking the first valid one rather than the fastest measured; MJX results are then bit-identical
between runs (see docs/reliability.md for what was measured, and its cost). On CPUs XLA is
deterministic without it, and the flag changes nothing.

JAX's persistent compilation cache keeps compiled programs on disk, so that a second process
running the same programs loads them instead of compiling them again (on a 2-core CPU the
start of ``edagait optimize`` goes from about 10 s to about 5 s; docs/cli.md). The command line
turns it on (:func:`enable_compile_cache`, in :func:`default_compile_cache_dir` unless
``JAX_COMPILATION_CACHE_DIR`` names another); the library never changes JAX's configuration
by itself, so a program asks for it:

>>> device.enable_compile_cache()       # before the first compilation
PosixPath('/home/me/.cache/edagait_jax/jax')
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Mapping, MutableMapping
from pathlib import Path

DETERMINISTIC_FLAG_NAME = "xla_gpu_deterministic_ops"
DETERMINISTIC_FLAG = f"--{DETERMINISTIC_FLAG_NAME}=true"
_TRUE = ("true", "1", "yes", "")


class DeterminismError(RuntimeError):
    """Deterministic mode asked for after JAX's GPU backend was initialized without it."""


def xla_flag(name: str, flags: str | None = None) -> str | None:
    """The value of ``--name`` in ``flags`` (default: ``$XLA_FLAGS``): the last one given,
    ``""`` for a bare ``--name``, ``None`` when absent."""
    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    value = None
    for token in shlex.split(flags):
        key, eq, val = token.lstrip("-").partition("=")
        if token.startswith("--") and key == name:
            value = val if eq else ""
    return value


def deterministic_requested(flags: str | None = None) -> bool:
    """Whether ``flags`` (default: ``$XLA_FLAGS``) turn deterministic GPU ops on."""
    value = xla_flag(DETERMINISTIC_FLAG_NAME, flags)
    return value is not None and value.strip().lower() in _TRUE


def with_deterministic_flag(flags: str | None) -> str:
    """``flags`` with deterministic GPU ops turned on (unchanged if they already are; appended
    otherwise, so that it also overrides an earlier ``=false``: XLA keeps the last value)."""
    flags = (flags or "").strip()
    if deterministic_requested(flags):
        return flags
    return f"{flags} {DETERMINISTIC_FLAG}".strip()


def initialized_platforms() -> list[str] | None:
    """Platforms of JAX's initialized backends (``["cpu", "cuda"]``), ``[]`` when none is
    initialized yet, ``None`` if this JAX version does not tell."""
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover
        return None
    done = getattr(xla_bridge, "backends_are_initialized", None)
    if done is None:  # pragma: no cover - other jax versions
        return None
    if not done():
        return []
    return sorted(xla_bridge.backends())


def enable_deterministic(environ: MutableMapping[str, str] | None = None,
                         platforms: list[str] | None = None) -> str:
    """Turn on deterministic GPU kernels for this process; returns the new ``XLA_FLAGS``.

    Appends ``--xla_gpu_deterministic_ops=true`` to ``XLA_FLAGS`` (keeping the other flags), to
    take effect when JAX initializes its backends. Idempotent.

    Args:
      environ: the environment to change (default ``os.environ``).
      platforms: the initialized backends' platforms (default: asked from JAX; for tests).

    Raises:
      DeterminismError: JAX has already initialized a non-CPU backend without the flag: XLA
        has read its flags, so asking now would silently change nothing. (With only the CPU
        backend initialized the flag is recorded and no error raised: XLA on a CPU is
        deterministic anyway.)
    """
    env = os.environ if environ is None else environ
    flags = env.get("XLA_FLAGS", "")
    if deterministic_requested(flags):
        return flags
    platforms = initialized_platforms() if platforms is None else platforms
    accelerators = [p for p in (platforms or []) if p != "cpu"]
    if accelerators:
        raise DeterminismError(
            f"deterministic mode must be chosen before JAX initializes its "
            f"{'/'.join(accelerators)} backend (XLA reads XLA_FLAGS once); set "
            f"XLA_FLAGS='{with_deterministic_flag(flags)}' before starting Python, or call "
            f"edagait_jax.device.enable_deterministic() before any JAX computation")
    env["XLA_FLAGS"] = with_deterministic_flag(flags)
    return env["XLA_FLAGS"]


# ----------------------------------------------------------------------------------------------
# The persistent compilation cache.

COMPILE_CACHE_ENV = "EDAGAIT_COMPILE_CACHE"  # "0" (or false, no, off): the CLI caches nothing
JAX_CACHE_DIR_ENV = "JAX_COMPILATION_CACHE_DIR"  # a user's own cache directory, read by JAX
_OFF = ("0", "false", "no", "off")
# JAX caches only programs that took >= 1 s to compile by default; most of ours take 0.05-1 s on
# a CPU (51 programs in a run of the native backend), and together they are most of the start.
_THRESHOLDS = {
    "jax_persistent_cache_min_compile_time_secs": ("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                                                   0.0),
    "jax_persistent_cache_min_entry_size_bytes": ("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
                                                  -1),
}


def default_compile_cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """``$XDG_CACHE_HOME/edagait_jax/jax``, or ``~/.cache/edagait_jax/jax`` without it."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "edagait_jax" / "jax"


def compile_cache_dir(environ: Mapping[str, str] | None = None, *,
                      enabled: bool = True) -> Path | None:
    """The directory the command line caches compiled programs in, or None for none.

    None when ``enabled`` is False (``--no-compile-cache``) or ``EDAGAIT_COMPILE_CACHE`` is
    ``0``/``false``/``no``/``off``; else ``$JAX_COMPILATION_CACHE_DIR`` when set (the user's own
    cache), else :func:`default_compile_cache_dir`.
    """
    env = os.environ if environ is None else environ
    if not enabled or env.get(COMPILE_CACHE_ENV, "").strip().lower() in _OFF:
        return None
    own = env.get(JAX_CACHE_DIR_ENV, "").strip()
    return Path(own) if own else default_compile_cache_dir(env)


def enable_compile_cache(path: str | os.PathLike | None = None) -> Path:
    """Turns on JAX's persistent compilation cache for this process; returns its directory.

    Call it before the first compilation (a program compiled before is not written). Sets
    ``jax_compilation_cache_dir`` and lowers JAX's thresholds so that every program is cached
    (``jax_persistent_cache_min_compile_time_secs = 0``,
    ``jax_persistent_cache_min_entry_size_bytes = -1``), except a threshold the environment
    sets (``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS``, ...). JAX creates the directory when
    it writes the first entry. The cache is trusted code: do not point it at a directory others
    can write to.

    Args:
      path: the directory; default ``$JAX_COMPILATION_CACHE_DIR`` (as JAX read it) or else
        :func:`default_compile_cache_dir`.
    """
    import jax

    path = Path(path or jax.config.jax_compilation_cache_dir or default_compile_cache_dir())
    path = path.expanduser()
    for name, (env_name, value) in _THRESHOLDS.items():
        if env_name not in os.environ:
            jax.config.update(name, value)
    if jax.config.jax_compilation_cache_dir != str(path):
        jax.config.update("jax_compilation_cache_dir", str(path))
        try:  # a cache already opened on another directory is reopened on this one
            from jax._src import compilation_cache

            if compilation_cache.is_initialized():
                compilation_cache.reset_cache()
        except (ImportError, AttributeError):  # pragma: no cover - other jax versions
            pass
    return path


def disable_compile_cache() -> None:
    """Turns JAX's persistent compilation cache off for this process (``jax_enable_compilation_
    cache = False``), also where ``JAX_COMPILATION_CACHE_DIR`` would turn it on: every program is
    compiled afresh and nothing is written. Before the first compilation."""
    import jax

    jax.config.update("jax_enable_compilation_cache", False)


def device_string() -> str:
    """``"gpu:0 NVIDIA H100 80GB HBM3"``: platform, id and kind of JAX's first device."""
    import jax

    d = jax.devices()[0]
    return f"{d.platform}:{d.id} {getattr(d, 'device_kind', '')}".strip()


def numerics_record(precision: str | None = None) -> dict:
    """What a run's ``config.json`` records about the numerics of this process."""
    import jax

    return {
        "precision": precision,
        "deterministic_ops": deterministic_requested(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "device": device_string(),
        "jax_version": jax.__version__,
        "jax_default_matmul_precision": jax.config.jax_default_matmul_precision,
        "jax_enable_x64": bool(jax.config.jax_enable_x64),
        "compilation_cache_dir": (jax.config.jax_compilation_cache_dir
                                  if jax.config.jax_enable_compilation_cache else None),
    }
