"""Model, kinematics and gait parameterization, checked against independent references.

References: MuJoCo's own forward kinematics (``mj_kinematics`` -> ``xipos``), scipy's periodic
cubic spline, and the geometry the nominal gait was built from.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from edagait_jax.biped import gait as G
from edagait_jax.biped.kinematics import leg_ik, make_forward_kinematics
from edagait_jax.biped.model import build_mjcf, check_model, foot_contact_points, load_model
from edagait_jax.biped.spec import JOINT_NAMES, BipedSpec
from edagait_jax.sim.controls import actuator_limits, make_controls_fn, make_cycle_fn

SPEC = BipedSpec()
GAIT = G.GaitConfig()


def test_model_matches_the_papers_section_vi():
    m = load_model(SPEC)
    check_model(m)
    # Link masses of section VI: M3 = 1, M1 = M2 = 0.2, M0 = 0.1 kg, total 2.0 kg.
    np.testing.assert_allclose(m.body_mass[1:], [1.0, 0.2, 0.2, 0.1, 0.2, 0.2, 0.1])
    # Servo torque 30 kg*cm = 2.94 N*m, joint angles in radians (not degrees).
    np.testing.assert_allclose(m.actuator_forcerange, [[-2.942, 2.942]] * 6, atol=1e-3)
    assert m.jnt_range[3:].max() < 3.2, "joint ranges look like degrees"
    assert [m.actuator(i).name for i in range(m.nu)] == list(JOINT_NAMES)


def test_total_mass_option_scales_to_the_robot_weight():
    spec = BipedSpec(total_mass=4.6)
    m = load_model(spec)
    assert m.body_mass.sum() == pytest.approx(4.6, rel=1e-6)
    # Proportions kept: the torso is still half the robot.
    assert m.body_mass[1] / m.body_mass.sum() == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [dict(thigh_length=-0.1), dict(total_mass=0.0),
                                 dict(hip_range=(1.0, -1.0)), dict(solver="PGS"),
                                 dict(heel_length=0.2)])
def test_spec_rejects_bad_values(bad):
    with pytest.raises(ValueError, match=list(bad)[0]):
        BipedSpec(**bad)


def test_forward_kinematics_matches_mujoco():
    """Our planar FK (used for the ZMP) equals MuJoCo's body CoM positions for random poses."""
    m = load_model(SPEC)
    d = mujoco.MjData(m)
    fk = jax.jit(make_forward_kinematics(SPEC))
    rng = np.random.default_rng(0)
    (hx, hz), (tx, tz) = foot_contact_points(SPEC)
    for _ in range(20):
        q = np.concatenate([rng.normal(0, 0.1, 2), rng.normal(0, 0.5, 1), rng.uniform(-1, 1, 6)])
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        k = fk(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(np.asarray(k.com), d.xipos[1:, [0, 2]], atol=2e-6)
        heel_l = d.geom("heel_l").xpos[[0, 2]]
        toe_r = d.geom("toe_r").xpos[[0, 2]]
        np.testing.assert_allclose(np.asarray(k.foot_points[0]), heel_l, atol=2e-6)
        np.testing.assert_allclose(np.asarray(k.foot_points[3]), toe_r, atol=2e-6)


def test_leg_ik_inverts_forward_kinematics():
    fk = make_forward_kinematics(SPEC)
    hip, knee, ankle = leg_ik(SPEC, (0.0, 0.18), (0.03, 0.04))
    q = jnp.array([0.0, 0.18, 0.0, hip, knee, ankle, 0.0, 0.0, 0.0])
    k = fk(q)
    ankle_pos = k.foot_points[0] + jnp.array([SPEC.heel_length - SPEC.contact_radius, 0.0])
    np.testing.assert_allclose(np.asarray(ankle_pos), [0.03, 0.04 - SPEC.ankle_height
                                                       + SPEC.contact_radius], atol=1e-6)
    assert float(k.theta[3]) == pytest.approx(0.0, abs=1e-6)  # sole parallel to the floor
    with pytest.raises(ValueError, match="out of reach"):
        leg_ik(SPEC, (0.0, 0.3), (0.0, 0.0))


def test_periodic_spline_matches_scipy():
    knots = GAIT.knot_times
    period = 2 * GAIT.step_time
    rng = np.random.default_rng(1)
    y = rng.normal(size=(6, 3))
    spline = G.periodic_cubic_spline(knots, jnp.asarray(y), period)
    ref = CubicSpline(np.append(knots, period), np.vstack([y, y[:1]]), bc_type="periodic")
    t = np.linspace(0, 2 * period, 401)
    for der in (0, 1, 2):
        got = np.asarray(G.spline_eval(spline, jnp.asarray(t), der))
        np.testing.assert_allclose(got, ref(np.mod(t, period), der), atol=2e-4 * (1 + 10 * der))


def test_spline_is_c2_at_the_knots_and_periodic():
    knots = GAIT.knot_times
    period = 2 * GAIT.step_time
    y = jnp.asarray(np.random.default_rng(2).normal(size=(6, 3)))
    s = G.periodic_cubic_spline(knots, y, period)
    eps = 1e-5
    for tk in list(knots) + [period]:
        for der in (0, 1, 2):
            left = G.spline_eval(s, jnp.array([tk - eps]), der)
            right = G.spline_eval(s, jnp.array([tk + eps]), der)
            np.testing.assert_allclose(left, right, atol=5e-3 * (1 + 50 * der))
    np.testing.assert_allclose(G.spline_eval(s, jnp.asarray(knots)), y, atol=1e-5)


def test_legs_swap_roles_from_one_step_to_the_next():
    """Right leg at t equals the left leg at t + T: the gait mirrors every step."""
    targets = G.make_target_fn(GAIT)
    x = jnp.asarray(G.nominal_decision(SPEC, GAIT))
    t = jnp.linspace(0, 2 * GAIT.step_time, 50, endpoint=False)
    q, _ = targets(x, t)
    q_shift, _ = targets(x, t + GAIT.step_time)
    np.testing.assert_allclose(q[:, 3:], q_shift[:, :3], atol=1e-5)
    # Key poses are hit: left leg at 0, Ta, Ta+Tb is the swing role, at T.. the stance role.
    q_k, _ = targets(x, jnp.asarray(GAIT.knot_times))
    np.testing.assert_allclose(q_k[:3, :3], np.asarray(x).reshape(3, 2, 3)[:, 0], atol=1e-5)
    np.testing.assert_allclose(q_k[3:, :3], np.asarray(x).reshape(3, 2, 3)[:, 1], atol=1e-5)


def test_nominal_gait_follows_its_hip_and_foot_path():
    """FK of the nominal key poses puts feet where the IK was asked to put them."""
    fk = make_forward_kinematics(SPEC)
    x = G.nominal_decision(SPEC, GAIT).reshape(3, 6)
    s = GAIT.step_length
    for k, (swing_x, swing_sole) in enumerate([(-s, 0.0), (0.0, GAIT.clearance), (s, 0.0)]):
        q = jnp.concatenate([jnp.array([0.0, GAIT.hip_height, 0.0]), jnp.asarray(x[k])])
        kin = fk(q)
        r = SPEC.contact_radius
        sole = np.asarray(kin.foot_points[:, 1]) - r
        np.testing.assert_allclose(sole[2:], 0.0, atol=1e-6)  # stance foot flat on the floor
        np.testing.assert_allclose(sole[:2], swing_sole, atol=1e-6)  # swing sole height
        ankle_x = float(kin.foot_points[0, 0]) + SPEC.heel_length - r
        hip_x = -s / 2 + s * [0, GAIT.t_a, GAIT.t_a + GAIT.t_b][k] / GAIT.step_time
        assert ankle_x - (float(kin.foot_points[2, 0]) + SPEC.heel_length - r) == pytest.approx(
            swing_x, abs=1e-6)
        assert hip_x > -s  # sanity of the path


def test_decision_layout_is_documented():
    assert G.NUM_DIMS == 18 == len(G.DECISION_NAMES)
    assert G.DECISION_NAMES[0] == "toe_off.swing.hip"
    assert G.DECISION_NAMES[-1] == "heel_strike.stance.ankle"
    lo, hi = G.decision_bounds(SPEC)
    assert lo.shape == hi.shape == (18,)
    x = G.nominal_decision(SPEC, GAIT)
    assert np.all((x > lo) & (x < hi)), "nominal gait must respect the joint limits (GC2)"


def test_gait_config_validation():
    with pytest.raises(ValueError, match="t_a"):
        G.GaitConfig(t_a=-0.1)
    with pytest.raises(ValueError, match="samples_per_step"):
        G.GaitConfig(samples_per_step=7).sample_stride(SPEC.timestep)
    with pytest.raises(ValueError, match="clearance"):
        G.GaitConfig(clearance=0.05, max_clearance=0.03)


def test_mjcf_is_radian_and_parses():
    xml = build_mjcf(SPEC)
    assert '<compiler angle="radian"' in xml
    mujoco.MjModel.from_xml_string(xml)


def test_actuator_limits_are_the_models_ctrlrange():
    lo, hi = actuator_limits(SPEC)
    np.testing.assert_array_equal(np.stack([lo, hi], axis=1), load_model(SPEC).actuator_ctrlrange)


def test_gait_file_cycle_is_what_the_simulators_are_driven_with():
    """The cycle of a gait file (sim/controls.make_cycle_fn) and the simulators' controls over
    the first two steps: the same initial state, and targets within float32 rounding (the cycle's
    times are float32 arithmetic, its clipping float64; see make_cycle_fn), limits included."""
    gait = GAIT.replace(num_steps=2)
    rng = np.random.default_rng(0)
    x = (G.nominal_decision(SPEC, gait) + rng.normal(0.0, 0.5, (4, 18))).astype(np.float32)
    x[0] = np.nan  # NaN -> 0, then clipped
    ctrl, qpos, qvel = jax.jit(jax.vmap(make_controls_fn(SPEC, gait)))(jnp.asarray(x))
    cycle = make_cycle_fn(SPEC, gait)
    lo, hi = actuator_limits(SPEC)
    clipped = 0
    for i in range(len(x)):
        q_c, qpos_c, qvel_c = cycle(x[i])
        assert q_c.shape == ctrl.shape[1:] and q_c.dtype == np.float64
        assert np.all((q_c >= lo) & (q_c <= hi))
        clipped += np.count_nonzero((q_c == lo) | (q_c == hi))
        np.testing.assert_allclose(q_c, np.asarray(ctrl[i]), rtol=0, atol=1e-5)  # 1.4e-6 seen
        np.testing.assert_allclose(qpos_c, np.asarray(qpos[i]), rtol=0, atol=1e-6)
        np.testing.assert_allclose(qvel_c, np.asarray(qvel[i]), rtol=0, atol=1e-5)
    assert clipped > 0, "the gaits must exercise the target clipping"
