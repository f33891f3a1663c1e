"""Perturbed robots (edagait_jax.robots, edagait_jax.robust): the laws the robustness check
rests on.

* the all-identity robots are the plain model: the replay on them equals the plain replay bit
  for bit;
* the batched replay (one MjModel per rollout) equals M separate replays of single models, and
  MJX with a batched model (vmapped fields) equals each robot simulated alone on MJX;
* a seeded perturbation set is the same every time, and another seed gives another;
* each perturbation does what it says to the model (masses, friction, gains, gravity), the lag
  and the play operator behave as written (a hand-computed sequence), and a steep slope makes
  the nominal gait fall while the plain model walks;
* a push on the torso acts on the control steps its schedule says (by hand), adds its impulse
  to the robot's momentum, makes the nominal gait fall, and is the same push on MJX and on
  native MuJoCo; a zero push is no push, bit for bit;
* the contact's stiffness (robots._contact): its default is the plain model bit for bit on both
  backends, it draws from a stream of its own, a range outside 0.25x-4x is a one-line error,
  a stiffer contact sinks the standing robot less (depth x stiffness factor = the model's), and
  MJX agrees with native MuJoCo on stiffer and softer contacts.
"""

import math

import numpy as np
import pytest

from edagait_jax import robots as rb
from edagait_jax import robust
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.confirm import RobotsReplay
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.problem import BipedProblem
from edagait_jax.runs.gaitfile import check_line
from edagait_jax.sim.replay import Replay

SPEC, GAIT = BipedSpec(), GaitConfig()
STEPS = 8


@pytest.fixture(scope="module")
def gaits():
    nominal = BipedProblem(backend="mujoco").nominal()
    return np.stack([nominal, nominal + 0.01]).astype(np.float32)


@pytest.fixture(scope="module")
def replay():
    return Replay(SPEC, GAIT, STEPS)


def test_zero_perturbation_is_the_plain_replay_bit_for_bit(gaits, replay):
    plain = Replay(SPEC, GAIT, STEPS)(gaits)
    got = replay(gaits, rb.zero(3))
    for a, b in zip(plain, got, strict=True):
        for i in range(3):
            np.testing.assert_array_equal(np.asarray(b)[:, i], np.asarray(a))


def test_batched_models_match_separate_replays(gaits, replay):
    ps = rb.sample(SPEC, rb.Perturbations(), 4, seed=7)
    batched = replay(gaits, ps)
    for i in range(4):
        alone = replay(gaits, ps.row(i))
        for a, b in zip(batched, alone, strict=True):
            np.testing.assert_array_equal(np.asarray(a)[:, i], np.asarray(b)[:, 0])


def test_seeded_sets_are_reproducible():
    a = rb.sample(SPEC, rb.Perturbations(), 5, seed=3)
    b = rb.sample(SPEC, rb.Perturbations(), 5, seed=3)
    c = rb.sample(SPEC, rb.Perturbations(), 5, seed=4)
    for u, v in zip(a.fields.values(), b.fields.values(), strict=True):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a.mass_scale, c.mass_scale)
    p = rb.Perturbations()
    assert np.all(np.abs(a.mass_scale - 1) <= p.mass)
    assert np.all((a.friction >= 0.5) & (a.friction <= 1.2))
    assert np.all(np.abs(np.rad2deg(a.slope)) <= p.slope_deg)


def test_each_field_changes_the_model_as_documented(replay):
    base = replay.model
    ps = rb.zero(1).replace(mass_scale=np.full((1, 7), 1.1), friction=np.array([0.6]),
                                kp_scale=np.full((1, 6), 0.9), slope=np.array([0.05]),
                                torso_com_shift=np.array([0.01]))
    m = rb.perturbed_model(base, ps, 0)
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
    ps = rb.zero(1).replace(lag=np.array([[0.005, 0, 0, 0, 0, 0]]),
                                backlash=np.array([[0, 0.2, 0, 0, 0, 0]]))
    y = rb.servo_targets(u, ps.row(0), dt=0.005)[0]
    np.testing.assert_allclose(y[:, 0], [0, 0.5, 0.75, 0.875, 0.9375])  # a = dt/(tau+dt) = 1/2
    # play of width 0.2: the output follows only once the input is 0.1 away
    np.testing.assert_allclose(y[:, 1], [0.0, 0.2, 0.5, 0.5, 0.1])
    np.testing.assert_array_equal(y[:, 2:], u[:, 2:])


def test_a_steep_uphill_makes_the_nominal_gait_fall(gaits, replay):
    ps = rb.zero(2).replace(slope=np.array([0.0, math.radians(25.0)]))
    res = replay(gaits[:1], ps)
    assert bool(res.walks[0, 0]) and not bool(res.walks[0, 1])


