"""Perturbed physics (edagait_jax.robust): the laws the robustness check rests on.

* the all-zero perturbation is the plain model: the replay equals LongReplay bit for bit;
* the batched replay (one MjModel per rollout) equals M separate replays of single models, and
  MJX with a batched model (vmapped fields) equals each robot simulated alone on MJX;
* a seeded perturbation set is the same every time, and another seed gives another;
* each perturbation does what it says to the model (masses, friction, gains, gravity), the lag
  and the play operator behave as written (a hand-computed sequence), and a steep slope makes
  the nominal gait fall while the plain model walks.
"""

import math

import numpy as np
import pytest

from edagait_jax import robust
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.problem import BipedProblem
from edagait_jax.sim.replay import LongReplay

SPEC, GAIT = BipedSpec(), GaitConfig()
STEPS = 8


@pytest.fixture(scope="module")
def gaits():
    nominal = BipedProblem(backend="mujoco").nominal()
    return np.stack([nominal, nominal + 0.01]).astype(np.float32)


@pytest.fixture(scope="module")
def replay():
    return robust.PerturbedReplay(SPEC, GAIT, STEPS)


def test_zero_perturbation_is_the_plain_replay_bit_for_bit(gaits, replay):
    plain = LongReplay(SPEC, GAIT, STEPS)(gaits)
    got = replay(gaits, robust.zero(3))
    for a, b in zip(plain, got, strict=True):
        for i in range(3):
            np.testing.assert_array_equal(np.asarray(b)[:, i], np.asarray(a))


def test_batched_models_match_separate_replays(gaits, replay):
    ps = robust.sample(SPEC, robust.Perturbations(), 4, seed=7)
    batched = replay(gaits, ps)
    for i in range(4):
        alone = replay(gaits, ps.row(i))
        for a, b in zip(batched, alone, strict=True):
            np.testing.assert_array_equal(np.asarray(a)[:, i], np.asarray(b)[:, 0])


def test_seeded_sets_are_reproducible():
    a = robust.sample(SPEC, robust.Perturbations(), 5, seed=3)
    b = robust.sample(SPEC, robust.Perturbations(), 5, seed=3)
    c = robust.sample(SPEC, robust.Perturbations(), 5, seed=4)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a.mass_scale, c.mass_scale)
    p = robust.Perturbations()
    assert np.all(np.abs(a.mass_scale - 1) <= p.mass)
    assert np.all((a.friction >= 0.5) & (a.friction <= 1.2))
    assert np.all(np.abs(np.rad2deg(a.slope)) <= p.slope_deg)


def test_each_field_changes_the_model_as_documented(replay):
    base = replay.model
    ps = robust.zero(1)._replace(mass_scale=np.full((1, 7), 1.1), friction=np.array([0.6]),
                                 kp_scale=np.full((1, 6), 0.9), slope=np.array([0.05]),
                                 torso_com_shift=np.array([0.01]))
    m = robust.perturbed_model(base, ps, 0)
    t = base.body("torso").id
    assert m.body_mass[t] == pytest.approx(1.1 * base.body_mass[t])
    np.testing.assert_allclose(m.body_inertia[t], 1.1 * base.body_inertia[t])
    assert m.body_ipos[t, 2] == pytest.approx(base.body_ipos[t, 2] + 0.01)
    assert np.all(m.geom_friction[:, 0] == 0.6)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], 0.9 * base.actuator_gainprm[:, 0])
    np.testing.assert_allclose(m.actuator_biasprm[:, 1], 0.9 * base.actuator_biasprm[:, 1])
    g = np.linalg.norm(base.opt.gravity)
    np.testing.assert_allclose(m.opt.gravity, [-g * math.sin(0.05), 0, -g * math.cos(0.05)])
    assert base.body_mass[t] != m.body_mass[t]  # the base model is untouched


