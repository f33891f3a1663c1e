"""Backends describe themselves (edagait_jax.sim.backends): a new simulator is one registry
entry.

Laws checked:
* a backend registered through :func:`edagait_jax.sim.backends.register` alone (native MuJoCo
  under another name) is accepted by the config (``eda.backend``) and the command line
  (``--backend``), and ``edagait optimize`` runs on it with no other edit: its facts (host
  evaluation, no MJX numerics) reach the loop and ``config.json``, and since its physics is
  native MuJoCo's, its run is the native run bit for bit (the same metrics.csv and gait);
* ``auto`` follows the registered platforms (native MuJoCo on a CPU);
* an unknown backend is refused naming the registered ones.
"""

import json

import pytest

from edagait_jax.cli import main
from edagait_jax.config import ConfigError, preset
from edagait_jax.sim import backends
from edagait_jax.sim.native import NativeSimulator

TOY = backends.Backend(name="native_again", host=True,
                       make=lambda spec, gait, options: NativeSimulator(spec, gait))


@pytest.fixture
def toy():
    backends.register(TOY)
    try:
        yield TOY
    finally:
        backends.unregister(TOY.name)


def _optimize(out, backend):
    assert main(["optimize", "--preset", "paper", "--generations", "2", "--population", "6",
                 "--backend", backend, "--no-check", "--no-progress", "--no-figures",
                 "--set", "gait.num_steps=1", "--set", "confirm.replay_steps=5",
                 "--out", str(out)]) == 0
    doc = json.loads((out / "config.json").read_text())
    metrics = [line.rsplit(",", 1)[0] for line in  # without the wall-clock column
               (out / "metrics.csv").read_text().splitlines()]
    return doc, metrics, json.loads((out / "best_gait.json").read_text())["decision"]


def test_a_registered_backend_runs_edagait_optimize(toy, tmp_path):
    assert "native_again" in backends.names()
    assert preset("paper").with_overrides({"eda.backend": "native_again"}).eda.backend == \
        "native_again"
    doc, metrics, decision = _optimize(tmp_path / "toy", "native_again")
    assert doc["backend"] == "native_again" and doc["config"]["eda"]["backend"] == "native_again"
    assert "note" not in doc["numerics"]  # the toy declares no note; native MuJoCo's has one
    native_doc, native_metrics, native_decision = _optimize(tmp_path / "native", "mujoco")
    assert "precision applies to MJX only" in native_doc["numerics"]["note"]
    assert metrics == native_metrics and decision == native_decision


def test_auto_and_unknown_backends():
    assert backends.resolve("auto").name == "mujoco"  # the suite runs on a CPU
    with pytest.raises(ValueError, match="mjx, mujoco"):
        backends.resolve("bullet")
    with pytest.raises(ConfigError, match="eda.backend"):
        preset("paper").with_overrides({"eda.backend": "bullet"})