def test_push_schedule_by_hand():
    """push_schedule and push_xfrc on a 20-step rollout of dt 5 ms: the push starts on step
    round(push_at * 20) and lasts round(duration / dt) steps (at least one), cut at the horizon;
    its edges lie half a step off the step times; the force sits in the torso's fx slot of
    xfrc_applied; a zero force is no push. sample() draws the pushes after every other field
    (push = 0 leaves the robots as they were) and inside their ranges; bad ranges are errors."""
    dt = 0.005
    ps = rb.zero(4).replace(push_at=np.array([0.1, 0.5, 0.9, 0.52]),
                                push_force=np.array([5.0, 0.0, -3.0, 2.0]))
    start, stop, force = rb.push_schedule(ps, 20, dt, 0.012)  # n_push = round(2.4) = 2
    np.testing.assert_allclose(start, np.array([1.5, 9.5, 17.5, 9.5]) * dt)
    np.testing.assert_allclose(stop, np.array([3.5, 11.5, 19.5, 11.5]) * dt)
    np.testing.assert_array_equal(force, ps.push_force)
    s1, t1, _ = rb.push_schedule(ps, 20, dt, 0.001)  # shorter than a step: one step
    np.testing.assert_allclose(t1 - s1, dt)
    model = robust_model()
    xf = rb.push_xfrc(model, ps, 20, dt, 0.05).reshape(4, 20, model.nbody, 6)
    torso = model.body("torso").id
    want = np.zeros((4, 20))
    want[0, 2:12], want[2, 18:], want[3, 10:20] = 5.0, -3.0, 2.0  # 10 steps; cut at step 20
    np.testing.assert_array_equal(xf[:, :, torso, 0], want)
    xf[:, :, torso, 0] = 0.0
    assert not xf.any()  # nothing but the torso's fx
    # model_fields: the push fields only when some robot is pushed, then the same schedule
    assert not any(k.startswith("push") for k in rb.model_fields(model, rb.zero(2)))
    f = rb.model_fields(model, ps, dt, num_steps=20, push_duration=0.012)
    for k, v in zip(("push_start", "push_stop", "push_force"), (start, stop, force),
                    strict=True):
        np.testing.assert_array_equal(f[k], v)
    with pytest.raises(ValueError, match="num_steps"):
        rb.model_fields(model, ps, dt)
    # sampling: the robots of push = 0, then the pushes
    a = rb.sample(SPEC, rb.Perturbations(), 50, seed=5)
    b = rb.sample(SPEC, rb.Perturbations(push=20.0), 50, seed=5)
    for u, v in zip(list(a.fields.values())[:7], list(b.fields.values())[:7], strict=True):
        np.testing.assert_array_equal(u, v)
    assert not a.push_force.any() and np.all(a.push_at == 0.5)
    assert np.all((b.push_at >= 0.1) & (b.push_at <= 0.9)) and np.all(np.abs(b.push_force) <= 20)
    assert (b.push_force > 0).any() and (b.push_force < 0).any()
    assert np.array_equal(b.rows([3, 7]).push_force, b.push_force[[3, 7]])
    assert not rb.zero(3).push_force.any()
    for bad in (dict(push=-1.0), dict(push=math.nan), dict(push_duration=0.0),
                dict(push_duration=math.inf)):
        with pytest.raises(ValueError, match="push"):
            rb.Perturbations(**bad)


def test_a_backward_push_makes_the_nominal_gait_fall(gaits, replay):
    """An 8-step replay, a -20 N push for 0.1 s from mid-replay (step 4 of 8: an impulse of
    2 N*s, 1 m/s on the 2 kg robot): the pushed nominal gait walks until the push, then falls;
    the unpushed robot of the same (pushed) batch is the plain replay bit for bit (a zero force
    is no push)."""
    ps = rb.zero(2).replace(push_force=np.array([0.0, -20.0]), push_at=np.full(2, 0.5))
    res = replay(gaits[:1], ps)
    plain = Replay(SPEC, GAIT, STEPS)(gaits[:1])
    for a, b in zip(plain, res, strict=True):
        np.testing.assert_array_equal(np.asarray(b)[:, 0], np.asarray(a))
    assert bool(res.walks[0, 0]) and not bool(res.walks[0, 1])
    assert STEPS // 2 <= int(res.steps_walked[0, 1]) < STEPS


def test_a_push_adds_its_impulse_to_the_momentum(problem, gaits):
    """Newton on native MuJoCo's pushed rollouts (the 4-step nominal gait, +-60 N for 0.05 s
    from mid-rollout, xfrc_applied through NativeRollout): the rollouts are identical up to the
    push's first step and part there; over the push window the robot's horizontal momentum
    ``M v_com,x`` gains ``F tau`` more than without the push (3 N*s here), to within 10 %: the
    floor's friction impulse, which also changes as the push shifts the load, is small against
    it for a strong short push."""
    import mujoco

    sim = problem.simulator
    model, dt, stride = sim.rollout.model, SPEC.timestep, sim.rollout.stride
    ctrl, qpos, qvel = sim.controls(gaits[:1])
    n, tau = ctrl.shape[1], 0.05
    forces = np.array([0.0, 60.0, -60.0])
    ps = rb.zero(3).replace(push_force=forces, push_at=np.full(3, 0.5))
    xfrc = rb.push_xfrc(model, ps, n, dt, tau)
    smp = sim.rollout(np.repeat(ctrl, 3, 0), np.repeat(qpos, 3, 0), np.repeat(qvel, 3, 0),
                      xfrc=xfrc)
    k0, k1 = n // 2, n // 2 + round(tau / dt)
    assert k0 % stride == 0 and k1 % stride == 0  # the window's edges are sample poses
    j0, j1 = k0 // stride, k1 // stride
    for a in (smp.qpos, smp.qvel):
        np.testing.assert_array_equal(a[1:, : j0 + 1], np.broadcast_to(a[:1, : j0 + 1],
                                                                        a[1:, : j0 + 1].shape))
        assert np.all(np.abs(a[1:, j0 + 1] - a[:1, j0 + 1]).max(axis=-1) > 0)
    d = mujoco.MjData(model)
    mass = float(model.body_subtreemass[model.body("torso").id])

    def momentum(i, j):
        d.qpos[:], d.qvel[:] = smp.qpos[i, j], smp.qvel[i, j]
        mujoco.mj_forward(model, d)
        mujoco.mj_subtreeVel(model, d)
        return mass * d.subtree_linvel[model.body("torso").id, 0]

    gain = np.array([momentum(i, j1) - momentum(i, j0) for i in range(3)])
    np.testing.assert_allclose(gain[1:] - gain[0], forces[1:] * tau, rtol=0.1)


