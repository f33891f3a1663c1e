"""MJX's body-tree sums in a fixed order (BipedSpec.mjx_fixed_order_sums, the GPU default).

Laws checked: a segment sum is the sum of each segment's rows (hand-computed, and JAX's own
``segment_sum``); with the option on, the MJX step traces no scatter-add for the kinematic tree
(the source of run-to-run differences on a GPU: floating-point atomics); the rollout it gives is
MJX's own to float32 rounding (the same physics), and repeated evaluations are bit-identical.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.problem import BipedProblem
from edagait_jax.sim import mjx as sim_mjx


def test_static_segment_sum_by_hand_and_against_jax():
    data = jnp.asarray([[1.0, 2.0], [10.0, 20.0], [100.0, 200.0], [1000.0, 2000.0]])
    ids = np.array([2, 0, 2, 0])
    out = sim_mjx.static_segment_sum(data, ids, 3)
    np.testing.assert_array_equal(np.asarray(out), [[1010.0, 2020.0], [0.0, 0.0],
                                                    [101.0, 202.0]])
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((7, 3, 2)), jnp.float32)
    ids = rng.integers(0, 4, 7)
    got = jax.vmap(lambda v: sim_mjx.static_segment_sum(v, ids, 5))(jnp.stack([x, 2 * x]))
    want = jax.vmap(lambda v: jax.ops.segment_sum(v, jnp.asarray(ids), 5))(jnp.stack([x, 2 * x]))
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6, atol=1e-6)
    # traced ids go to JAX's own
    traced = jax.jit(lambda v, i: sim_mjx.static_segment_sum(v, i, 5))(x, jnp.asarray(ids))
    np.testing.assert_allclose(np.asarray(traced), np.asarray(want[0]), rtol=1e-6, atol=1e-6)


def test_fixed_order_sums_restores_segment_sum():
    before = jax.ops.segment_sum
    with sim_mjx.fixed_order_sums():
        assert jax.ops.segment_sum is sim_mjx.static_segment_sum
        with pytest.raises(RuntimeError):
            with sim_mjx.fixed_order_sums(False):
                assert jax.ops.segment_sum is sim_mjx.static_segment_sum
                raise RuntimeError
    assert jax.ops.segment_sum is before


def _scatter_adds(spec):
    parts = sim_mjx.make_mjx_parts(spec, GaitConfig(num_steps=1))
    decision = jnp.zeros(18)

    def one(dec):
        d, ctrl = parts.start(dec)
        return parts.advance(d, ctrl[:1])[0].qpos

    text = str(jax.make_jaxpr(one)(decision))
    return text.count("scatter-add") + text.count("scatter_add")


def test_the_mjx_step_traces_fewer_scatter_adds():
    fixed = _scatter_adds(BipedSpec(mjx_fixed_order_sums=True))
    scatter = _scatter_adds(BipedSpec(mjx_fixed_order_sums=False))
    assert scatter > fixed  # the body-tree sums are gone; what is left is not ours to change


def test_same_physics_as_mjx_scatter_sums_and_repeatable():
    """Float32 (CPU): states, accelerations and sensors of a one-step rollout agree to 1e-4 of
    each record's scale (the sums only change the order of float32 additions, which the
    constraint solver amplifies a little in the accelerations: measured 3e-5 of scale)."""
    gait = GaitConfig(num_steps=1)
    nominal = BipedProblem(backend="mujoco", gait=gait).nominal()
    x = np.stack([nominal, nominal + 0.01]).astype(np.float32)
    out = {}
    for flag in (True, False):
        sim = sim_mjx.MjxSimulator(dataclasses.replace(BipedSpec(), mjx_fixed_order_sums=flag),
                                   gait, chunk_size=None)
        out[flag] = sim.simulate(x)
        if flag:
            again = sim.simulate(x)
            for u, v in zip(jax.tree.leaves(out[flag]), jax.tree.leaves(again), strict=True):
                np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
    for u, v in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False]), strict=True):
        u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
        assert np.max(np.abs(u - v)) <= 1e-4 * max(1.0, np.max(np.abs(v)))


def test_the_option_is_checked():
    with pytest.raises(ValueError, match="mjx_fixed_order_sums"):
        BipedSpec(mjx_fixed_order_sums="yes")