def test_lag_and_play_by_hand():
    u = np.zeros((5, 6))
    u[1:, 0] = 1.0  # a unit step on joint 0
    u[:, 1] = [0.0, 0.3, 0.6, 0.4, 0.0]
    ps = robust.zero(1)._replace(lag=np.array([[0.005, 0, 0, 0, 0, 0]]),
                                 backlash=np.array([[0, 0.2, 0, 0, 0, 0]]))
    y = robust.perturbed_targets(u, ps, 0, dt=0.005)
    np.testing.assert_allclose(y[:, 0], [0, 0.5, 0.75, 0.875, 0.9375])  # a = dt/(tau+dt) = 1/2
    # play of width 0.2: the output follows only once the input is 0.1 away
    np.testing.assert_allclose(y[:, 1], [0.0, 0.2, 0.5, 0.5, 0.1])
    np.testing.assert_array_equal(y[:, 2:], u[:, 2:])


def test_a_steep_uphill_makes_the_nominal_gait_fall(gaits, replay):
    ps = robust.zero(2)._replace(slope=np.array([0.0, math.radians(25.0)]))
    res = replay(gaits[:1], ps)
    assert bool(res.walks[0, 0]) and not bool(res.walks[0, 1])


def test_robustness_summary_and_bad_ranges(gaits):
    out = robust.robustness(SPEC, GAIT, gaits[:1], robust.Perturbations(), 6, seed=0,
                            num_steps=STEPS)
    assert out["walks"].shape == (1, 6)
    lo, hi = out["interval"][0]
    assert 0 <= lo <= out["success_rate"][0] <= hi <= 1
    assert robust.wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="friction"):
        robust.Perturbations(friction=(1.2, 0.5))
    with pytest.raises(ValueError, match="mass"):
        robust.Perturbations(mass=1.5)


