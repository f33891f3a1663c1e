"""MuJoCo Warp behind the MJX API (``BipedSpec.mjx_impl = "warp"``, the optional extra ``[warp]``).

Laws checked without warp-lang: the option is validated; Warp is float32 only ("auto" means
"highest", "float64" is refused in one line); the buffer sizes of :func:`warp_capacity` are the
biped's hand count (4 contact spheres on the floor, one contact each; 4 pyramidal rows per
contact of condim 3, one row per limited joint); without warp-lang, asking for Warp says what to
install. With warp-lang (Warp's CPU backend here): the same gaits give native MuJoCo's metrics
to float32 rounding (both simulate one MJCF model with the same solver settings), two
evaluations are bit-identical, and a batched-model (robust) evaluation gives every robot native
MuJoCo's metrics on that robot.
"""

import importlib.util

import numpy as np
import pytest

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.problem import BipedProblem
from edagait_jax.sim import mjx as sim_mjx
from edagait_jax.sim.precision import PrecisionError, resolve_precision

HAS_WARP = importlib.util.find_spec("warp") is not None
WARP_SPEC = BipedSpec(mjx_impl="warp")
GAIT = GaitConfig(num_steps=2)


def test_impl_is_validated():
    with pytest.raises(ValueError, match="mjx_impl must be one of"):
        BipedSpec(mjx_impl="cuda")


def test_warp_is_float32_only():
    assert resolve_precision("auto", "warp") == "highest"
    assert resolve_precision("default", "warp") == "default"
    with pytest.raises(PrecisionError, match="float32"):
        resolve_precision("float64", "warp")
    with pytest.raises(PrecisionError, match="float32"):
        BipedProblem(spec=WARP_SPEC, gait=GAIT, backend="mjx", precision="float64")


def test_warp_capacity_is_the_hand_count():
    contacts, rows = sim_mjx.warp_capacity(load_model(BipedSpec()))
    # heel and toe spheres of both feet against the floor plane: 1 contact each
    assert contacts == 4
    # pyramidal cone, condim 3: 2 (3 - 1) = 4 rows a contact; 6 limited joints (hips, knees,
    # ankles): 1 row each
    assert rows == 4 * 4 + 6
    assert sim_mjx.warp_capacity(load_model(BipedSpec(joint_limits=False))) == (4, 16)


def test_warp_needs_a_chunk_size_and_one_lockstep_program():
    if not HAS_WARP:
        pytest.skip("warp-lang not installed")
    with pytest.raises(ValueError, match="chunk_size"):
        BipedProblem(spec=WARP_SPEC, gait=GAIT, backend="mjx", chunk_size=None)
    with pytest.raises(ValueError, match="segmented"):
        BipedProblem(spec=WARP_SPEC, gait=GAIT, backend="mjx", segments=2)


@pytest.mark.skipif(HAS_WARP, reason="warp-lang installed: its absence cannot be checked")
def test_without_warp_lang_the_error_says_what_to_install():
    with pytest.raises(ModuleNotFoundError, match=r"edagait_jax\[warp\]"):
        BipedProblem(spec=WARP_SPEC, gait=GAIT, backend="mjx", chunk_size=8)


@pytest.fixture(scope="module")
def problems():
    pytest.importorskip("warp")
    nat = BipedProblem(gait=GAIT, backend="mujoco")
    ref = nat.ensure_reference()
    warp = BipedProblem(spec=WARP_SPEC, gait=GAIT, backend="mjx", reference=ref, chunk_size=8)
    x = np.asarray(nat.nominal(), np.float32)[None] + np.float32(0.02) * np.random.default_rng(
        3).standard_normal((4, nat.num_dims)).astype(np.float32)
    x[0] = nat.nominal()
    x = np.clip(x, nat.lower, nat.upper).astype(np.float32)
    return nat, warp, x


def test_warp_metrics_are_native_to_float32_rounding(problems):
    nat, warp, x = problems
    n = nat.raw_metrics(x)
    w = warp.raw_metrics(x)
    # the same falls and constraint verdicts
    np.testing.assert_array_equal(np.asarray(w["fall"]), np.asarray(n["fall"]))
    np.testing.assert_array_equal(np.asarray(w["violation"]) > 0, np.asarray(n["violation"]) > 0)
    # the nominal gait's eq. 12 terms: float32 physics over 2 steps, within 1 %
    for key in ("zmp_dev", "torque"):
        np.testing.assert_allclose(float(w[key][0]), float(n[key][0]), rtol=1e-2)


def test_warp_repeats_bit_for_bit(problems):
    _, warp, x = problems
    a = warp.raw_metrics(x)
    b = warp.raw_metrics(x)
    for key in a:
        np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


def test_warp_batched_models_are_native_per_robot(problems):
    from edagait_jax import robots as rb
    from edagait_jax import robust

    nat, warp, x = problems
    ps = rb.sample(nat.spec, rb.Perturbations(), 2, seed=0)
    w = robust.RobustProblem(warp, ps).raw_metrics_per_model(x[:2])
    n = robust.RobustProblem(nat, ps).raw_metrics_per_model(x[:2])
    assert np.asarray(w["zmp_dev"]).shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(w["fall"]), np.asarray(n["fall"]))
    # robots differ from each other far more than Warp from native on one robot
    np.testing.assert_allclose(np.asarray(w["torque"]), np.asarray(n["torque"]), rtol=2e-2)
    spread = np.ptp(np.asarray(n["torque"]), axis=1)
    assert np.all(spread > 5 * np.max(np.abs(np.asarray(w["torque"]) - np.asarray(n["torque"]))))
