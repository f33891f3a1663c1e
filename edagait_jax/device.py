"""Process-level numerics of the accelerator: deterministic GPU kernels, and what a run records.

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
"""

from __future__ import annotations

import os
import shlex
from collections.abc import MutableMapping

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
    }
