"""Physics of the simulated biped, in both backends (native MuJoCo in float64, MJX in float32).

Laws checked: a robot standing still has its ZMP (eqs. 9-10, from link accelerations) and its
centre of pressure (from the floor's contact forces) at its centre of mass projected on the
floor; while walking, ZMP = CoP whenever the feet are the only contacts (Newton-Euler for the
whole robot); the force balance FC1 (eq. 6) holds; the nominal gait walks 10 steps; absurd gaits
get finite costs ranked behind the nominal; both backends agree on the nominal and on ranking.

One simulation per backend serves every test (``_run`` is cached): 6 named decisions and
NUM_PERTURBED gaits from N(nominal, 0.02 rad), 10 walking steps, so MJX compiles once.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax.agreement import compare, scored
from edagait_jax.benchmark import solver_spec
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.objective import constraints as C
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.objective.zmp import centre_of_pressure, link_mass_inertia, zmp_x
from edagait_jax.problem import BipedProblem
from edagait_jax.sim.precision import x64_scope

# The solver settings under test (default: the library's); the GPU benchmark reruns this file
# with EDAGAIT_TEST_SOLVER set to each setting it reports, e.g. "Newton1/4", with
# EDAGAIT_TEST_JOINT_LIMITS=0 for the model without joint-limit rows and EDAGAIT_TEST_PRECISION
# for MJX's numerics (default "auto").
SPEC = dataclasses.replace(solver_spec(os.environ.get("EDAGAIT_TEST_SOLVER", "Newton2/4")),
                           joint_limits=os.environ.get("EDAGAIT_TEST_JOINT_LIMITS", "1") != "0")
PRECISION = os.environ.get("EDAGAIT_TEST_PRECISION", "auto")
STEPS = 10
GAIT10 = GaitConfig(num_steps=STEPS)
# Standing: every key pose the same symmetric crouch with flat feet (ankle = knee - hip).
STAND = np.tile([0.3, 0.6, 0.3], 6)
NAMES = ["nominal", "standing", "all_lower", "all_upper", "huge", "nan"]
NUM_PERTURBED = 160  # 4 blocks of 40 for the Q-best overlap
SIGMA = 0.02  # the EDA's sigma0


def _population(problem):
    x = [problem.nominal(), STAND, problem.lower, problem.upper, np.full(18, 1e6),
         np.full(18, np.nan)]
    rng = np.random.default_rng(0)
    x += list(problem.nominal() + rng.normal(0.0, SIGMA, (NUM_PERTURBED, 18)))
    return np.asarray(x, np.float32)


_RUNS: dict = {}


def _run(backend):
    if backend not in _RUNS:
        _RUNS[backend] = _simulate(backend)
    return _RUNS[backend]


def _simulate(backend):
    problem = BipedProblem(spec=SPEC, gait=GAIT10, backend=backend, precision=PRECISION)
    x = _population(problem)
    if backend == "mjx":
        with x64_scope(problem.precision):  # float64 MJX (the GPU default) runs in this scope
            traj = jax.device_get(jax.jit(jax.vmap(problem.trajectory_fn()))(jnp.asarray(x)))
    else:
        traj = problem.native_trajectories(x)
    metrics = jax.jit(jax.vmap(problem.gait_metrics))(jnp.asarray(x), traj)
    return problem, x, jax.device_get(traj), jax.device_get(metrics)


@pytest.fixture(scope="module", params=["mujoco", "mjx"])
def sim(request):
    return _run(request.param)


@pytest.fixture(scope="module")
def both():
    return _run("mujoco"), _run("mjx")


def _zmp_cop_com(problem, traj, i):
    masses, inertias = link_mass_inertia(problem.spec)
    zmp, _ = jax.vmap(lambda c, a, t: zmp_x(masses, inertias, c, a, t))(
        traj.com[i], traj.com_acc[i], traj.theta_acc[i])
    cop, fz = centre_of_pressure(traj.contact_force[i], traj.contact_pos[i])
    com_x = np.sum(masses[None] * traj.com[i][..., 0], axis=1) / masses.sum()
    return np.asarray(zmp), np.asarray(cop), com_x, np.asarray(fz)


def test_standing_robot_zmp_and_cop_at_the_com_projection(sim):
    problem, _, traj, _ = sim
    zmp, cop, com_x, fz = _zmp_cop_com(problem, traj, NAMES.index("standing"))
    settled = traj.time[1] > 2.0  # after 2 s of standing (the servos ring down first)
    weight = np.sum(link_mass_inertia(problem.spec)[0]) * 9.81
    np.testing.assert_allclose(fz[settled], weight, rtol=1e-2)  # the floor carries the weight
    assert np.max(np.abs(zmp[settled] - com_x[settled])) < 1e-3  # 1 mm
    assert np.max(np.abs(cop[settled] - com_x[settled])) < 1e-3
    # It really stands still: every joint and root speed under 0.02 rad/s (0.3 % of the servo's
    # 6.54 rad/s) once settled. Measured: the position servos' residual ringing on the contacts
    # peaks at 0.0068 rad/s natively, 0.0079 in float32 MJX (CPU), 0.0102 in float64 MJX (H100).
    assert np.max(np.abs(traj.qvel[1][settled])) < 2e-2


def test_nominal_gait_walks_ten_steps(sim):
    problem, _, traj, metrics = sim
    i = NAMES.index("nominal")
    h = traj.torso_height[i]
    assert np.all(h > 0.7 * h[0]), "torso fell below 70% of its standing height"
    assert np.max(np.abs(traj.torso_pitch[i])) < np.pi / 4, "torso pitched beyond 45 degrees"
    distance = traj.qpos[i, -1, 0] - traj.qpos[i, 0, 0]
    assert distance > 0.5 * STEPS * problem.gait.step_length
    assert metrics["steps_walked"][i] == STEPS
    assert metrics["violation"][i] == 0.0, "the nominal gait must be feasible"


def test_zmp_equals_cop_while_the_stance_foot_is_flat(sim):
    """Measured: max |ZMP - CoP| about 0.3 mm (native) and 2 mm (MJX) over flat-foot samples."""
    problem, _, traj, _ = sim
    i = NAMES.index("nominal")
    zmp, cop, _, fz = _zmp_cop_com(problem, traj, i)
    found = traj.contact_found[i]
    left_flat, right_flat = found[:, :2].all(1), found[:, 2:].all(1)
    left_off, right_off = ~found[:, :2].any(1), ~found[:, 2:].any(1)
    flat_single = (left_flat & right_off) | (right_flat & left_off)
    assert flat_single.sum() >= 20
    gap = np.abs(zmp - cop)[flat_single]
    tol = 1e-3 if problem.backend == "mujoco" else 5e-3
    assert np.max(gap) < tol, f"max |ZMP - CoP| = {np.max(gap):.2e} m"


def test_force_balance_fc1():
    """Eq. 6: sum m_i a_i = f_R + f_L + sum m_i g (native MuJoCo, float64 physics)."""
    problem, _, traj, _ = _run("mujoco")
    masses = jnp.asarray(link_mass_inertia(problem.spec)[0])
    i = NAMES.index("nominal")
    r = np.asarray(C.fc1_residual(masses, traj.com_acc[i], traj.contact_force[i], 9.81))
    weight = float(masses.sum()) * 9.81
    assert np.median(r) / weight < 1e-4
    assert np.mean(r) / weight < 5e-3


def test_absurd_decisions_get_finite_costs_behind_the_nominal(sim):
    problem, x, _, metrics = sim
    problem.reference = (float(metrics["zmp_dev"][0]), float(metrics["torque"][0]))
    fitness, _ = problem.cost({k: jnp.asarray(v) for k, v in metrics.items()})
    fitness = np.asarray(fitness)
    assert np.all(np.isfinite(fitness)), fitness
    assert fitness[0] == pytest.approx(1.0)  # nominal: beta_f + beta_g
    for name in ("all_lower", "all_upper", "huge", "nan"):
        assert fitness[NAMES.index(name)] > fitness[0], name
    assert fitness[NAMES.index("huge")] >= INFEASIBLE  # outside the joint limits: infeasible


def test_backends_agree_on_the_nominal_and_on_ranking(both):
    """MJX ranks perturbed gaits as native MuJoCo does (the decision the EDA takes from them).

    Over NUM_PERTURBED = 160 gaits from N(nominal, 0.02 rad), both backends normalized by the
    native nominal gait (edagait_jax.agreement, the statistics of
    experiments/diagnostics/backend_agreement.py):

    * feasibility agreement >= 0.9: the feasible / infeasible verdicts mostly coincide;
    * Spearman of the fitness (eq. 12 with the feasibility-first rule) over all gaits >= 0.85;
    * Spearman of the raw eq. 12 cost over the jointly feasible gaits >= 0.5 (needs >= 30 of
      them). It is modest even on a CPU: the torque term ranks alike (Spearman 0.99) but the
      ZMP term, from differentiated link accelerations, less so (0.76); 0.5 over >= 30 gaits is
      still far from chance (p < 0.005);
    * mean overlap of the 20 best of each block of 40 >= 0.8 and worst block >= 0.7: the
      EDA selects mostly the same gaits (eq. 14).

    Measured, MJX on the 2-core CPU against native (160 gaits): feasibility agreement 0.97,
    Spearman of the fitness 0.91, of the cost 0.75 (48 jointly feasible), overlap mean 0.925 /
    worst 0.90, same best gait. On an H100 at JAX's
    default TF32 matmuls the project measured (400 gaits, 4 steps) overlap 0.74 / worst 0.55
    and Spearman 0.82: the overlap and fitness criteria reject that, while ``precision=
    "highest"`` (0.91 / 0.85, 0.95) passes them. Ten gaits, as this test used, could not tell
    one from the other.
    """
    (p_nat, _, _, m_nat), (p_mjx, _, _, m_mjx) = both
    i = NAMES.index("nominal")
    # Raw eq. 12 terms of the nominal gait, float64 native vs float32 MJX.
    assert m_mjx["torque"][i] == pytest.approx(m_nat["torque"][i], rel=0.03)
    assert m_mjx["zmp_dev"][i] == pytest.approx(m_nat["zmp_dev"][i], rel=0.15)
    # One normalization (the native one) for both, then compare the perturbed population.
    ref = (float(m_nat["zmp_dev"][i]), float(m_nat["torque"][i]))
    perturbed = slice(len(NAMES), None)
    nat = scored(p_nat, {k: v[perturbed] for k, v in m_nat.items()}, ref)
    mjx = scored(p_mjx, {k: v[perturbed] for k, v in m_mjx.items()}, ref)
    nominal = scored(p_mjx, {k: v[i:i + 1] for k, v in m_mjx.items()}, ref)
    assert nominal["cost"][0] == pytest.approx(1.0, rel=0.1)
    a = compare(nat, mjx, block=40, q=20)
    summary = {k: a[k] for k in ("feasibility_agreement", "spearman_fitness",
                                 "spearman_cost_feasible", "num_jointly_feasible",
                                 "overlap_mean", "overlap_worst", "same_best")}
    assert a["num_blocks"] == NUM_PERTURBED // 40
    assert a["feasibility_agreement"] >= 0.9, summary
    assert a["spearman_fitness"] >= 0.85, summary
    assert a["num_jointly_feasible"] >= 30, summary
    assert a["spearman_cost_feasible"] >= 0.5, summary
    assert a["overlap_mean"] >= 0.8, summary
    assert a["overlap_worst"] >= 0.7, summary


def test_initial_contacts_are_active_and_the_first_step_is_the_same_in_both_backends():
    """The initial pose starts every foot contact ``spec.initial_penetration`` deep (10 um), so
    its constraint set is defined, not the sign of a rounding error: native MuJoCo's and MJX's
    forward dynamics (the same equations of motion, float64) give the same accelerations in the
    first state of a rollout. With the feet exactly on the floor MJX saw two of the four contacts
    inactive (about +-1e-17 m) and its first accelerations differed by tens of rad/s^2."""
    import mujoco
    from mujoco import mjx

    from edagait_jax.biped.gait import make_initial_state, nominal_decision
    from edagait_jax.biped.model import load_model

    spec, gait = BipedSpec(), GaitConfig()
    model = load_model(spec)
    init = make_initial_state(spec, gait)
    rng = np.random.default_rng(3)
    x0 = nominal_decision(spec, gait)
    forward = None
    for i, x in enumerate([x0] + list(x0 + rng.normal(0, 0.02, (2, x0.size)))):
        qpos, qvel = (np.asarray(v, np.float64) for v in init(jnp.asarray(x, jnp.float32)))
        d = mujoco.MjData(model)
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, qpos[3:]
        mujoco.mj_forward(model, d)
        # The nominal starts on both flat feet (heel and toe of each); a perturbed first pose
        # on its lowest sphere(s); the lowest is initial_penetration deep (to the float32
        # rounding of the pose, 0.1 um).
        assert d.ncon == 4 if i == 0 else d.ncon >= 1
        np.testing.assert_allclose(d.contact.dist[:d.ncon].min(), -spec.initial_penetration,
                                   atol=1e-7)
        with x64_scope("float64"):
            if forward is None:
                mx, forward = mjx.put_model(model), jax.jit(mjx.forward)
            qacc = np.asarray(forward(mx, mjx.put_data(model, d)).qacc)
        np.testing.assert_allclose(qacc, d.qacc, rtol=1e-6, atol=1e-6)