def test_robustness_summary_and_bad_ranges(gaits):
    out = robust.robustness(SPEC, GAIT, gaits[:1], rb.Perturbations(), 6, seed=0,
                            num_steps=STEPS)
    assert out["walks"].shape == (1, 6)
    lo, hi = out["interval"][0]
    assert 0 <= lo <= out["success_rate"][0] <= hi <= 1
    assert robust.wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="friction"):
        rb.Perturbations(friction=(1.2, 0.5))
    with pytest.raises(ValueError, match="mass"):
        rb.Perturbations(mass=1.5)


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
    assert main(["robustness", str(path), "--num", "2", "--steps", "2", "--json",
                 "--set", "push=20", "--set", "push_duration=0.2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ranges"]["push"] == 20 and doc["ranges"]["push_duration"] == 0.2
    for bad in (["--set", "mas=0.1"], ["--set", "mass=2"], ["--out", str(tmp_path / "x.jpg")],
                ["--set", "push=-5"], ["--set", "push_duration=0"], ["--set", "push=1,2"]):
        assert main(["robustness", str(path), "--num", "2", *bad]) == 2
        assert capsys.readouterr().err.count("\n") == 1


def test_the_robustness_command_as_check_is_the_runs_check(tmp_path, gaits, capsys):
    """`edagait robustness --as-check` replays on the robots of a run's robustness check: the
    same robots and the same replay give the check's share, median and 10th percentile of the
    steps walked (robust.check, what `optimize --check N` runs); the command's own draw is
    another set of robots (here, a gait that falls on 4 of the check's 16 and on 2 of the
    draw's: another share)."""
    import json

    from edagait_jax.cli import main
    from edagait_jax.config import preset
    from edagait_jax.runs.gaitfile import gait_document, write_gait

    cfg = preset("paper")
    x = gaits[0] + 0.03
    path = tmp_path / "g.json"
    write_gait(path, gait_document(cfg, x, source="test"))
    o = cfg.objective
    want = robust.check(cfg.spec, cfg.gait, x[None], 16, 12345, STEPS,
                        height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch)[0]
    assert 0 < want["share"] < 1  # a gait that falls on some robots: the law has teeth
    got = {}
    for flag in ([], ["--as-check"]):
        assert main(["robustness", str(path), "--num", "16", "--steps", str(STEPS), "--json",
                     *flag]) == 0
        got[bool(flag)] = json.loads(capsys.readouterr().out)
    g = got[True]["gaits"][0]
    assert got[True]["as_check"] and not got[False]["as_check"]
    assert g["success_rate"] == want["share"]
    assert g["median_steps"] == want["median_steps"] and g["q10_steps"] == want["p10_steps"]
    assert got[False]["gaits"][0]["success_rate"] != want["share"]
    assert main(["robustness", str(path), "--num", "2", "--as-check", "--set", "mass=0.1"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.fixture(scope="module")
def problem():
    prob = BipedProblem(backend="mujoco")
    prob.ensure_reference()
    return prob


def test_robust_problem_with_zero_perturbation_is_the_plain_objective(problem, gaits):
    rp = robust.RobustProblem(problem, rb.zero(1))
    f0, m0 = problem.evaluate(gaits)
    f1, m1 = rp.evaluate(gaits)
    np.testing.assert_array_equal(np.asarray(f1), np.asarray(f0))
    for k in ("zmp_dev", "torque", "violation", "cost_raw"):
        np.testing.assert_array_equal(np.asarray(m1[k]), np.asarray(m0[k]))


def test_robust_metrics_batched_match_each_model_alone(problem, gaits):
    ps = rb.sample(SPEC, rb.Perturbations(), 3, seed=1)
    both = robust.RobustProblem(problem, ps).raw_metrics_per_model(gaits)
    for i in range(3):
        alone = robust.RobustProblem(problem, ps.row(i)).raw_metrics_per_model(gaits)
        for k in ("zmp_dev", "torque", "violation"):
            np.testing.assert_array_equal(both[k][:, i], alone[k][:, 0])


def test_robust_aggregates(problem, gaits):
    ps = rb.sample(SPEC, rb.Perturbations(mass=0.05, slope_deg=0.5), 4, seed=2)
    per = robust.RobustProblem(problem, ps).raw_metrics_per_model(gaits)
    flat = {k: np.asarray(v).reshape(-1) for k, v in per.items()}
    fit, cost = problem.cost(flat)
    fit, cost = np.asarray(fit).reshape(2, 4), np.asarray(cost).reshape(2, 4)
    for risk, want in (("mean", cost.mean(1)), ("worst", cost.max(1)),
                       ("cvar", np.sort(cost, 1)[:, -2:].mean(1))):  # level .5: worst 2 of 4
        f, m = robust.RobustProblem(problem, ps, risk, level=0.5).evaluate(gaits)
        ok = (fit < INFEASIBLE).all(1)
        np.testing.assert_allclose(np.asarray(f)[ok], want[ok], rtol=1e-6)
        np.testing.assert_allclose(np.asarray(f)[~ok], fit.max(1)[~ok], rtol=1e-6)
    # "exact": the exact model's cost (its own evaluation) where feasible there and on all K
    f_x, m_x = problem.evaluate(gaits)
    f, m = robust.RobustProblem(problem, ps, "exact").evaluate(gaits)
    ok = (fit < INFEASIBLE).all(1) & (np.asarray(f_x) < INFEASIBLE)
    np.testing.assert_allclose(np.asarray(f)[ok], np.asarray(m_x["cost_raw"])[ok], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(f)[~ok], np.maximum(fit.max(1), f_x)[~ok], rtol=1e-6)
    np.testing.assert_allclose(m["cost_raw"], m_x["cost_raw"], rtol=1e-6)
    import types

    no_robots = types.SimpleNamespace(supports_robots=False)  # a segmented simulator, say
    with pytest.raises(ValueError, match="lockstep"):
        robust.RobustProblem(types.SimpleNamespace(simulator=no_robots), rb.zero(1))


def test_exact_risk_by_hand():
    """risk "exact" (objective/risk.py): the exact model's cost where the gait is feasible on
    it and on every robot, else the worst fitness of them all (hand-made numbers)."""
    from edagait_jax.objective.risk import aggregate

    bad = INFEASIBLE
    fit = np.array([[0.5, 0.6], [0.4, bad + 2.0], [0.3, 0.3]])
    cost = np.array([[0.5, 0.6], [0.4, 0.9], [0.3, 0.3]])
    exact = (np.array([0.2, 0.25, bad + 1.0]), np.array([0.2, 0.25, 0.7]))
    f, agg, share = aggregate(fit, cost, "exact", exact=exact)
    np.testing.assert_allclose(f, [0.2, bad + 2.0, bad + 1.0], rtol=1e-6)
    np.testing.assert_allclose(agg, exact[1])
    np.testing.assert_allclose(share, [1.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="exact"):
        aggregate(fit, cost, "exact")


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
    obj = runs.host_objective(prob, cfg)
    assert isinstance(obj.problem, robust.RobustProblem) and obj.problem.robots.num == 2
    fitness, aux = obj(gaits, best_so_far=np.inf)
    assert fitness.shape == (2,) and np.all(np.isfinite(fitness))
    pushed_cfg = cfg.with_overrides({"objective.robust_push": "5"})
    assert pushed_cfg.robust.ranges.push == 5.0  # the key before the sections, read as its new
    pushed = runs.host_objective(runs.make_problem(pushed_cfg), pushed_cfg).problem.robots
    assert np.all(np.abs(pushed.push_force) <= 5) and np.any(pushed.push_force != 0)
    with pytest.raises(ConfigError, match=r"robust\.ranges\.push must be a force"):
        preset("paper").with_overrides({"robust.ranges.push": "-1"})
    with pytest.raises(ConfigError, match=r"robust\.risk"):
        preset("paper").with_overrides({"objective.robust_risk": "median"})
    with pytest.raises(ConfigError, match=r"robust\.models must be an int >= 0"):
        preset("paper").with_overrides({"objective.robust_models": "-1"})


def test_chunked_replays_equal_one_chunk(gaits):
    ps = rb.sample(SPEC, rb.Perturbations(), 5, seed=11)
    a = Replay(SPEC, GAIT, 4, chunk=2)(gaits, ps)
    b = Replay(SPEC, GAIT, 4, chunk=64)(gaits, ps)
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
    """sim.mjx.servo_filter (the MJX path, one lax.scan) = robots.servo_targets (scipy's
    lfilter, then the play operator), in float64; lag 0 and play 0 leave a joint exactly as is."""
    import jax.numpy as jnp

    from edagait_jax.sim import precision as P
    from edagait_jax.sim.mjx import servo_filter

    rng = np.random.default_rng(0)
    u = np.cumsum(rng.normal(0, 0.01, (120, 6)), axis=0)
    ps = rb.zero(1).replace(lag=np.array([[0.0, 0.005, 0.02, 0.0, 0.01, 0.0]]),
                            backlash=np.array([[0.0, 0.0, 0.01, 0.0175, 0.004, 0.0]]))
    want = rb.servo_targets(u, ps.row(0), dt=0.005)[0]
    f = rb.model_fields(robust_model(), ps, 0.005)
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
    batched metrics (one compile for the module). The robots are pushed (a push of up to 20 N
    for 0.1 s; robot 1's push zeroed, a lane without a push in the pushed program) and stand on
    contacts 0.25x, 1x and 4x as stiff as the model's (robots._contact), so the MJX tests below
    check the push fields and the contact's too."""
    prob = BipedProblem(gait=GaitConfig(num_steps=1), backend="mjx", precision="float64")
    x = np.stack([prob.nominal(), prob.nominal() + 0.01]).astype(np.float32)
    ps = rb.sample(SPEC, rb.Perturbations(push=20.0), 3, seed=1)
    ps = ps.replace(push_force=ps.push_force * np.array([1.0, 0.0, 1.0]),
                    contact_stiffness=np.array([0.25, 1.0, 4.0]))
    rp = robust.RobustProblem(prob, ps)
    return prob, x, ps, rp, rp.raw_metrics_per_model(x)


def test_mjx_batched_models_match_each_model_alone(mjx_robust):
    """MJX with a batched model (one vmapped program, every lane its robot's fields and push)
    = each robot simulated alone: native MuJoCo's perturbed MjModel put on MJX as a whole model
    (a jit argument), driven with scipy's lagged targets and pushed by ``advance(..., push)``
    with the robot's push_schedule."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from edagait_jax.sim import precision as P
    from edagait_jax.sim.controls import control_times
    from edagait_jax.sim.mjx import make_mjx_parts, samples_from_records
    from edagait_jax.sim.trajectory import make_trajectory_fn, with_push

    prob, x, ps, _, batched = mjx_robust
    parts = make_mjx_parts(SPEC, prob.gait, "float64")
    base = robust_model()
    push = rb.push_schedule(ps, len(control_times(SPEC, prob.gait)), SPEC.timestep, 0.1)
    with P.x64_scope("float64"):
        run = jax.jit(lambda model, d, ctrl, push: parts.advance(d, ctrl, model, push)[1])
        to_traj = make_trajectory_fn(SPEC, base)
        score = jax.jit(lambda a, smp, push: prob.gait_metrics(
            a, with_push(to_traj(smp), *push)))  # eq. 9 with the robot's push
        for i in range(ps.num):
            model = mjx.put_model(rb.perturbed_model(base, ps, i))
            for a in range(x.shape[0]):
                d, ctrl = parts.start(jnp.asarray(x[a]))
                c = rb.servo_targets(np.asarray(ctrl).reshape(-1, ctrl.shape[-1]), ps.row(i),
                                     SPEC.timestep)[0].reshape(ctrl.shape)
                push_i = tuple(float(v[i]) for v in push)
                smp = samples_from_records(run(model, d, jnp.asarray(c), push_i))
                alone = score(jnp.asarray(x[a]), smp, push_i)
                for k in ("zmp_dev", "torque", "violation", "distance"):
                    np.testing.assert_allclose(batched[k][a, i], float(alone[k]), rtol=1e-5,
                                               atol=1e-7, err_msg=f"{k}, gait {a}, robot {i}")


def test_mjx_zero_perturbation_is_the_plain_mjx_evaluation(mjx_robust):
    """The identity robot on MJX's batched model = the plain MJX evaluation (the model fields
    are program inputs there, constants here: equal to float rounding)."""
    prob, x, _, _, _ = mjx_robust
    rp = robust.RobustProblem(prob, rb.zero(1))
    per = rp.raw_metrics_per_model(x)
    plain = prob.raw_metrics(x)
    for k in ("zmp_dev", "torque", "violation", "distance"):
        np.testing.assert_allclose(per[k][:, 0], np.asarray(plain[k]), rtol=1e-6, atol=1e-9)


def test_mjx_robust_ranks_like_native(mjx_robust):
    """Backend agreement on perturbed, pushed robots: the MJX batched-model metrics (the push
    as the PUSH_FIELDS) and native MuJoCo's one-MjModel-per-rollout metrics (the push as
    xfrc_applied) of the same gaits on the same robots agree (torque and distance within 2 %,
    feasibility the same); and the pushes matter: without them native MuJoCo's pushed robots
    walk more than 5 % farther (the pushes are backward here)."""
    prob, x, ps, _, batched = mjx_robust
    native = BipedProblem(gait=prob.gait, backend="mujoco")
    nat = robust.RobustProblem(native, ps).raw_metrics_per_model(x)
    np.testing.assert_allclose(batched["torque"], nat["torque"], rtol=0.02)
    np.testing.assert_allclose(batched["distance"], nat["distance"], rtol=0.02)
    np.testing.assert_array_equal(batched["violation"] > 0, nat["violation"] > 0)
    pushed = ps.push_force != 0
    assert pushed.any() and np.all(ps.push_force[pushed] < 0)
    free = robust.RobustProblem(native, ps.replace(push_force=0 * ps.push_force))
    unpushed = free.raw_metrics_per_model(x)
    np.testing.assert_array_equal(unpushed["distance"][:, ~pushed], nat["distance"][:, ~pushed])
    assert np.all(unpushed["distance"][:, pushed] > 1.05 * nat["distance"][:, pushed])


def test_a_robust_run_says_what_it_ranked(tmp_path, capsys):
    """`optimize --robust K`: the summary's costs are the exact model's, so it names K and the
    best robust fitness, and says so when no gait was feasible on all K robots."""
    from edagait_jax.cli import main

    assert main(["optimize", "--robust", "2", "--backend", "mujoco", "--generations", "2",
                 "--population", "8", "--no-progress", "--no-figures",
                 "--set", "objective.replay_steps=5", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "ranked over 2 perturbed robots: best robust fitness" in out
    rows = (tmp_path / "r" / "metrics.csv").read_text().splitlines()
    best = float(rows[-1].split(",")[rows[0].split(",").index("best_so_far")])
    assert (best >= INFEASIBLE) == ("NO GAIT feasible on all 2" in out)


# ----------------------------------------------------------------------------------------------
# The robustness check of every gait handed over, and robots redrawn every generation.


def _rows_of(ps):
    """Each robot of a set as one tuple of all its drawn numbers (a robot's identity)."""
    fields = list(ps.fields.values())
    return {tuple(np.concatenate([np.ravel(np.asarray(f)[i]) for f in fields]).round(12))
            for i in range(ps.num)}


def test_the_checks_robots_are_none_a_robust_run_trains_on(problem, gaits):
    """The check's robots come from their own seed stream: none of them is a training robot
    of a robust run, fixed (robust_seed, any of several seeds, even the check's own number) or
    redrawn (every generation's), and none of their drawn numbers coincides either."""
    from edagait_jax import runs
    from edagait_jax.config import ConfigError, preset

    check = rb.check_robots(SPEC, 200, 12345)
    assert check.num == 200 and _rows_of(check) == _rows_of(rb.check_robots(SPEC, 200, 12345))
    first = np.asarray(check.mass_scale)[:, 0]
    training = [rb.sample(SPEC, rb.Perturbations(), 64, s) for s in (0, 1, 2, 12345)]
    cfg = preset("paper").with_overrides({"objective.robust_models": "8", "eda.backend":
                                          "mujoco", "objective.robust_redraw": "true",
                                          "objective.replay_steps": "0"})
    rp = runs.host_objective(runs.make_problem(cfg), cfg).problem
    rng = np.random.default_rng(0)
    for _ in range(3):  # three generations' populations
        training.append(rp.generation_robots(rng.normal(size=(8, 18)).astype(np.float32)))
    for ps in training:
        assert not _rows_of(ps) & _rows_of(check)
        assert not set(np.asarray(ps.mass_scale)[:, 0]) & set(first)
    # Fixed training robots on the check's own seed number are refused outright.
    with pytest.raises(ConfigError, match="check's seed"):
        preset("paper").with_overrides({"objective.robust_models": "8",
                                        "objective.robust_seed": "12345"})


def test_redrawn_robots_are_common_within_a_generation_and_new_across(problem, gaits):
    """robust_redraw: every gait of one population meets the same K robots (evaluating a gait
    alone or in its population gives one fitness only if the robots are the population's), a
    new population meets new robots, and the same population (a resumed run) the same ones."""
    ranges = rb.Perturbations()
    rp = robust.RobustProblem(problem, rb.sample(SPEC, ranges, 3, 0), redraw=ranges,
                              redraw_seed=0)
    pop = np.concatenate([gaits, gaits[:1] + 0.005]).astype(np.float32)
    a, b = rp.generation_robots(pop), rp.generation_robots(pop.copy())
    assert _rows_of(a) == _rows_of(b) and a.num == 3
    assert not _rows_of(a) & _rows_of(rp.generation_robots(pop[::-1].copy()))
    f, _ = rp.evaluate(pop)
    assert _rows_of(rp.robots) == _rows_of(a)  # the robots of the evaluation
    fixed = robust.RobustProblem(problem, a)  # the same robots, fixed: the same fitnesses
    np.testing.assert_array_equal(np.asarray(f), np.asarray(fixed.evaluate(pop)[0]))


def test_check_by_hand_from_the_replay(gaits):
    """robust.check's share, Wilson interval and steps are those of PerturbedReplay on the
    check's robots, counted here by hand."""
    (c,) = robust.check(SPEC, GAIT, gaits[:1], num=6, seed=7, num_steps=STEPS)
    res = Replay(SPEC, GAIT, STEPS)(gaits[:1], rb.check_robots(SPEC, 6, 7))
    k = int(np.sum(res.walks[0]))
    assert (c["robots"], c["seed"], c["steps"], c["walks"]) == (6, 7, STEPS, k)
    assert c["share"] == k / 6 and c["interval"] == list(robust.wilson_interval(k, 6))
    assert c["median_steps"] == float(np.median(res.steps_walked[0]))
    assert "of 6 perturbed robots (check seed 7" in check_line(c)


def test_a_run_prints_and_stores_its_gaits_robustness(tmp_path, capsys):
    """`optimize` ends with the robustness check: the final line says the share, its interval,
    the robots and the seed; best_gait.json and config.json's summary store them; `evaluate`
    checks a gait file again on the same robots and finds the same share; --no-check skips."""
    import json

    from edagait_jax.cli import main

    base = ["--backend", "mujoco", "--generations", "2", "--population", "8", "--no-progress",
            "--no-figures", "--set", "objective.replay_steps=5", "--set",
            "objective.check_steps=5"]
    assert main(["optimize", *base, "--check", "6", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "r" / "best_gait.json").read_text())
    c = doc["robustness"]
    assert (c["robots"], c["seed"], c["steps"]) == (6, 12345, 5)
    assert 0 <= c["share"] <= 1 and c["interval"][0] <= c["share"] <= c["interval"][1]
    assert check_line(c) in out and "Robustness: the gait walks on" in out
    summary = json.loads((tmp_path / "r" / "config.json").read_text())["summary"]
    assert summary["robustness"]["share"] == c["share"]
    assert main(["evaluate", str(tmp_path / "r" / "best_gait.json"), "--check", "6",
                 "--json"]) == 0
    again = json.loads(capsys.readouterr().out)["robustness"]
    assert again["walks"] == c["walks"]
    assert main(["optimize", *base, "--no-check", "--out", str(tmp_path / "n")]) == 0
    assert "Robustness:" not in capsys.readouterr().out
    assert json.loads((tmp_path / "n" / "best_gait.json").read_text())["robustness"] is None


def test_the_confirmation_on_robots_is_the_whole_replay_stopped_at_the_fall(gaits):
    """RobotsReplay (objective.confirm_robots): a gait is confirmed only if it walks the
    whole replay on the exact model and on every robot, as whole replays of each say; the replay
    in pieces (stopped at a gait's first fall) changes no verdict and no fall's step by more
    than the piece's warm-start reset can (one step)."""
    exact = Replay(SPEC, GAIT, STEPS)
    robots = rb.sample(SPEC, rb.Perturbations(), 5, seed=4)
    rng = np.random.default_rng(5)
    x = np.concatenate([gaits, gaits[0] + rng.normal(0, 0.03, (6, 18))]).astype(np.float32)
    res = RobotsReplay(exact, robots, segment=3)(x)
    e, b = exact(x), Replay(SPEC, GAIT, STEPS)(x, robots)
    want = e.walks & b.walks.all(axis=1)
    np.testing.assert_array_equal(res.walks, want)
    # The sample tells them apart: some gaits walk on the exact model but fall on a robot.
    assert want.any() and (e.walks & ~want).any()
    on = e.walks  # robots replayed only for gaits that walk on the exact model
    np.testing.assert_allclose(res.steps_walked[on], b.steps_walked[on].min(axis=1), atol=1)
    np.testing.assert_array_equal(res.steps_walked[~on], e.steps_walked[~on])


# ----------------------------------------------------------------------------------------------
# The contact as a perturbation (robots._contact): the floor's stiffness under the feet.


def _standing_penetration(model, seconds: float = 2.0) -> np.ndarray:
    """How deep (m) each heel and toe sphere sinks into the floor under the standing robot:
    every joint held straight by its servo, the spheres put on the floor, ``seconds`` of
    native MuJoCo to come to rest."""
    import mujoco

    spheres = [model.geom(n).id for n in ("heel_l", "toe_l", "heel_r", "toe_r")]
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    d.qpos[1] = -min(d.geom_xpos[g][2] - model.geom_size[g][0] for g in spheres)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, d)
    depth = np.zeros(len(spheres))
    for c in d.contact[:d.ncon]:
        depth[spheres.index(c.geom1 if c.geom1 in spheres else c.geom2)] = -c.dist
    return depth


def test_the_contact_at_its_default_is_the_plain_model_bit_for_bit():
    """contact = (1, 1), the default: every robot's factor is exactly 1 (no draw) and its
    native MjModel has the model's solref and solimp byte for byte; MJX's fields of such robots
    leave the contact out (the program before the contact was registered, the model's solref
    and solimp its constants), and a robot at 1x among robots off it gets the plain mjx.Model's
    values, bit for bit (test_zero_perturbation_is_the_plain_replay_bit_for_bit replays the
    identity robots)."""
    from mujoco import mjx

    from edagait_jax.sim.mjx import with_fields

    base = robust_model()
    robots = rb.sample(SPEC, rb.Perturbations(), 3, seed=1)
    np.testing.assert_array_equal(robots.contact_stiffness, np.ones(3))
    for i in range(3):
        m = rb.perturbed_model(base, robots, i)
        assert m.geom_solref.tobytes() == base.geom_solref.tobytes()
        assert m.geom_solimp.tobytes() == base.geom_solimp.tobytes()
    contact = ("geom_solref", "geom_solimp")
    assert not set(contact) & set(rb.model_fields(base, robots))
    assert set(contact) <= set(rb.model_field_names())
    mixed = robots.replace(contact_stiffness=np.array([0.25, 1.0, 4.0]))
    fields = rb.model_fields(base, mixed)
    plain = mjx.put_model(base)
    lanes = [with_fields(plain, {k: v[i] for k, v in fields.items()}) for i in range(3)]
    for k in contact:
        assert np.asarray(getattr(lanes[1], k)).tobytes() == np.asarray(getattr(plain, k)).tobytes()
        assert not np.array_equal(getattr(lanes[0], k), getattr(plain, k))


def test_the_contact_draws_from_its_own_stream():
    """Registering the contact moved no other robot: every other field of a seed's robots
    (an int seed and the check's tuple seed) is the same, bit for bit, with the contact
    unregistered and with it drawing 0.25x to 4x; its factors lie in that range, log-uniform
    (about as many below 1 as above)."""
    ranges = rb.Perturbations(contact=(0.25, 4.0))
    contact = rb.REGISTRY["contact"]
    seeds = (3, (12345, rb.CHECK_STREAM))
    with_it = [rb.sample(SPEC, ranges, 200, s) for s in seeds]
    rb.unregister("contact")
    try:
        without = [rb.sample(SPEC, rb.Perturbations(), 200, s) for s in seeds]
    finally:
        rb.register(contact)
    for a, b in zip(with_it, without, strict=True):
        assert set(a.fields) == set(b.fields) | {"contact_stiffness"}
        for k, v in b.fields.items():
            assert np.asarray(a.fields[k]).tobytes() == np.asarray(v).tobytes(), k
        f = a.contact_stiffness
        assert np.all((f >= 0.25) & (f <= 4.0)) and 70 < np.sum(f < 1.0) < 130


def test_a_contact_range_outside_the_allowed_is_a_one_line_error(capsys):
    """contact takes stiffness factors 0.25 <= low <= high <= 4 (Perturbations and
    `robustness --set`, which passes contact=0.25,4 through); a factor whose time constant
    falls below MuJoCo's two timesteps (4x at a 10 ms timestep) is refused when applied."""
    from edagait_jax.cli import main
    from edagait_jax.cli.config_args import perturbation_ranges

    for bad in ((0.2, 1.0), (1.0, 5.0), (2.0, 1.0), (float("nan"), 1.0)):
        with pytest.raises(ValueError, match="Perturbations.contact must be") as e:
            rb.Perturbations(contact=bad)
        assert "\n" not in str(e.value)
    assert perturbation_ranges(["contact=0.25,4"]).contact == (0.25, 4.0)
    assert main(["robustness", "no_such_gait.json", "--set", "contact=0.25,8"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Perturbations.contact must be" in err
    from edagait_jax.biped.model import load_model

    coarse = load_model(BipedSpec(timestep=0.01))
    with pytest.raises(ValueError, match="below two timesteps"):
        rb.perturbed_model(coarse, rb.zero(1).replace(contact_stiffness=np.array([4.0])), 0)


def test_a_stiffer_contact_sinks_the_standing_robot_less():
    """The law of a soft contact at rest: penetration = load / stiffness. The standing robot
    (native MuJoCo) on contacts 0.25x, 1x and 4x as stiff sinks each sphere less the stiffer
    the contact, and its mean depth times the factor is the model's (the load is the robot's
    weight whatever the factor) to 1 % (0.2 % measured); at 4x the time constant is two
    timesteps exactly."""
    base = robust_model()
    factors = np.array([0.25, 1.0, 4.0])
    robots = rb.zero(3).replace(contact_stiffness=factors)
    models = [rb.perturbed_model(base, robots, i) for i in range(3)]
    depth = np.stack([_standing_penetration(m) for m in models])  # [3, 4 spheres]
    assert np.all(depth > 0) and np.all(np.diff(depth, axis=0) < 0)
    mean = depth.mean(axis=1)
    np.testing.assert_allclose(mean * factors, mean[1], rtol=0.01)
    assert 2e-4 < mean[1] < 5e-4  # the model's ~0.3 mm
    heel = base.geom("heel_l").id
    assert models[2].geom_solref[heel, 0] == 2 * base.opt.timestep


def test_mjx_agrees_with_native_on_stiffer_and_softer_contacts(mjx_robust):
    """The contact reaches MJX (geom_solref and geom_solimp, batched fields its collision
    reads): on the fixture's robots (contacts 0.25x, 1x and 4x as stiff) MJX's torques are
    native MuJoCo's to 2 % (test_mjx_robust_ranks_like_native) and, the sharper law, far
    closer to them than native MuJoCo's own torques on the same robots at the model's contact:
    the contact moves the torque by over 1 % (about 2 to 4 % here), and MJX's disagreement is
    under a tenth of that move, so MJX simulates the contact it is given, not the model's."""
    prob, x, ps, _, jx = mjx_robust
    native = BipedProblem(gait=prob.gait, backend="mujoco")
    nat = robust.RobustProblem(native, ps).raw_metrics_per_model(x)
    plain = robust.RobustProblem(native, ps.replace(contact_stiffness=np.ones(3)))
    nat1 = plain.raw_metrics_per_model(x)
    off = [0, 2]  # the robots at 0.25x and 4x
    moved = np.abs(nat["torque"][:, off] - nat1["torque"][:, off])
    assert np.all(moved > 0.01 * nat1["torque"][:, off])
    assert np.all(np.abs(jx["torque"][:, off] - nat["torque"][:, off]) < 0.1 * moved)


@pytest.mark.parametrize("backend", ["mujoco", "mjx"])
def test_a_pushed_robots_zmp_is_its_centre_of_pressure(backend):
    """Eq. 9 with the push's moment about the floor (objective/zmp.py): the nominal 4-step gait,
    pushed by +4 N and -4 N on the torso's centre of mass for 0.4 s from 40 % of the rollout
    (each backend's own push, in the robots' batched evaluation). In the simulation the floor's
    normal forces are the only other external forces, so on every sample inside the push where
    the feet carry load, the ZMP with the push's term must lie on their centre of pressure as an
    unpushed robot's does (native MuJoCo within 1 mm, MJX within 5 mm, the tolerances of
    tests/test_physics.py), while eq. 9 without the term misses it by ``F z_t / sum m (zdd +
    g)``, centimetres here; an unpushed robot of the batch carries no force."""
    import jax

    from edagait_jax.objective.zmp import (
        link_mass_inertia,
        support_schedule,
        zmp_series,
    )
    from edagait_jax.problem import sample_times

    prob = BipedProblem(backend=backend)
    masses, inertias = link_mass_inertia(prob.spec)
    sched = support_schedule(prob.gait, sample_times(prob.spec, prob.gait))
    single, right = np.asarray(sched.single), np.asarray(sched.stance_right)
    r = prob.spec.contact_radius

    def per_gait(d, traj):
        with_term = zmp_series(masses, inertias, r, traj, single, right)
        bare = zmp_series(masses, inertias, r, traj._replace(push_force=None), single, right)
        force = traj.push_force if traj.push_force is not None else 0.0 * traj.time
        return dict(zmp=with_term["zmp"], bare=bare["zmp"], cop=with_term["cop"],
                    fz=with_term["fz"], force=force)

    base = rb.zero(3).replace(push_force=np.array([4.0, -4.0, 0.0]), push_at=np.full(3, 0.4))
    robots = rb.Robots(base.fields, push_duration=0.4)
    out = jax.tree.map(np.asarray, prob.simulator.evaluate(prob.nominal()[None], per_gait,
                                                           robots))
    tol = 1e-3 if backend == "mujoco" else 5e-3
    weight = float(np.sum(masses)) * 9.81
    for j, f in enumerate((4.0, -4.0)):
        pushed = (out["force"][0, j] == f) & (out["fz"][0, j] > 0.2 * weight)
        assert pushed.sum() >= 6, pushed.sum()
        gap = np.abs(out["zmp"][0, j] - out["cop"][0, j])[pushed]
        assert np.max(gap) < tol, (backend, f, np.max(gap))
        miss = np.abs(out["bare"][0, j] - out["cop"][0, j])[pushed]
        assert np.median(miss) > 0.01, (backend, f, miss)
    assert np.all(out["force"][0, 2] == 0.0)


def test_zc_on_a_pushed_robot_can_leave_out_the_push_and_its_recovery():
    """objective.zc_push_recovery = r: on a pushed robot eq. 11 is not asked from the push's
    first sample to r seconds after its last (hand-checked masks); the default (None) asks it
    on every sample; bad values are refused. On the robust preset's seed-0 gait under 4 N
    pushes (64 robots, the 4-step objective), leaving out the rest of the rollout after a push
    makes the gait as feasible as without pushes, where eq. 11 on every sample rules it out on
    a third or more of them (the fall constraint still applies: none of them falls)."""
    import jax.numpy as jnp

    from edagait_jax.objective.cost import ObjectiveConfig
    from edagait_jax.objective.metrics import _pushed_or_recovering
    from edagait_jax.runs.build import make_problem
    from edagait_jax.runs.gaitfile import load_gait

    t = jnp.arange(10) * 0.05
    f = jnp.zeros(10).at[3:5].set(4.0)  # pushed on the samples at 0.15 and 0.2 s
    np.testing.assert_array_equal(_pushed_or_recovering(t, f, 0.0),
                                  [0, 0, 0, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(_pushed_or_recovering(t, f, 0.1),
                                  [0, 0, 0, 1, 1, 1, 1, 0, 0, 0])
    assert not np.any(_pushed_or_recovering(t, 0.0 * f, 1.0))
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match="zc_push_recovery"):
            ObjectiveConfig(zc_push_recovery=bad)
    x, cfg, ref, _ = load_gait(
        "docs/data/robust_front/runs/robust_300_xeon_s0/best_gait.json")
    pushed = rb.sample(SPEC, rb.Perturbations(push=4.0), 64, (0, 7, 1))
    share = {}
    for r in (None, 10.0):
        c = cfg.with_overrides({"objective.zc_push_recovery": r})
        prob = make_problem(c, reference=ref, backend="mujoco")
        m = prob.simulator.evaluate(np.asarray(x, np.float32)[None], prob.gait_metrics, pushed)
        share[r] = float(np.mean(np.asarray(m["violation"][0]) == 0))
        assert not np.any(np.asarray(m["fall"][0]) > 0)
    assert share[None] < 0.7 and share[10.0] > 0.95, share
