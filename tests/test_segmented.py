"""The segmented MJX evaluation (edagait_jax/sim/segmented.py) against the lockstep one.

Laws checked: a gait that never falls is simulated step for step as in the lockstep rollout (its
samples are bit-identical), so its cost and metrics are the same (to the float32 rounding of
sums that XLA may order differently in the two programs); a gait dropped after it fell keeps its
exact fall time (``fall``, ``steps_walked``) and an infeasible cost; the batch only shrinks.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax import BipedProblem
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.sim.segmented import SegmentedMjxSimulator, segment_bounds
from edagait_jax.sim.trajectory import make_trajectory_fn

GAIT = dataclasses.replace(GaitConfig(), num_steps=2)  # 2 steps keep the compile short


@pytest.fixture(scope="module")
def pair():
    """The lockstep samples of 24 gaits (one MJX program), their metrics and costs by the
    problem's own per-gait metrics (a small program over the samples), and the segmented
    evaluation and samples of the same gaits (its segment programs, shared by both calls). The
    reference of eq. 12 is the native nominal gait's, the same for both: the costs compare
    the two simulations, not two references."""
    ref = BipedProblem(backend="mujoco", gait=GAIT).ensure_reference()
    lock = BipedProblem(backend="mjx", gait=GAIT, reference=ref)
    seg = BipedProblem(backend="mjx", gait=GAIT, segments=2, reference=ref)
    seg.simulator.buckets = (1.0, 0.5)  # two compiled batch sizes
    x0 = np.asarray(lock.nominal())
    rng = np.random.default_rng(3)
    # sigma 0.06 rad: about half of these gaits fall within two steps
    x = jnp.asarray(x0 + 0.06 * rng.standard_normal((24, x0.size)), jnp.float32)
    s_lock = lock.simulator.simulate(x)
    to_traj = make_trajectory_fn(lock.spec, load_model(lock.spec))
    m_lock = jax.jit(jax.vmap(lambda d, smp: lock.gait_metrics(d, to_traj(smp))))(x, s_lock)
    f_lock, _ = lock.cost(m_lock)
    f_seg, m_seg = seg.evaluate(x)
    counts = list(seg.simulator.last_counts)
    s_seg = seg.simulator.simulate(x)
    m_seg = {k: v for k, v in m_seg.items() if k in m_lock}
    return (np.asarray(f_lock), {k: np.asarray(v) for k, v in m_lock.items()},
            np.asarray(f_seg), {k: np.asarray(v) for k, v in m_seg.items()}, counts,
            s_lock, s_seg)


def test_gaits_that_never_fall_are_simulated_bit_for_bit_as_in_lockstep(pair):
    _, m_lock, _, _, _, s_lock, s_seg = pair
    walks = m_lock["fall"] == 0
    assert 3 <= walks.sum() <= len(walks) - 3, "the sample should hold walkers and fallers"
    for name in ("time", "qpos", "qvel", "qacc", "sensordata"):
        np.testing.assert_array_equal(np.asarray(getattr(s_seg, name))[walks],
                                      np.asarray(getattr(s_lock, name))[walks], err_msg=name)


def test_gaits_that_never_fall_get_the_same_costs_and_metrics(pair):
    f_lock, m_lock, f_seg, m_seg = pair[:4]
    walks = m_lock["fall"] == 0
    np.testing.assert_array_equal(f_seg[walks] >= INFEASIBLE, f_lock[walks] >= INFEASIBLE)
    # Same samples, same metric code, compiled in another program: float32 rounding of sums.
    np.testing.assert_allclose(f_seg[walks], f_lock[walks], rtol=2e-6)
    for k in m_lock:
        np.testing.assert_allclose(m_seg[k][walks], m_lock[k][walks], rtol=2e-6, atol=1e-8,
                                   err_msg=k)


def test_fallen_gaits_keep_their_fall_time_and_stay_infeasible(pair):
    f_lock, m_lock, f_seg, m_seg, counts = pair[:5]
    fell = m_lock["fall"] > 0
    np.testing.assert_array_equal(m_seg["fall"], m_lock["fall"])
    np.testing.assert_array_equal(m_seg["steps_walked"], m_lock["steps_walked"])
    assert np.all(f_seg[fell] >= INFEASIBLE) and np.all(f_lock[fell] >= INFEASIBLE)
    # Gaits that fell in the first segment were dropped: the second segment simulated fewer.
    fell_in_first = int(np.sum(m_lock["steps_walked"] == 0))
    assert counts[0] == 24 and counts[1] == 24 - fell_in_first
    assert fell_in_first >= 1


def test_segment_bounds_cover_the_horizon_in_order():
    assert segment_bounds(10, 3) == [(0, 4), (4, 7), (7, 10)]
    assert segment_bounds(4, 4) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    with pytest.raises(ValueError, match="segments"):
        segment_bounds(4, 5)
    with pytest.raises(ValueError, match="segments"):
        BipedProblem(backend="mjx", gait=GAIT, segments=0)


def test_bad_buckets_are_refused():
    with pytest.raises(ValueError, match="buckets"):
        SegmentedMjxSimulator(BipedProblem().spec, GAIT, lambda q, h: False, buckets=(0.5,))