def test_the_robustness_command(tmp_path, gaits, capsys):
    """`edagait robustness`: one line per file, JSON, a figure, one-line errors."""
    import json

    from edagait_jax.cli import main
    from edagait_jax.config import preset
    from edagait_jax.runs.gaitfile import gait_document, write_gait

    path = tmp_path / "nominal.json"
    write_gait(path, gait_document(preset("paper"), gaits[0], source="test"))
    png = tmp_path / "rob.png"
    assert main(["robustness", str(path), str(path), "--num", "4", "--steps", "4",
                 "--out", str(png)]) == 0
    assert png.stat().st_size > 0
    assert capsys.readouterr().out.count("walks") == 2
    assert main(["robustness", str(path), "--num", "4", "--steps", "4", "--json",
                 "--set", "slope_deg=0", "--set", "friction=1,1"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ranges"]["slope_deg"] == 0 and doc["gaits"][0]["success_rate"] in (0, .25, .5,
                                                                                    .75, 1)
    for bad in (["--set", "mas=0.1"], ["--set", "mass=2"], ["--out", str(tmp_path / "x.jpg")]):
        assert main(["robustness", str(path), "--num", "2", *bad]) == 2
        assert capsys.readouterr().err.count("\n") == 1


@pytest.fixture(scope="module")
def problem():
    prob = BipedProblem(backend="mujoco")
    prob.ensure_reference()
    return prob


def test_robust_problem_with_zero_perturbation_is_the_plain_objective(problem, gaits):
    rp = robust.RobustProblem(problem, robust.zero(1))
    f0, m0 = problem.evaluate(gaits)
    f1, m1 = rp.evaluate(gaits)
    np.testing.assert_array_equal(np.asarray(f1), np.asarray(f0))
    for k in ("zmp_dev", "torque", "violation", "cost_raw"):
        np.testing.assert_array_equal(np.asarray(m1[k]), np.asarray(m0[k]))


def test_robust_metrics_batched_match_each_model_alone(problem, gaits):
    ps = robust.sample(SPEC, robust.Perturbations(), 3, seed=1)
    both = robust.RobustProblem(problem, ps).raw_metrics_per_model(gaits)
    for i in range(3):
        alone = robust.RobustProblem(problem, ps.row(i)).raw_metrics_per_model(gaits)
        for k in ("zmp_dev", "torque", "violation"):
            np.testing.assert_array_equal(both[k][:, i], alone[k][:, 0])


def test_robust_aggregates(problem, gaits):
    ps = robust.sample(SPEC, robust.Perturbations(mass=0.05, slope_deg=0.5), 4, seed=2)
    per = robust.RobustProblem(problem, ps).raw_metrics_per_model(gaits)
    flat = {k: np.asarray(v).reshape(-1) for k, v in per.items()}
    fit, cost = problem.cost(flat)
    fit, cost = np.asarray(fit).reshape(2, 4), np.asarray(cost).reshape(2, 4)
    for risk, want in (("mean", cost.mean(1)), ("worst", cost.max(1)),
                       ("cvar", np.sort(cost, 1)[:, -2:].mean(1))):  # level .5: worst 2 of 4
        f, m = robust.RobustProblem(problem, ps, risk, level=0.5).evaluate(gaits)
        ok = (fit < 1e3).all(1)
        np.testing.assert_allclose(np.asarray(f)[ok], want[ok], rtol=1e-6)
        np.testing.assert_allclose(np.asarray(f)[~ok], fit.max(1)[~ok], rtol=1e-6)
    import types

    with pytest.raises(ValueError, match="lockstep"):  # a segmented simulator, say
        robust.RobustProblem(types.SimpleNamespace(simulator=object()), robust.zero(1))


def test_robust_host_objective_and_its_errors(gaits):
    """objective.robust_models = K wraps the run's objective (eda.backend mujoco); bad
    settings get one-line errors."""
    from edagait_jax import runs
    from edagait_jax.config import ConfigError, preset

    cfg = preset("paper").with_overrides({"objective.robust_models": "2",
                                          "objective.replay_steps": "5",
                                          "eda.backend": "mujoco"})
    prob = runs.make_problem(cfg)
    prob.ensure_reference()
    obj = runs.host_objective(prob)
    assert isinstance(obj.problem, robust.RobustProblem) and obj.problem.perturbations.num == 2
    fitness, aux = obj(gaits, best_so_far=np.inf)
    assert fitness.shape == (2,) and np.all(np.isfinite(fitness))
    with pytest.raises(ConfigError, match="robust_risk"):
        preset("paper").with_overrides({"objective.robust_risk": "median"})
    with pytest.raises(ConfigError, match="robust_models"):
        preset("paper").with_overrides({"objective.robust_models": "-1"})


def test_chunked_replays_equal_one_chunk(gaits):
    ps = robust.sample(SPEC, robust.Perturbations(), 5, seed=11)
    a = robust.PerturbedReplay(SPEC, GAIT, 4, chunk=2)(gaits, ps)
    b = robust.PerturbedReplay(SPEC, GAIT, 4, chunk=64)(gaits, ps)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)


