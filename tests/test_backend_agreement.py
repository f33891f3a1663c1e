"""MJX against native MuJoCo on this CPU; the precision option's scope; deterministic mode.

* ``agreement`` (one MJX compile for the module, about 30 s on 2 cores): 80 gaits from
  N(nominal, 0.02 rad), 2 walking steps, evaluated natively and by MJX (precision "highest")
  twice, through :func:`edagait_jax.agreement.backend_agreement` (the code of
  experiments/diagnostics/backend_agreement.py). Measured on the 2-core CPU: feasibility
  agreement 0.99, Spearman of the fitness 0.94, of the raw eq. 12 cost over the 42 jointly
  feasible gaits 0.60, Q-best overlap (20 of 40) mean 0.875 and worst 0.80, same best gait, the
  two MJX calls bit-identical. The thresholds sit below those figures by the sampling noise of
  80 gaits.
* The precision is scoped: the lowered MJX rollout carries ``precision = [HIGHEST, HIGHEST]``
  (or DEFAULT) on its dot_generals, float64 shows up as f64 tensors, and JAX's global
  ``jax_default_matmul_precision`` / ``jax_enable_x64`` are the same before and after (lowering
  only: no compile).
* Deterministic mode: the XLA_FLAGS string, the error when a GPU backend is already up, the CLI
  flag and what config.json records (no GPU needed).
"""

from __future__ import annotations

import json
import os
import re
from collections import Counter
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax import device
from edagait_jax.agreement import backend_agreement, compare, qbest_overlap
from edagait_jax.biped.gait import GaitConfig
from edagait_jax.config import ConfigError, EDAConfig, RunConfig
from edagait_jax.problem import BipedProblem
from edagait_jax.sim.precision import PrecisionError, x64_scope

GLOBAL_PRECISION = jax.config.jax_default_matmul_precision
GLOBAL_X64 = jax.config.jax_enable_x64


@pytest.fixture(scope="module")
def agreement():
    return backend_agreement(num_gaits=80, sigma=0.02, steps=2, precision="highest", repeat=2)


def test_mjx_on_cpu_ranks_gaits_like_native(agreement):
    a = agreement
    summary = {k: a[k] for k in ("feasibility_agreement", "spearman_fitness",
                                 "spearman_cost_feasible", "num_jointly_feasible",
                                 "overlap_mean", "overlap_worst", "same_best")}
    assert a["num_gaits"] == 80 and a["num_blocks"] == 2
    assert a["num_jointly_feasible"] >= 20, summary  # enough for the cost correlation
    assert a["feasibility_agreement"] >= 0.9, summary
    assert a["spearman_fitness"] >= 0.85, summary
    assert a["spearman_cost_feasible"] >= 0.4, summary
    assert a["overlap_mean"] >= 0.75, summary
    assert a["overlap_worst"] >= 0.65, summary
    assert a["same_best"], summary
    assert a["nominal_mjx_cost"] == pytest.approx(1.0, abs=0.1)  # one normalization for both


def test_mjx_on_cpu_is_bit_identical_between_calls(agreement):
    rep = agreement["repeats"]
    assert rep["bit_identical"], rep
    assert rep["feasibility_flips"] == 0 and rep["max_abs_diff_any"] == 0.0


def test_evaluation_leaves_the_global_jax_config_alone(agreement):
    assert agreement["precision"] == "highest"
    assert jax.config.jax_default_matmul_precision == GLOBAL_PRECISION
    assert jax.config.jax_enable_x64 == GLOBAL_X64


def test_agreement_statistics_by_hand():
    a = np.arange(8.0)
    assert qbest_overlap(a, a, block=4, q=2).tolist() == [1.0, 1.0]
    b = np.array([1.0, 0.0, 3.0, 2.0, 7.0, 6.0, 4.0, 5.0])  # block 2 reversed Q-best
    assert qbest_overlap(a, b, block=4, q=2).tolist() == [1.0, 0.0]
    feasible = np.array([True] * 6 + [False] * 2)
    ref = dict(fitness=a, cost=a, feasible=feasible)
    other = dict(fitness=b, cost=b, feasible=np.array([True] * 5 + [False] * 3))
    c = compare(ref, other, block=4, q=2)
    assert c["feasibility_agreement"] == 7 / 8
    assert c["num_jointly_feasible"] == 5
    assert c["overlap_mean"] == 0.5 and c["overlap_worst"] == 0.0
    assert c["same_best"] is False and c["best_ref"] == 0 and c["best_other"] == 1


# ----------------------------------------------------------------------------------------------
# Precision: scoped to the evaluator (lowering only).


def _lowered(precision):
    problem = BipedProblem(gait=GaitConfig(num_steps=1), backend="mjx", precision=precision)
    x = jnp.tile(jnp.asarray(problem.nominal(), jnp.float32), (2, 1))
    with x64_scope(precision):
        return jax.jit(jax.vmap(problem.trajectory_fn())).lower(x).as_text()


def _dot_precisions(text):
    return Counter(re.findall(r"stablehlo\.dot_general.*?precision = \[(\w+), \w+\]", text))


def test_highest_precision_is_on_every_dot_of_the_rollout():
    dots = _dot_precisions(_lowered("highest"))
    assert sum(dots.values()) > 20 and set(dots) == {"HIGHEST"}, dots
    assert jax.config.jax_default_matmul_precision == GLOBAL_PRECISION


def test_default_precision_leaves_only_the_spline_at_highest():
    dots = _dot_precisions(_lowered("default"))
    # The servo-target spline (2 small matmuls) is always full float32; MJX's own at DEFAULT.
    assert dots["HIGHEST"] == 2 and dots["DEFAULT"] > 20, dots
    assert jax.config.jax_default_matmul_precision == GLOBAL_PRECISION


