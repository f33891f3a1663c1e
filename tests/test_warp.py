"""MuJoCo Warp behind the MJX API (``BipedSpec.mjx_impl = "warp"``, the optional extra ``[warp]``).

Laws checked without warp-lang: the option is validated; Warp is float32 only ("auto" means
"highest", "float64" is refused in one line); the buffer sizes of :func:`warp_capacity` are the
biped's hand count (4 contact spheres on the floor, one contact each; 4 pyramidal rows per
contact of condim 3, one row per limited joint); without warp-lang, asking for Warp says what to
install. MuJoCo Warp's FFI needs JAX's 64-bit integers (an int64 scalar of the model, see
:mod:`edagait_jax.sim.precision`): the scope ``x64_scope(precision, "warp")`` enables them and
restores JAX's flag afterwards, even on an error, and ``default_dtypes_scope("warp")`` turns
them off again; the Warp path puts its model outside both, traces its physics (every
``mjx.step``) in the first and the code around it in the second, and calls its evaluation in
the first (checked without warp-lang: ``_put_warp`` replaced by MJX-JAX's float32 model, and
``mjx.step`` recording the flag it is traced with), while the process keeps JAX's default
dtypes and the metrics stay float32. With warp-lang (Warp's CPU backend here): the same
gaits give native MuJoCo's metrics to float32 rounding (both simulate one MJCF model with the
same solver settings), two evaluations are bit-identical, a batched-model (robust) evaluation
gives every robot native MuJoCo's metrics on that robot, and the traced Warp evaluation holds
no float64 value.
"""

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.problem import BipedProblem
from edagait_jax.sim import mjx as sim_mjx
from edagait_jax.sim import precision as P
from edagait_jax.sim.precision import PrecisionError, resolve_precision

HAS_WARP = importlib.util.find_spec("warp") is not None
WARP_SPEC = BipedSpec(mjx_impl="warp")
GAIT = GaitConfig(num_steps=2)
GLOBAL_X64 = jax.config.jax_enable_x64  # the process's flag (off unless JAX_ENABLE_X64 is set)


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


def test_the_warp_scope_enables_64_bit_types_and_restores_the_flag():
    # Warp needs the x64 scope whatever its (float32) precision; MJX-JAX only for float64
    for prec in ("auto", "highest", "default"):
        assert P.needs_x64(prec, "warp")
        assert not P.needs_x64(prec if prec != "auto" else "highest")
    assert P.needs_x64("float64")
    with P.x64_scope("highest", "warp"):
        assert jax.config.jax_enable_x64
        assert jnp.asarray(4398046543872).dtype == jnp.int64  # Warp's FFI scalar fits
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    with P.x64_scope("highest"):  # float32 MJX-JAX: a no-op
        assert jax.config.jax_enable_x64 == GLOBAL_X64
    with pytest.raises(RuntimeError, match="inside"), P.x64_scope("auto", "warp"):
        raise RuntimeError("inside")
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    # the code around Warp's physics: default dtypes again inside the call's scope
    with P.x64_scope("highest", "warp"), P.default_dtypes_scope("warp"):
        assert not jax.config.jax_enable_x64
        assert jnp.asarray(np.zeros(2)).dtype == jnp.float32
        with P.x64_scope("highest", "warp"):  # Warp's physics, inside that
            assert jax.config.jax_enable_x64
        assert not jax.config.jax_enable_x64
    with P.default_dtypes_scope("jax"):  # a no-op for MJX-JAX
        assert jax.config.jax_enable_x64 == GLOBAL_X64
    assert jax.config.jax_enable_x64 == GLOBAL_X64


def _float_dtypes(tree) -> set[str]:
    return {str(np.asarray(v).dtype) for v in jax.tree.leaves(tree)
            if np.issubdtype(np.asarray(v).dtype, np.floating)}