def test_optimize_refuses_robust_on_segmented_mjx_before_compiling(tmp_path, capsys):
    from edagait_jax.cli import main

    assert main(["optimize", "--robust", "2", "--backend", "mjx", "--set", "eda.segments=2",
                 "--generations", "1", "--population", "8", "--no-progress",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "lockstep" in err and err.count("\n") == 1


def test_jax_servo_filter_is_the_scipy_recurrence():
    """sim.mjx.servo_filter (the MJX path, one lax.scan) = robust.perturbed_targets (scipy's
    lfilter, then the play operator), in float64; lag 0 and play 0 leave a joint exactly as is."""
    import jax.numpy as jnp

    from edagait_jax.sim import precision as P
    from edagait_jax.sim.mjx import servo_filter

    rng = np.random.default_rng(0)
    u = np.cumsum(rng.normal(0, 0.01, (120, 6)), axis=0)
    ps = robust.zero(1)._replace(lag=np.array([[0.0, 0.005, 0.02, 0.0, 0.01, 0.0]]),
                                 backlash=np.array([[0.0, 0.0, 0.01, 0.0175, 0.004, 0.0]]))
    want = robust.perturbed_targets(u, ps, 0, dt=0.005)
    f = robust.model_fields(robust_model(), ps, 0.005)
    with P.x64_scope("float64"):
        got = np.asarray(servo_filter(jnp.asarray(u), f["lag_a"][0], f["backlash"][0]))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(got[:, [0, 5]], u[:, [0, 5]])


def robust_model():
    from edagait_jax.biped.model import load_model

    return load_model(SPEC)


@pytest.fixture(scope="module")
def mjx_robust():
    """A short (one-step) float64 MJX problem, its robust problem over 3 robots, and the 2 x 3
    batched metrics (one compile for the module)."""
    prob = BipedProblem(gait=GaitConfig(num_steps=1), backend="mjx", precision="float64")
    x = np.stack([prob.nominal(), prob.nominal() + 0.01]).astype(np.float32)
    ps = robust.sample(SPEC, robust.Perturbations(), 3, seed=1)
    rp = robust.RobustProblem(prob, ps)
    return prob, x, ps, rp, rp.raw_metrics_per_model(x)


def test_mjx_batched_models_match_each_model_alone(mjx_robust):
    """MJX with a batched model (one vmapped program, every lane its robot's fields) = each
    robot simulated alone: native MuJoCo's perturbed MjModel put on MJX as a whole model (a jit
    argument), driven with scipy's lagged targets."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from edagait_jax.sim import precision as P
    from edagait_jax.sim.mjx import make_mjx_parts, samples_from_records

    prob, x, ps, _, batched = mjx_robust
    parts = make_mjx_parts(SPEC, prob.gait, "float64")
    base = robust_model()
    with P.x64_scope("float64"):
        run = jax.jit(lambda model, d, ctrl: parts.advance(d, ctrl, model)[1])
        score = jax.jit(lambda a, smp: prob.gait_metrics(a, prob.simulator._to_traj(smp)))
        for i in range(ps.num):
            model = mjx.put_model(robust.perturbed_model(base, ps, i))
            for a in range(x.shape[0]):
                d, ctrl = parts.start(jnp.asarray(x[a]))
                c = robust.perturbed_targets(np.asarray(ctrl).reshape(-1, ctrl.shape[-1]), ps,
                                             i, SPEC.timestep).reshape(ctrl.shape)
                smp = samples_from_records(run(model, d, jnp.asarray(c)))
                alone = score(jnp.asarray(x[a]), smp)
                for k in ("zmp_dev", "torque", "violation", "distance"):
                    np.testing.assert_allclose(batched[k][a, i], float(alone[k]), rtol=1e-5,
                                               atol=1e-7, err_msg=f"{k}, gait {a}, robot {i}")


def test_mjx_zero_perturbation_is_the_plain_mjx_evaluation(mjx_robust):
    """The identity robot on MJX's batched model = the plain MJX evaluation (the model fields
    are program inputs there, constants here: equal to float rounding)."""
    prob, x, _, _, _ = mjx_robust
    rp = robust.RobustProblem(prob, robust.zero(1))
    per = rp.raw_metrics_per_model(x)
    plain = prob.raw_metrics(x)
    for k in ("zmp_dev", "torque", "violation", "distance"):
        np.testing.assert_allclose(per[k][:, 0], np.asarray(plain[k]), rtol=1e-6, atol=1e-9)


def test_mjx_robust_ranks_like_native(mjx_robust):
    """Backend agreement on perturbed robots: the MJX batched-model metrics and native MuJoCo's
    one-MjModel-per-rollout metrics of the same gaits on the same robots agree (torque within
    2 %, feasibility the same)."""
    prob, x, ps, _, batched = mjx_robust
    native = BipedProblem(gait=prob.gait, backend="mujoco")
    nat = robust.RobustProblem(native, ps).raw_metrics_per_model(x)
    np.testing.assert_allclose(batched["torque"], nat["torque"], rtol=0.02)
    np.testing.assert_array_equal(batched["violation"] > 0, nat["violation"] > 0)
