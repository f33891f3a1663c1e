"""Numerical precision of the MJX evaluation, scoped to it (never a global JAX setting).

``precision`` is one of :data:`PRECISIONS`:

* ``"highest"`` (default): float32 with full-precision matmuls. The MJX rollout is traced under
  ``jax.default_matmul_precision("highest")``, so every ``dot_general`` of the rollout carries
  ``precision = [HIGHEST, HIGHEST]``: on Ampere/Hopper GPUs no TF32; on CPUs this is what XLA
  does anyway.
* ``"default"``: float32 at JAX's default matmul precision (``DEFAULT``: TF32 on Ampere/Hopper
  GPUs, the faster and less faithful setting; the same as ``"highest"`` on a CPU).
* ``"float64"``: the MJX model, data and rollout in double precision, like native MuJoCo.
  JAX cannot switch 64-bit types inside a traced function, so the scope is the *call*: the model
  is put on the device and the jitted evaluation is called under ``jax.enable_x64(True)``
  (:func:`x64_scope`), which leaves ``jax_enable_x64`` as it was afterwards. A float64 rollout
  traced outside that scope raises :class:`PrecisionError`.

The matmul scope is entered inside the traced function (:func:`matmul_scope`): it sets the
precision of the operations traced in it and nothing else (a ``with`` around a traced body
affects what is traced within, and the config value is restored on exit).

MuJoCo Warp (``BipedSpec.mjx_impl = "warp"``) simulates in float32 whatever the option, but its
FFI needs JAX's 64-bit *integers*: every MuJoCo Warp call passes the model's static scalars as
operands of ``jax.ffi.ffi_call``, and some do not fit an int32 (the sensor-type bitmasks
``sensor_plain_types`` / ``sensor_maybe_plain_types``: the biped's actuator-force and contact
sensors, ``mjSENS_ACTUATORFRC`` = 15 and ``mjSENS_CONTACT`` = 42, make 2^15 + 2^42 =
4398046543872). With ``jax_enable_x64`` off, JAX makes each such Python int an int32 and raises
``OverflowError: Python int 4398046543872 too large to convert to int32`` (mujoco-mjx 4.2.0,
warp-lang 1.20.0). So the Warp evaluation is called under ``jax.enable_x64(True)``, as the
float64 one is (:func:`x64_scope` with ``impl="warp"``; ``jax_enable_x64`` is as it was
afterwards), and only the Warp physics is traced with 64-bit types: the scan of
``MjxParts.advance`` re-enters :func:`x64_scope` (MuJoCo Warp's step is a
``jax.custom_batching`` rule, traced when that scan is vmapped, so the scope is the scan, not
the ``mjx.step`` call), while the code around it (servo targets, records, trajectory, eq. 12) is
traced inside :func:`default_dtypes_scope`, with 64-bit types off again. Without that, the numpy
constants of that code (joint limits, spline matrices, link masses) would be float64 in x64
mode and promote it to float64. The model and data are put on the device outside the scopes
(float32, as MuJoCo Warp requires). The traced Warp evaluation holds no float64 value
(``tests/test_warp.py``): its numerics are float32 MJX-JAX's, with Warp's physics.

The native backend simulates in float64 C code and ignores the option. The servo-target spline
(shared by both backends) always runs at ``"highest"``: two tiny matmuls, so that the gait a
decision vector means does not depend on the device.
"""

from __future__ import annotations

import contextlib

import jax

PRECISIONS = ("auto", "highest", "default", "float64")


def resolve_precision(precision: str, impl: str = "jax") -> str:
    """``"auto"`` -> ``"float64"`` on a GPU (or any non-CPU default device), ``"highest"`` on a
    CPU: on each, the setting measured to rank gaits like native MuJoCo (docs/gpu.md). Other
    values are returned unchanged.

    ``impl="warp"`` (``BipedSpec.mjx_impl``): MuJoCo Warp simulates in float32 only, so
    ``"auto"`` is ``"highest"`` (the matmul precision of the JAX code around the physics) and
    ``"float64"`` raises :class:`PrecisionError`."""
    check_precision(precision)
    if impl == "warp":
        if precision == "float64":
            raise PrecisionError(
                "precision='float64' is not available with spec.mjx_impl='warp': MuJoCo Warp "
                "simulates in float32 (use precision 'auto', 'highest' or 'default', or "
                "spec.mjx_impl='jax' for float64)")
        return "highest" if precision == "auto" else precision
    if precision != "auto":
        return precision
    return "highest" if jax.default_backend() == "cpu" else "float64"


class PrecisionError(ValueError):
    """An unknown precision, or a float64 rollout traced without 64-bit types enabled."""


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise PrecisionError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision


def matmul_precision(precision: str) -> str:
    """The ``jax.default_matmul_precision`` value of a precision option."""
    return "default" if resolve_precision(precision) == "default" else "highest"


def matmul_scope(precision: str):
    """Context for tracing: the matmul precision of ``precision`` for the ops traced within."""
    return jax.default_matmul_precision(matmul_precision(precision))


def _x64(flag: bool):
    # jax.enable_x64 (a config context manager) on jax >= 0.4.3x; jax.experimental before.
    ctx = getattr(jax, "enable_x64", None)
    if ctx is None:  # pragma: no cover - older jax
        from jax.experimental import enable_x64 as ctx
    return ctx(flag)


def _enable_x64():
    return _x64(True)


def needs_x64(precision: str, impl: str = "jax") -> bool:
    """Whether an MJX evaluation of ``precision`` and ``impl`` (``BipedSpec.mjx_impl``) must be
    traced and called with JAX's 64-bit types: a float64 evaluation, and every MuJoCo Warp one
    (its FFI's int64 scalars, module docstring; Warp's numerics stay float32)."""
    if impl == "warp":
        return True
    return resolve_precision(precision, impl) == "float64"


def x64_scope(precision: str, impl: str = "jax"):
    """Context for building and calling an MJX evaluation that needs 64-bit types
    (:func:`needs_x64`: float64, or MuJoCo Warp with ``impl="warp"``); a no-op for the float32
    options of the JAX implementation. ``jax_enable_x64`` is as it was after the block."""
    if needs_x64(precision, impl):
        return _enable_x64()
    return contextlib.nullcontext()


def default_dtypes_scope(impl: str = "jax"):
    """Context for tracing the JAX code around MuJoCo Warp's physics (``impl="warp"``) inside
    the x64 scope of its call: 64-bit types off again, so that the servo targets, records,
    trajectory and eq. 12 are traced with JAX's default dtypes (float32) as they are for
    float32 MJX-JAX, instead of promoting to float64 wherever they meet a numpy constant. The
    Warp physics (``MjxParts.advance``) re-enters :func:`x64_scope` for its FFI. A no-op for
    the JAX implementation (its float64 evaluation is float64 throughout)."""
    return _x64(False) if impl == "warp" else contextlib.nullcontext()


def x64_enabled() -> bool:
    return bool(jax.config.jax_enable_x64)


def require_x64(precision: str) -> None:
    """Raise at trace time when a float64 rollout is traced with 64-bit types disabled. (A
    MuJoCo Warp rollout needs no such check: its physics enables 64-bit types itself.)"""
    if precision == "float64" and not x64_enabled():
        raise PrecisionError(
            "precision='float64': the MJX rollout must be traced and called under "
            "jax.enable_x64(True) (BipedProblem.evaluate / raw_metrics do this; wrap your own "
            "jit of trajectory_fn() or metrics_fn() in edagait_jax.sim.precision.x64_scope)")