def test_float64_is_scoped_to_the_call():
    problem = BipedProblem(gait=GaitConfig(num_steps=1), backend="mjx", precision="float64")
    x = jnp.tile(jnp.asarray(problem.nominal(), jnp.float32), (2, 1))
    with pytest.raises(PrecisionError, match="enable_x64"):
        jax.jit(jax.vmap(problem.trajectory_fn())).lower(x)
    text = _lowered("float64")
    assert "xf64>" in text and re.search(r"dot_general.*xf64>", text)
    assert jax.config.jax_enable_x64 == GLOBAL_X64


def test_precision_option_is_validated():
    with pytest.raises(ValueError, match="precision"):
        BipedProblem(backend="mujoco", precision="tf32")
    with pytest.raises(ConfigError, match="eda.precision"):
        EDAConfig(precision="tf32")
    assert RunConfig.from_dict({"eda": {"precision": "float64"}}).eda.precision == "float64"


@pytest.mark.skipif(os.environ.get("EDAGAIT_MJX_TESTS") != "1",
                    reason="another MJX CPU compile (~20 s); set EDAGAIT_MJX_TESTS=1")
def test_float64_evaluation_matches_native_and_resets_x64():
    gait = GaitConfig(num_steps=1)
    native = BipedProblem(gait=gait, backend="mujoco")
    mjx64 = BipedProblem(gait=gait, backend="mjx", precision="float64")
    x = np.tile(native.nominal(), (2, 1)).astype(np.float32)
    m_nat, m64 = native.raw_metrics(x), mjx64.raw_metrics(x)
    assert jax.config.jax_enable_x64 == GLOBAL_X64
    assert m64["torque"].dtype == jnp.float32  # metrics come back as float32
    assert float(m64["torque"][0]) == pytest.approx(float(m_nat["torque"][0]), rel=0.02)


# ----------------------------------------------------------------------------------------------
# Deterministic mode (no GPU needed).


@pytest.mark.parametrize("flags, value", [
    ("", None),
    ("--xla_gpu_deterministic_ops=true", "true"),
    ("--xla_gpu_deterministic_ops", ""),
    ("--xla_gpu_deterministic_ops=true --xla_gpu_deterministic_ops=false", "false"),
    ("--xla_gpu_deterministic_ops_extra=true", None),
    ("--xla_force_host_platform_device_count=4", None),
])
def test_xla_flag_reads_the_last_value(flags, value):
    assert device.xla_flag("xla_gpu_deterministic_ops", flags) == value


def test_deterministic_flag_string():
    assert device.with_deterministic_flag("") == "--xla_gpu_deterministic_ops=true"
    assert device.with_deterministic_flag(" --a=1 ") == "--a=1 --xla_gpu_deterministic_ops=true"
    on = "--a=1 --xla_gpu_deterministic_ops=true"
    assert device.with_deterministic_flag(on) == on  # idempotent
    # An earlier =false is overridden by appending (XLA keeps the last value).
    off = device.with_deterministic_flag("--xla_gpu_deterministic_ops=false")
    assert off.endswith("=true") and device.deterministic_requested(off)


def test_enable_deterministic_before_and_after_backend_start():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert device.enable_deterministic(env, platforms=[]) == (
        "--xla_force_host_platform_device_count=2 --xla_gpu_deterministic_ops=true")
    env = {}
    device.enable_deterministic(env, platforms=["cpu"])  # CPU only: recorded, no error
    assert device.deterministic_requested(env["XLA_FLAGS"])
    with pytest.raises(device.DeterminismError, match="before JAX initializes its cuda"):
        device.enable_deterministic({}, platforms=["cpu", "cuda"])
    ready = {"XLA_FLAGS": "--xla_gpu_deterministic_ops=true"}
    assert device.enable_deterministic(ready, platforms=["cuda"]) == ready["XLA_FLAGS"]
    # In this test process JAX runs on the CPU only.
    assert device.initialized_platforms() in ([], ["cpu"])


def test_cli_deterministic_flag_and_its_error(monkeypatch, tmp_path, capsys):
    from edagait_jax import cli

    args = cli.build_parser().parse_args(["optimize", "--precision", "default",
                                          "--deterministic"])
    cfg = cli.config_from_args(args)
    assert cfg.eda.precision == "default" and cfg.eda.deterministic is True
    assert cli.config_from_args(cli.build_parser().parse_args(["optimize"])).eda == EDAConfig()
    # A GPU backend already started without the flag: one line, exit status 2, nothing written.
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(device, "initialized_platforms", lambda: ["cpu", "cuda"])
    out = tmp_path / "run"
    assert cli.main(["optimize", "--deterministic", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "deterministic mode must be chosen before JAX initializes" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_config_json_records_the_numerics(monkeypatch, tmp_path):
    from edagait_jax import runs

    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_deterministic_ops=true")
    cfg = RunConfig(eda=EDAConfig(precision="float64", deterministic=True))
    prob = SimpleNamespace(backend="mjx", reference=None, precision="float64")
    runs.write_config(tmp_path, cfg, prob)
    doc = json.loads((tmp_path / "config.json").read_text())
    assert doc["config"]["eda"]["precision"] == "float64"
    assert doc["config"]["eda"]["deterministic"] is True
    num = doc["numerics"]
    assert num["precision"] == "float64" and num["deterministic_ops"] is True
    assert num["xla_flags"] == "--xla_gpu_deterministic_ops=true"
    assert num["device"].startswith("cpu") and num["device"] == doc["device"]
