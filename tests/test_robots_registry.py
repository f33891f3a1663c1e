"""The perturbation registry (edagait_jax.robots): a new perturbation is one registry entry.

Laws checked:
* a perturbation registered through :func:`edagait_jax.robots.register` alone (a toy: the joint
  damping of the leg joints raised by a drawn amount) changes the native ``MjModel`` as it says,
  draws from a stream of its own (every built-in field of a seed's robots is unchanged, bit for
  bit), and reaches MJX as a batched model field with no other edit;
* the same robots give the same per-robot metrics on native MuJoCo and on MJX (float64 on the
  CPU), to the tolerance of the two engines' agreement on perturbed robots (torque and distance
  within 2 %, the same feasibility);
* the toy matters: raising the damping changes the metrics against the same robots without it;
* the toy is trainable from the command line with no other edit: ``--set
  robust.ranges.toy_damping=...`` draws the training, confirmation and certification robots of
  ``edagait optimize`` from it (the confirmation's from the default ranges with
  ``confirm.train_ranges = false``), and the run's ``config.json`` records the range.
"""

import csv
import json

import numpy as np
import pytest

from edagait_jax import robots as rb
from edagait_jax import robust
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.problem import BipedProblem

SPEC = BipedSpec()


def _apply_damping(model, values):
    extra = np.asarray(values["extra_damping"], np.float64)
    if np.any(extra != 0):
        model.dof_damping[3:] += extra  # the six leg joints (the first three are the root)


TOY = rb.Perturbation(
    name="toy_damping", settings={"toy_damping": 0.0}, fields={"extra_damping": (6,)},
    draw=lambda rng, s, n, spec: dict(extra_damping=rng.uniform(0.0, s["toy_damping"], (n, 6))
                                      if s["toy_damping"] > 0 else np.zeros((n, 6))),
    identity=lambda n: dict(extra_damping=np.zeros((n, 6))),
    apply=_apply_damping, mjx_fields=("dof_damping",))


@pytest.fixture(scope="module")
def toy():
    rb.register(TOY)
    try:
        yield TOY
    finally:
        rb.unregister(TOY.name)


def test_the_toy_draws_from_its_own_stream_and_changes_the_model(toy):
    before = {k: np.array(v) for k, v in rb.sample(SPEC, rb.Perturbations(), 4, 3).fields.items()
              if k != "extra_damping"}
    robots = rb.sample(SPEC, rb.Perturbations(toy_damping=0.2), 4, 3)
    for k, v in before.items():
        np.testing.assert_array_equal(robots.fields[k], v, err_msg=k)
    assert np.all((robots.extra_damping > 0) & (robots.extra_damping < 0.2))
    base = load_model(SPEC)
    m = rb.perturbed_model(base, robots, 1)  # no other perturbation touches the damping
    np.testing.assert_allclose(m.dof_damping[3:], base.dof_damping[3:] + robots.extra_damping[1])
    assert "dof_damping" in rb.model_field_names()
    assert rb.model_fields(base, robots)["dof_damping"].shape == (4, base.nv)
    with pytest.raises(ValueError, match="registered already"):
        rb.register(TOY)


def test_the_toy_runs_on_both_backends_with_the_same_metrics(toy):
    gait = GaitConfig(num_steps=1)
    native = BipedProblem(gait=gait, backend="mujoco")
    mjx = BipedProblem(gait=gait, backend="mjx", precision="float64")
    x = np.stack([native.nominal(), native.nominal() + 0.01]).astype(np.float32)
    robots = rb.sample(SPEC, rb.Perturbations(toy_damping=0.05), 3, seed=1)
    nat = robust.RobustProblem(native, robots).raw_metrics_per_model(x)
    jx = robust.RobustProblem(mjx, robots).raw_metrics_per_model(x)
    assert nat["torque"].shape == (2, 3)
    np.testing.assert_allclose(jx["torque"], nat["torque"], rtol=0.02)
    np.testing.assert_allclose(jx["distance"], nat["distance"], rtol=0.02)
    np.testing.assert_array_equal(jx["violation"] > 0, nat["violation"] > 0)
    without = robots.replace(extra_damping=np.zeros((3, 6)))
    plain = robust.RobustProblem(native, without).raw_metrics_per_model(x)
    assert np.all(np.abs(plain["torque"] - nat["torque"]) > 1e-4 * np.abs(nat["torque"]))


def test_the_toy_is_trainable_with_set(toy, tmp_path):
    from edagait_jax import runs
    from edagait_jax.cli import main
    from edagait_jax.config import ConfigError, preset
    from edagait_jax.search import search_objective

    assert "robust.ranges.toy_damping" in preset("paper").keys()
    cfg = preset("paper").with_overrides({"robust.models": "2", "robust.ranges.toy_damping":
                                          "0.3", "confirm.robots": "2", "eda.backend": "mujoco"})
    obj = search_objective(runs.make_problem(cfg), cfg.robust, cfg.confirm)
    trained = obj.problem.robots.extra_damping  # the ranked objective's K training robots
    confirming = obj.replay.robots.extra_damping  # the confirmation's own robots
    for drawn in (trained, confirming):
        assert drawn.shape == (2, 6) and np.all((drawn > 0) & (drawn < 0.3))
    with pytest.raises(ConfigError, match="toy_damping"):
        preset("paper").with_overrides({"robust.ranges.toy_dampng": "0.3"})
    # confirm.train_ranges = false: train on the range, confirm on the default ranges
    apart = cfg.with_overrides({"confirm.train_ranges": "false"})
    obj = search_objective(runs.make_problem(apart), apart.robust, apart.confirm)
    assert np.all(obj.problem.robots.extra_damping > 0)
    assert np.all(obj.replay.robots.extra_damping == 0)

    def optimize(name, damping):
        out = tmp_path / name
        assert main(["optimize", "--preset", "paper", "--robust", "2", "--generations", "1",
                     "--population", "4", "--backend", "mujoco", "--no-check", "--no-progress",
                     "--no-figures", "--set", "gait.num_steps=1", "--set",
                     "confirm.replay_steps=0", "--set", f"robust.ranges.toy_damping={damping}",
                     "--out", str(out)]) == 0
        with (out / "metrics.csv").open(newline="") as f:
            (row,) = csv.DictReader(f)
        return json.loads((out / "config.json").read_text())["config"], row

    saved, trained = optimize("toy", 0.3)
    assert saved["robust"]["ranges"]["toy_damping"] == 0.3 and saved["robust"]["models"] == 2
    _, plain = optimize("plain", 0.0)  # the same seed and robots without the toy's damping
    # the robots' damping reached the training: the ranked means over the robots moved
    assert float(trained["best_torque"]) != float(plain["best_torque"])
    assert float(trained["mean_cost"]) != float(plain["mean_cost"])