# the stand-in's own warning: MJX-JAX's sensors in x64 mode (not code of this package)
@pytest.mark.filterwarnings("ignore:scatter inputs have incompatible types:FutureWarning")
def test_the_warp_path_traces_and_calls_in_the_x64_scope(monkeypatch):
    """The Warp path's own code without warp-lang: MuJoCo Warp's model replaced by MJX-JAX's
    (float32, put outside the scope as Warp's is), every ``mjx.step`` traced with 64-bit types
    on, the process's flag restored after each evaluation, and the code around the step
    (servo targets, records, trajectory, eq. 12) keeps the step's float32: the metrics have the
    dtypes of MJX-JAX's float32 evaluation."""
    put = []

    def fake_put_warp(mjm, device, worlds):
        put.append(bool(jax.config.jax_enable_x64))
        m = mjx.put_model(mjm, device=device)
        return m, mjx.make_data(m, device=device)

    traced, glue = [], []
    step = mjx.step
    controls = sim_mjx.make_controls_fn

    def recording_controls(spec, gait):  # the servo targets: traced around the physics
        fn = controls(spec, gait)

        def recorded(decision):
            glue.append(bool(jax.config.jax_enable_x64))
            return fn(decision)

        return recorded

    def recording_step(m, d):
        traced.append(bool(jax.config.jax_enable_x64))
        # MJX-JAX's step in x64 mode promotes a float32 model to float64 inside (MuJoCo Warp's
        # FFI returns the float32 it is given): back to the data's dtypes, as Warp's step
        return jax.tree.map(lambda new, old: new.astype(old.dtype), step(m, d), d)

    monkeypatch.setattr(sim_mjx, "_put_warp", fake_put_warp)
    monkeypatch.setattr(sim_mjx.mjx, "step", recording_step)
    monkeypatch.setattr(sim_mjx, "make_controls_fn", recording_controls)
    nat = BipedProblem(gait=GAIT, backend="mujoco")
    ref = nat.ensure_reference()
    warp = BipedProblem(spec=WARP_SPEC, gait=GAIT, backend="mjx", reference=ref, chunk_size=4)
    assert put == [GLOBAL_X64]  # the model and data: JAX's default dtypes
    assert traced and all(traced)  # _carried_leaves traced the step in the scope
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    x = np.tile(np.asarray(nat.nominal(), np.float32), (2, 1))
    traced.clear()
    m = warp.raw_metrics(x)
    assert traced and all(traced)  # the evaluation's physics: traced with 64-bit types
    assert glue and not any(glue)  # the code around it: JAX's default dtypes
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    jax_highest = BipedProblem(gait=GAIT, backend="mjx", reference=ref, chunk_size=4,
                               precision="highest")
    mj = jax_highest.raw_metrics(x)  # MJX-JAX float32 as shipped, outside any scope
    assert {k: str(np.asarray(v).dtype) for k, v in m.items()} == {
        k: str(np.asarray(v).dtype) for k, v in mj.items()}
    assert _float_dtypes(m) <= {"float32"}
    assert _float_dtypes(warp.simulator.simulate(x)) == {"float32"}
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    np.testing.assert_array_equal(np.asarray(m["fall"]), np.asarray(mj["fall"]))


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


def test_warp_evaluation_is_float32_and_leaves_jax_flag_alone(problems):
    """No environment variable: Warp's evaluation runs with JAX's flag as the process has it,
    enables 64-bit types only inside its call, and its traced program holds no float64 (the
    numpy constants of the objective would be float64 in x64 mode, were it traced there)."""
    _, warp, x = problems
    m = warp.raw_metrics(x)
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    assert _float_dtypes(m) <= {"float32"}
    sim = warp.simulator
    assert _float_dtypes(sim.simulate(x)) == {"float32"}
    program = sim._programs[warp.gait_metrics]  # the jitted program raw_metrics ran
    with P.x64_scope(sim.precision, "warp"):  # as MjxSimulator calls it
        jaxpr = str(jax.make_jaxpr(program)((jnp.asarray(x)[None],)))  # one chunk
    assert "f64" not in jaxpr
    assert "i64" in jaxpr  # Warp's FFI scalars
    assert jax.config.jax_enable_x64 == GLOBAL_X64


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
