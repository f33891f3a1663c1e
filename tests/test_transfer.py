"""The second physics engine (Drake, edagait_jax.sim.drake) and ``edagait transfer``.

Each test says the law it checks. The Drake tests skip without the drake extra; the command
line's errors are checked with Drake hidden (``sys.modules["pydrake"] = None``: its import
fails and ``importlib.util.find_spec`` finds nothing, as on a machine without the extra).
"""

from __future__ import annotations

import copy
import io
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from edagait_jax.biped.gait import GaitConfig, nominal_decision
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.cli import main

REPO = Path(__file__).resolve().parents[1]
GAIT = REPO / "docs" / "data" / "robust_preset" / "gaits" / "seed0.json"
SPEC, TIMING = BipedSpec(), GaitConfig()


def _random_states(model, num: int, seed: int = 0, height: float = 1.0):
    """``num`` random (qpos, qvel, ctrl) of the robot high in the air (no contact), the joint
    angles inside their ranges."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(num):
        qpos = np.empty(model.nq)
        qpos[:3] = rng.uniform(-0.3, 0.3, 3) + (0.0, height, 0.0)
        lo, hi = model.jnt_range[3:, 0], model.jnt_range[3:, 1]
        qpos[3:] = rng.uniform(lo + 0.05, hi - 0.05)
        qvel = rng.normal(0.0, 1.0, model.nv)
        ctrl = rng.uniform(model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
        out.append((qpos, qvel, ctrl))
    return out


def _mujoco_step(model, qpos, qvel, ctrl, xfrc=None):
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
    if xfrc is not None:
        d.xfrc_applied[:] = xfrc
    mujoco.mj_step(model, d)
    assert d.ncon == 0
    return d.qpos.copy(), d.qvel.copy()


@pytest.fixture(scope="module")
def drake():
    pytest.importorskip("pydrake")
    from edagait_jax.sim import drake as module

    return module


@pytest.fixture(scope="module")
def matched():
    from edagait_jax.sim.contact_match import nominal_contact

    return nominal_contact(SPEC, TIMING)


def _rotated(model, seed: int = 0):
    """A copy of ``model`` whose bodies sit rotated in their parents (``body_quat``), whose
    inertias are unequal and rotated (``body_inertia``, ``body_iquat``) and whose hinges are
    off the body origins (``jnt_pos``): frames the builder must carry over, which the biped's
    own model (all identity, anchors at the origins) does not exercise."""
    rng = np.random.default_rng(seed)
    m = copy.copy(model)
    for b in range(1, m.nbody):
        for field in ("body_quat", "body_iquat"):
            q = rng.normal(size=4)
            getattr(m, field)[b] = q / np.linalg.norm(q)
        m.body_inertia[b] *= rng.uniform(0.5, 1.5, 3)
    m.jnt_pos[3:] = rng.uniform(-0.02, 0.02, (m.njnt - 3, 3))  # hinges off the body origins
    # The compiler's shortcuts (a body whose inertial frame is its own frame, a "simple" body
    # or dof) no longer hold: off, MuJoCo takes the general path for every body.
    m.body_sameframe[:] = 0
    m.body_simple[:] = 0
    m.dof_simplenum[:] = 0
    return m


@pytest.mark.parametrize("rotated", [False, True], ids=["model", "rotated frames"])
def test_drakes_rigid_body_model_is_mujocos(drake, rotated):
    """The rigid-body dynamics of the plant built from the MjModel are MuJoCo's: the mass
    matrix (armature included, as Drake's reflected rotor inertia) and the bias forces
    (Coriolis, centrifugal and gravity: MuJoCo's qfrc_bias = C(q, v) v - tau_g(q)) at random
    states, to round-off; on the biped's model and on a copy with rotated body frames and
    rotated, unequal inertias."""
    model = _rotated(load_model(SPEC)) if rotated else load_model(SPEC)
    plant = drake.build_plant(model, drake.DrakeContact(1e4, 1.0))
    d = mujoco.MjData(model)
    for qpos, qvel, _ in _random_states(model, 5):
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(model, d)
        m_mj = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, d, m_mj)
        plant.set_state(qpos, qvel)
        p, c = plant.plant, plant.plant_context
        m_dk = p.CalcMassMatrix(c)[np.ix_(plant.v_index, plant.v_index)]
        bias = (p.CalcBiasTerm(c) - p.CalcGravityGeneralizedForces(c))[plant.v_index]
        np.testing.assert_allclose(m_dk, m_mj, rtol=0, atol=1e-14)
        np.testing.assert_allclose(bias, d.qfrc_bias, rtol=0, atol=1e-12)
    assert np.isclose(p.CalcTotalMass(c), model.body_mass.sum(), rtol=1e-15)


def test_one_step_in_the_air_is_mujocos_euler_step(drake):
    """Without contact (the robot high in the air, gravity on, the servos driving), one Drake
    step is MuJoCo's semi-implicit Euler step to round-off: with the joint damping explicit
    (the default), the model's own integrator (eulerdamp off); with Drake's implicit joint
    damping, MuJoCo's Euler with eulerdamp on. The two integrators differ by far more than
    round-off, so each comparison can fail."""
    model = load_model(SPEC)
    implicit_mj = copy.copy(model)
    implicit_mj.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    plants = {damping: drake.build_plant(model, drake.DrakeContact(1e4, 1.0, damping=damping))
              for damping in drake.DAMPING}
    for qpos, qvel, ctrl in _random_states(model, 3, seed=1):
        explicit = _mujoco_step(model, qpos, qvel, ctrl)
        implicit = _mujoco_step(implicit_mj, qpos, qvel, ctrl)
        assert np.abs(explicit[1] - implicit[1]).max() > 1e-3  # the laws are distinguishable
        for damping, want in (("explicit", explicit), ("implicit", implicit)):
            plant = plants[damping]
            plant.set_state(qpos, qvel)
            plant.step(ctrl, 1)
            got = plant.state()
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-14)
            np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)


def test_every_step_is_one_drake_update_per_substep(drake):
    """The simulator advances by whole updates: after each of 300 steps of 3 substeps (a time
    step of 5/3 ms, whose multiples round) exactly 3 more plant updates have run, none skipped
    or doubled by the rounding of the update times."""
    model = load_model(SPEC)
    plant = drake.build_plant(model, drake.DrakeContact(1e4, 1.0, substeps=3))
    qpos, qvel, ctrl = _random_states(model, 1, seed=3, height=0.3)[0]
    plant.set_state(qpos, qvel)
    counts = []
    for _ in range(300):
        plant.step(ctrl, 3)
        counts.append(plant.simulator.get_num_unrestricted_updates()
                      + plant.simulator.get_num_discrete_updates())
    assert counts == list(range(3, 901, 3))
    assert plant.context.get_time() == pytest.approx(300 * model.opt.timestep, abs=1e-12)


def test_a_push_acts_as_mujocos_xfrc_applied(drake):
    """A force and a torque on the torso (MuJoCo's xfrc_applied: world frame, at the body's
    centre of mass; how the robots' pushes reach the rollouts) give the state of MuJoCo's step
    with them, to round-off, and it differs from the step without them."""
    model = load_model(SPEC)
    plant = drake.build_plant(model, drake.DrakeContact(1e4, 1.0))
    xfrc = np.zeros((model.nbody, 6))
    xfrc[model.body("torso").id] = (7.0, 0.0, -3.0, 0.0, 0.4, 0.0)
    qpos, qvel, ctrl = _random_states(model, 1, seed=2)[0]
    want = _mujoco_step(model, qpos, qvel, ctrl, xfrc)
    plant.set_state(qpos, qvel)
    plant.set_xfrc(xfrc.ravel())
    plant.step(ctrl, 1)
    got = plant.state()
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
    assert np.abs(want[1] - _mujoco_step(model, qpos, qvel, ctrl)[1]).max() > 0.05


def test_the_calibration_measures_the_robot_at_rest_carrying_its_weight(matched):
    """The calibration's measurement (MuJoCo only): after the settling the robot is at rest
    (joint speeds below 0.05), its foot spheres carry its weight (sum of normal forces = m g,
    to 1 %), and the matched stiffness and dissipation do not hang on the settling time or the
    velocity difference (within 1 % for 2 s of settling and a 10x larger difference)."""
    from edagait_jax.sim.contact_match import matched_contact
    from edagait_jax.sim.controls import make_cycle_fn

    model = load_model(SPEC)
    weight = model.body_mass.sum() * -model.opt.gravity[2]
    assert matched.speed < 0.05
    assert matched.force.sum() == pytest.approx(weight, rel=0.01)
    assert np.all(matched.penetration > 0) and matched.penetration.size == 4
    targets, qpos, _ = make_cycle_fn(SPEC, TIMING)(nominal_decision(SPEC, TIMING))
    other = matched_contact(model, qpos, targets[0], settle_s=2.0, dv=1e-2)
    assert other.stiffness == pytest.approx(matched.stiffness, rel=0.01)
    assert other.dissipation == pytest.approx(matched.dissipation, rel=0.01)


def test_the_committed_calibration_is_the_librarys(matched):
    """docs/data/contact_calibration.json (experiments/studies/contact_calibration.py's output, the
    numbers of docs/transfer.md) holds the stiffness and dissipation the library computes now
    (to 1e-9): a change of the model or of MuJoCo that moves them fails here."""
    import json

    doc = json.loads((REPO / "docs" / "data" / "contact_calibration.json").read_text())
    assert doc["stiffness"] == pytest.approx(matched.stiffness, rel=1e-9)
    assert doc["dissipation"] == pytest.approx(matched.dissipation, rel=1e-9)
    np.testing.assert_allclose(doc["mujoco_penetration_m"], matched.penetration, rtol=1e-9)


def test_the_matched_contact_sinks_drake_as_deep_as_mujoco(drake, matched):
    """The calibration's law: Drake standing with the matched stiffness sinks as deep on
    average as MuJoCo (mean penetration within 3 %; the 4x stiffer contact a quarter of it,
    so the check can tell)."""
    from edagait_jax.sim.contact_match import standing_state
    from edagait_jax.sim.controls import make_cycle_fn

    model = load_model(SPEC)
    targets, qpos, _ = make_cycle_fn(SPEC, TIMING)(nominal_decision(SPEC, TIMING))
    d = standing_state(model, qpos, targets[0], 1.0)

    def mean_depth(q):
        e = mujoco.MjData(model)
        e.qpos[:] = q
        mujoco.mj_kinematics(model, e)
        spheres = [g for g in range(model.ngeom) if model.geom_contype[g]]
        return np.mean([model.geom_size[g, 0] - e.geom_xpos[g, 2] for g in spheres])

    depths = []
    for scale in (1.0, 4.0):
        plant = drake.build_plant(model, drake.DrakeContact(scale * matched.stiffness,
                                                            matched.dissipation))
        plant.set_state(qpos, np.zeros(model.nv))
        for _ in range(200):
            plant.step(targets[0], 1)
        depths.append(mean_depth(plant.state()[0]))
    assert depths[0] == pytest.approx(mean_depth(d.qpos), rel=0.03)
    assert depths[1] == pytest.approx(depths[0] / 4, rel=0.1)


def test_the_nominal_gait_walks_10_steps_in_drake(drake, matched):
    """The nominal gait (nominal_decision -> targets) transfers: at the matched contact it
    walks 10 steps in Drake as in MuJoCo, and covers the same distance to 5 %."""
    from edagait_jax.sim.replay import Replay

    x = nominal_decision(SPEC, TIMING)[None]
    contact = drake.DrakeContact(matched.stiffness, matched.dissipation)
    dk = drake.DrakeReplay(SPEC, TIMING, 10, contact=contact)(x)
    mj = Replay(SPEC, TIMING, 10)(x)
    assert mj.walks[0] and dk.walks[0] and dk.steps_walked[0] == 10
    assert dk.distance[0] == pytest.approx(mj.distance[0], rel=0.05)


def test_robots_are_simulated_on_their_own_models(drake, matched):
    """On robots, each rollout runs on a Drake plant built from that robot's perturbed MjModel
    (its mass and its gravity, the floor slope, which differ from the model's), and the
    replay's results have the shape [G, M]."""
    from edagait_jax.robots import check_robots, perturbed_model

    robots = check_robots(SPEC, 2, 12345)
    replay = drake.DrakeReplay(SPEC, TIMING, 1, contact=drake.DrakeContact(
        matched.stiffness, matched.dissipation))
    res = replay(nominal_decision(SPEC, TIMING)[None], robots)
    assert res.steps_walked.shape == (1, 2)
    built = replay.native.plants()
    assert len(built) == 2
    for i, (_, plant) in enumerate(built):
        m = perturbed_model(replay.model, robots, i)
        assert m.body_mass.sum() != pytest.approx(replay.model.body_mass.sum(), rel=1e-6)
        assert plant.plant.CalcTotalMass(plant.plant_context) == pytest.approx(
            m.body_mass.sum(), rel=1e-12)
        np.testing.assert_allclose(plant.plant.gravity_field().gravity_vector(), m.opt.gravity,
                                   rtol=1e-15)
        assert not np.allclose(m.opt.gravity, replay.model.opt.gravity)


def test_transfer_prints_both_engines(drake, capsys):
    """``edagait transfer`` of a gait file: one MuJoCo row and one Drake row per stiffness
    scale, each with the steps walked (here all 2 of 2)."""
    assert main(["transfer", str(GAIT), "--engine", "drake", "--steps", "2",
                 "--stiffness-scale", "1", "4"]) == 0
    out = capsys.readouterr().out
    rows = [ln.split() for ln in out.splitlines() if ln.strip().startswith(("mujoco", "drake"))]
    assert [r[0] for r in rows] == ["mujoco", "drake", "drake"], out
    assert [r[1] for r in rows[1:]] == ["1", "4"]
    assert all(r[-2] == "2" for r in rows), out


def _one_error_line(capsys, argv) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1, err
    return err


def test_transfer_without_the_extra_is_one_line(monkeypatch, capsys):
    """Without pydrake: one line naming the extra's install command, status 2, nothing run."""
    monkeypatch.setitem(sys.modules, "pydrake", None)
    err = _one_error_line(capsys, ["transfer", str(GAIT), "--engine", "drake"])
    assert "pip install 'edagait_jax[drake]'" in err


@pytest.mark.parametrize("case", ["missing", "not json", "options", "scale"])
def test_transfer_bad_input_is_one_line(tmp_path, capsys, case):
    """A missing or malformed gait file, or options that do not go together: one line
    ``edagait: error: ...``, status 2 (with Drake installed or not: a bad file is refused
    before the engine is needed where Drake is there, the extra named where it is not)."""
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    argv = {"missing": ["transfer", str(tmp_path / "none.json")],
            "not json": ["transfer", str(bad)],
            "options": ["transfer", str(GAIT), "--seed", "3"],
            "scale": ["transfer", str(GAIT), "--stiffness-scale", "inf"]}[case]
    err = _one_error_line(capsys, argv)
    assert err.startswith("edagait: error: ")


class _LeftPipe(io.TextIOBase):
    """A stdout whose reader has left: every write raises BrokenPipeError, as a pipe's does."""

    def write(self, text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")


def test_transfer_into_a_pipe_whose_reader_left_ends_quietly(drake, capsys, monkeypatch):
    """``edagait transfer ... | head`` with the reader gone: status 141, nothing on stderr (the
    convention of every command, tests/test_no_traceback.py)."""
    capsys.readouterr()
    monkeypatch.setattr(sys, "stdout", _LeftPipe())
    rc = main(["transfer", str(GAIT), "--steps", "1"])
    assert rc == 141 and capsys.readouterr().err == ""


def test_a_backward_push_makes_the_nominal_gait_fall_in_both_engines(drake, matched):
    """The robots' pushes reach Drake's rollouts as the native replay applies them: an 8-step
    replay, a -20 N push of 0.1 s from mid-replay (2 N*s on the 2 kg robot; the case of
    tests/test_robust.py): in both engines the unpushed robot walks, the pushed one walks
    until the push and then falls."""
    from edagait_jax import robots as rb
    from edagait_jax.sim.replay import Replay

    x = nominal_decision(SPEC, TIMING)[None]
    ps = rb.zero(2).replace(push_force=np.array([0.0, -20.0]), push_at=np.full(2, 0.5))
    contact = drake.DrakeContact(matched.stiffness, matched.dissipation)
    for res in (Replay(SPEC, TIMING, 8)(x, ps), drake.DrakeReplay(SPEC, TIMING, 8,
                                                                  contact=contact)(x, ps)):
        assert bool(res.walks[0, 0]) and not bool(res.walks[0, 1])
        assert 4 <= int(res.steps_walked[0, 1]) < 8


def test_transfer_on_the_checks_robots_gives_both_shares_with_wilson_intervals(drake, capsys):
    """``edagait transfer --robots N``: on the robustness check's N robots (the file's check
    seed) each engine's share with its 95 % Wilson interval (robust.wilson_interval: k of N
    walked) and the robots the engines agree on."""
    import json

    from edagait_jax.robust import wilson_interval

    assert main(["transfer", str(GAIT), "--robots", "3", "--steps", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "robots" and doc["robots"] == 3 and doc["seed"] == 12345
    (gait,) = doc["gaits"]
    assert [r["engine"] for r in gait["rows"]] == ["mujoco", "drake"]
    for r in gait["rows"]:
        assert r["robots"] == 3 and 0 <= r["walked"] <= 3
        assert r["ci95"] == pytest.approx(list(wilson_interval(r["walked"], 3)))
    assert 0 <= gait["agree"] <= 3


def test_a_robot_on_a_stiffer_mujoco_floor_gets_a_stiffer_drake_floor(drake, matched):
    """The contact perturbation (MuJoCo's floor f times as stiff: the standing robot sinks 1/f
    as deep) reaches Drake: the plant of a robot at f = 4 gets about 4x the matched stiffness
    (its own matched value, to 2 %), the robot at f = 1 exactly the matched contact; a heavier
    robot (masses 1.2x, the floor unchanged) keeps the floor's stiffness, exactly."""
    from edagait_jax import robots as rb

    replay = drake.DrakeReplay(SPEC, TIMING, 1, contact=drake.DrakeContact(
        matched.stiffness, matched.dissipation))
    robots = rb.zero(3).replace(contact_stiffness=np.array([1.0, 4.0, 1.0]),
                                mass_scale=np.array([[1.0] * 7, [1.0] * 7, [1.2] * 7]))
    replay(nominal_decision(SPEC, TIMING)[None], robots)
    (_, p1), (_, p4), (_, heavy) = replay.native.plants()
    assert p1.contact == replay.contact and heavy.contact == replay.contact
    assert p4.contact.stiffness == pytest.approx(4 * matched.stiffness, rel=0.02)
    assert p4.contact.dissipation != matched.dissipation
