"""The paper's experiment end to end: `edagait optimize --preset paper` (sample 40, keep 20,
alpha 0.01, 200 generations, native backend), then the learned gait

* costs less than the nominal gait (eq. 12; the nominal costs 1 by normalization) with both of its
  terms, ZMP deviation and torque, lower, and walks all simulated steps (issue: the paper's
  experiment);
* replays from `best_gait.json` on `model.xml` in plain MuJoCo (no edagait import in the replay)
  for 100 steps without falling: hip above 70 % of its start height, torso within 45 degrees of
  upright, moving forward (the long-replay confirmation of the optimizer guarantees it; this
  checks the guarantee from the file alone).

About a minute on two cores: the one long test of the suite, kept because it is the acceptance test
of the whole product.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from plain_replay import replay_qpos

from edagait_jax.cli import main


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper") / "run"
    assert main(["optimize", "--preset", "paper", "--backend", "mujoco", "--no-progress",
                 "--no-figures", "--out", str(out)]) == 0
    return out


def test_paper_preset_beats_the_nominal_gait(paper_run):
    gait = json.loads((paper_run / "best_gait.json").read_text())
    best, nominal = gait["metrics"], gait["nominal_metrics"]
    assert nominal["cost"] == pytest.approx(1.0, abs=1e-5)
    assert best["cost"] < 0.9 * nominal["cost"], (best["cost"], nominal["cost"])
    assert best["zmp_dev"] < nominal["zmp_dev"]
    assert best["torque"] < nominal["torque"]
    assert best["violation"] == 0.0 and best["steps_walked"] == nominal["steps_walked"]
    config = json.loads((paper_run / "config.json").read_text())["config"]
    assert config["eda"]["population"] == 40 and config["eda"]["selected"] == 20
    assert config["eda"]["generations"] == 200 and config["eda"]["learning_rate"] == 0.01


def test_paper_gait_replays_100_steps_in_plain_mujoco(paper_run):
    qpos = replay_qpos(paper_run, 100)
    z0 = qpos[0, 1]
    assert np.all(qpos[:, 1] > 0.7 * z0), qpos[:, 1].min() / z0
    assert np.all(np.abs(qpos[:, 2]) < np.radians(45)), np.degrees(np.abs(qpos[:, 2]).max())
    distance = qpos[-1, 0] - qpos[0, 0]
    assert distance > 0.5 * 100 * 0.05  # half of a hundred nominal 5 cm steps
    long = json.loads((paper_run / "best_gait.json").read_text())["long_replay"]
    assert long["found"] and long["steps_walked"] == 100
    assert long["distance_m"] == pytest.approx(distance, abs=1e-9)  # the file's own record
