"""The servo-target model of a perturbed robot in JAX: a first-order lag, then gear play.

The specification both backends follow is :func:`edagait_jax.robots.servo_targets` (numpy,
scipy's ``lfilter``, the native and the replay paths); this is the same recurrences as one
``lax.scan`` for MJX's batched robots, tested against it in float64
(``tests/test_robust.py``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["servo_filter"]


def servo_filter(ctrl, lag_a, backlash):
    """Servo targets ``ctrl [N, nu]`` as a lagging servo with gear play delivers them: first
    ``y_k = a u_k + (1 - a) y_{k-1}`` from ``y_0 = u_0`` (``a = lag_a [nu]``; 1 leaves the
    targets as they are, exactly), then the play operator ``z_k = clip(z_{k-1}, y_k - b/2,
    y_k + b/2)`` (``b = backlash [nu]``; 0: exactly ``y``). The same recurrences as
    :func:`edagait_jax.robots.servo_targets` (scipy's ``lfilter``), as one ``lax.scan``."""
    a = jnp.asarray(lag_a, ctrl.dtype)
    c = -(a - 1)  # lfilter's -a1, as scipy forms it
    h = jnp.asarray(backlash, ctrl.dtype) / 2

    def body(carry, u):
        y, z = carry
        y = a * u + c * y
        z = jnp.where(h > 0, jnp.minimum(jnp.maximum(z, y - h), y + h), y)
        return (y, z), z

    _, out = jax.lax.scan(body, (ctrl[0], ctrl[0]), ctrl[1:])
    return jnp.concatenate([ctrl[:1], out])
