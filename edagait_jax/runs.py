"""Run directories: writing and reading what one optimization run leaves behind.

Layout of ``RUN_DIR`` (see docs/cli.md)::

    config.json          every setting, package version, backend, device, normalization reference
    metrics.csv          one row per generation
    distribution.csv     mean and std of every decision dimension before each generation
    checkpoints/<gen>/   orbax checkpoints of the complete EDA state (edagait_jax.optimize)
    model.xml            the exact MJCF the gaits were simulated on
    best_gait.json       the best gait: key poses, one cycle of servo targets, initial state
    figures/*.png        fig4 (q1 distribution), fig5 (torque), fig6 (ZMP), sticks, convergence

The numerical core (problem, eda, optimize) never imports this module; the CLI and the
experiments do.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import io
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import edagait_jax
from edagait_jax.biped.gait import (
    DECISION_NAMES,
    KEY_POSES,
    LEG_JOINTS,
    NUM_DIMS,
    ROLES,
)
from edagait_jax.biped.spec import JOINT_NAMES
from edagait_jax.checkpoint import CHECKPOINTS_DIR
from edagait_jax.config import ConfigError, RunConfig

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
DISTRIBUTION_FILE = "distribution.csv"
GAIT_FILE = "best_gait.json"
GAIT_DEG_FILE = "best_gait_degrees.json"
MODEL_FILE = "model.xml"
FIGURES_DIR = "figures"
GAIT_FORMAT = "edagait-gait/1"
DEFERRED_COST = 750.0  # edagait_jax.confirm.DEFERRED: a best gait never confirmed

METRICS_COLUMNS = (
    "generation", "evaluations", "best_cost", "best_so_far", "mean_cost", "mean_sigma",
    "best_zmp_dev", "best_torque", "best_steps_walked", "best_distance", "best_replay_steps",
    "num_failed",
    "elapsed_s",
)
AUX_NAMES = ("zmp_dev", "torque", "violation", "steps_walked", "distance")
REPORT_METRICS = ("cost", "cost_raw", "zmp_dev", "torque", "violation", "steps_walked",
                  "distance", "fall", "zc", "scuff", "vc", "gc1", "gc2", "progress",
                  "zmp_cop_gap", "unstable", "replay_steps_walked", "replay_distance",
                  "replay_walks")


class RunError(Exception):
    """A run directory or gait file that cannot be used (reported as a usage error)."""


# ----------------------------------------------------------------------------------------------
# Output directory.


def is_run_dir(path: Path) -> bool:
    return (Path(path) / CONFIG_FILE).is_file()


def check_out_dir(path: Path, overwrite: bool) -> None:
    """Raises RunError unless ``path`` may receive a new run (creates nothing)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunError(f"--out {path} exists and is not a directory")
    if path.is_dir():
        if is_run_dir(path):
            if not overwrite:
                raise RunError(f"--out {path} already holds a run (config.json); pass "
                               "--overwrite to replace it or use `edagait resume`")
        elif any(path.iterdir()):
            raise RunError(f"--out {path} is a non-empty directory that is not a run; "
                           "choose another --out")
    parent = path.parent if not path.exists() else path
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise RunError(f"--out {path}: {parent} is not writable")


def prepare_out_dir(path: Path, overwrite: bool) -> Path:
    path = Path(path)
    check_out_dir(path, overwrite)
    if path.is_dir() and is_run_dir(path) and overwrite:
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def latest_checkpoint(run_dir: Path) -> int | None:
    """The generation of the checkpoint that resume will restore, or None if none can be.

    The store's own choice (:func:`edagait_jax.checkpoint.latest_valid`), looked at without
    reporting or moving anything: a corrupt newer checkpoint is skipped (resume then reports
    it and moves it aside); None when there is no checkpoint or none passes.
    """
    from edagait_jax.checkpoint import CheckpointError, latest_valid

    try:
        chosen = latest_valid(run_dir, quarantine=False)
    except CheckpointError:
        return None
    return None if chosen is None else chosen.generation


# ----------------------------------------------------------------------------------------------
# Problem, strategy, objective from a config.


_PROBLEMS: dict[Any, Any] = {}
_STRATEGIES: dict[Any, Any] = {}


def make_problem(cfg: RunConfig, reference: tuple[float, float] | None = None,
                 backend: str | None = None):
    """The BipedProblem of a config (raises ConfigError when the robot cannot be built).

    Problems are cached per (spec, gait, objective, backend) within the process, so that
    repeated runs (sweeps, resume, tests) reuse the compiled JAX functions. The normalization
    reference is a deterministic function of that key; a given ``reference`` replaces it.
    """
    with contextlib.redirect_stdout(io.StringIO()):  # mujoco.mjx prints "Failed to import warp"
        from edagait_jax.problem import BipedProblem

    key = (cfg.spec, cfg.gait, cfg.objective, backend or cfg.eda.backend, cfg.eda.precision)
    if key in _PROBLEMS:
        prob = _PROBLEMS[key]
        if reference is not None:
            prob.reference = (float(reference[0]), float(reference[1]))
        return prob
    try:
        prob = BipedProblem(spec=cfg.spec, gait=cfg.gait, objective=cfg.objective,
                            backend=backend or cfg.eda.backend, precision=cfg.eda.precision,
                            reference=tuple(reference) if reference is not None else None)
        prob.nominal()  # IK of the nominal gait: fails when the geometry is out of reach
        _ = prob.mjcf
        # The reference of eq. 12: refuses (one line) when the nominal gait is infeasible.
        prob.ensure_reference(cfg.eda.population)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if len(_PROBLEMS) >= 8:
        _PROBLEMS.pop(next(iter(_PROBLEMS)))
    _PROBLEMS[key] = prob
    return prob


def make_strategy(cfg: RunConfig, prob):
    from edagait_jax.eda import make_strategy as _make

    e = cfg.eda
    key = (cfg.spec, e.strategy, e.population, e.selected, e.learning_rate, e.min_std)
    if key in _STRATEGIES:
        return _STRATEGIES[key]
    kw = dict(num_dims=NUM_DIMS, population_size=e.population, num_selected=e.selected,
              learning_rate=e.learning_rate, lower=prob.lower, upper=prob.upper,
              min_std=e.min_std)
    try:
        strategy = _make(e.strategy, **kw)
    except ValueError as err:
        raise ConfigError(f"eda: {err}") from None
    if len(_STRATEGIES) >= 16:
        _STRATEGIES.pop(next(iter(_STRATEGIES)))
    _STRATEGIES[key] = strategy
    return strategy


def host_objective(prob) -> Callable:
    """``x [P, D]`` (numpy) -> ``(fitness [P], aux)``: eq. 12 plus the metrics logged per gen,
    with the long-replay confirmation of :mod:`edagait_jax.confirm` (a gait becomes the best so
    far only once it walks ``objective.replay_steps`` steps in native MuJoCo)."""
    from edagait_jax.confirm import ConfirmedObjective

    return ConfirmedObjective(prob, AUX_NAMES)


def evaluate_gaits(prob, decisions: np.ndarray, *, replay: bool = True) -> list[dict[str, float]]:
    """Metrics of each row of ``decisions [P, D]`` as dicts of floats (``cost`` = eq. 12).

    With ``replay`` (and ``objective.replay_steps > 0``) each gait is also replayed for
    ``replay_steps`` steps in native MuJoCo as its gait file plays: ``replay_steps_walked``,
    ``replay_distance`` (m) and ``replay_walks`` (1.0 when it walked them all).
    """
    x = np.asarray(decisions, np.float32)
    fitness, m = prob.evaluate(x)
    long = None
    if replay and prob.objective.replay_steps > 0:
        long = long_replay(prob)(x)
    out = []
    for i in range(len(decisions)):
        row = {"cost": float(np.asarray(fitness)[i])}
        row.update({k: float(np.asarray(v)[i]) for k, v in m.items()})
        if long is not None:
            row.update(replay_steps_walked=float(long.steps_walked[i]),
                       replay_distance=float(long.distance[i]),
                       replay_walks=float(long.walks[i]))
        out.append({k: row[k] for k in REPORT_METRICS if k in row})
    return out


def long_replay(prob):
    """The :class:`~edagait_jax.sim.replay.LongReplay` of a problem's robot, gait and thresholds."""
    o = prob.objective
    return _long_replay(prob.spec, prob.gait, o.replay_steps, o.fall_height_ratio, o.fall_pitch)


@functools.lru_cache(maxsize=8)
def _long_replay(spec, gait, steps, height_ratio, max_pitch):
    from edagait_jax.sim.replay import LongReplay

    return LongReplay(spec, gait, steps, height_ratio=height_ratio, max_pitch=max_pitch)


# ----------------------------------------------------------------------------------------------
# config.json


def device_string() -> str:
    from edagait_jax.device import device_string as _device_string

    return _device_string()


def write_config(run_dir: Path, cfg: RunConfig, prob, *, command: list[str] | None = None,
                 status: str = "running", extra: dict | None = None) -> None:
    doc = {
        "edagait_version": edagait_jax.__version__,
        "config": cfg.to_dict(),
        "backend": prob.backend,
        "device": device_string(),
        "numerics": _numerics(prob),
        "reference": list(prob.reference) if prob.reference is not None else None,
        "reference_note": "(f_ref, g_ref): the nominal gait's mean ZMP deviation (m^2) and "
                          "mean summed |torque| (N*m); eq. 12 divides by them",
        "status": status,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    if command is not None:
        doc["command"] = command
    if extra:
        doc.update(extra)
    path = Path(run_dir) / CONFIG_FILE
    old = _read_json(path) if path.is_file() else {}
    if "created" in old:
        doc["created"] = old["created"]
    else:
        doc["created"] = doc["updated"]
    _write_json(path, doc)


def _numerics(prob) -> dict:
    """Precision, deterministic GPU ops, XLA_FLAGS, device of this process (edagait_jax.device)."""
    from edagait_jax.device import numerics_record

    doc = numerics_record(getattr(prob, "precision", None))
    if prob.backend == "mujoco":
        doc["note"] = "native MuJoCo simulates in float64; precision applies to MJX only"
    return doc


def read_config(run_dir: Path) -> tuple[RunConfig, dict[str, Any]]:
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise RunError(f"{run_dir} is not a run directory (no {CONFIG_FILE})")
    doc = _read_json(path)
    try:
        cfg = RunConfig.from_dict(doc["config"])
    except (KeyError, TypeError) as e:
        raise RunError(f"{path}: malformed ({e})") from None
    return cfg, doc


def _read_json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise RunError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RunError(f"{path}: is a directory, not a JSON file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RunError(f"{path}: not valid JSON ({e})") from None


def _write_json(path: Path, doc: Any) -> None:
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False, default=_json_default) + "\n")
    tmp.replace(path)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o)}")


# ----------------------------------------------------------------------------------------------
# metrics.csv and distribution.csv


INT_COLUMNS = {"generation", "evaluations", "num_failed", "population", "selected", "seed"}


def _fmt(v: Any, column: str = "") -> str:
    if column in INT_COLUMNS and isinstance(v, int | float) and float(v).is_integer():
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)


def record_to_row(record: dict[str, Any], elapsed_offset: float = 0.0) -> dict[str, Any]:
    return {
        "generation": int(record["generation"]),
        "evaluations": int(record["evaluations"]),
        "best_cost": float(record["best_cost"]),
        "best_so_far": float(record["best_so_far"]),
        "mean_cost": float(record["mean_cost"]),
        "mean_sigma": float(record["mean_sigma"]),
        "best_zmp_dev": float(record.get("aux_zmp_dev", math.nan)),
        "best_torque": float(record.get("aux_torque", math.nan)),
        "best_steps_walked": float(record.get("aux_steps_walked", math.nan)),
        "best_distance": float(record.get("aux_distance", math.nan)),
        "best_replay_steps": float(record.get("aux_replay_steps", math.nan)),
        "num_failed": int(record.get("num_failed", 0)),
        "elapsed_s": round(float(record.get("elapsed", 0.0)) + elapsed_offset, 4),
    }


def read_csv(path: Path) -> list[dict[str, float]]:
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def write_csv(path: Path, columns: tuple[str, ...] | list[str], rows: list[dict]) -> None:
    tmp = Path(str(path) + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_fmt(r[c], c) for c in columns])
    tmp.replace(path)


class CsvAppender:
    """Appends rows to a CSV (header written when the file is new), flushing each row."""

    def __init__(self, path: Path, columns):
        self.path, self.columns = Path(path), list(columns)
        new = not self.path.is_file() or self.path.stat().st_size == 0
        self._f = self.path.open("a", newline="")
        self._w = csv.writer(self._f)
        if new:
            self._w.writerow(self.columns)
            self._f.flush()

    def append(self, row: dict) -> None:
        self._w.writerow([_fmt(row[c], c) for c in self.columns])
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def distribution_columns(num_dims: int = NUM_DIMS) -> list[str]:
    return (["generation"] + [f"mean_{i}" for i in range(num_dims)]
            + [f"std_{i}" for i in range(num_dims)])


def distribution_row(state) -> dict[str, float]:
    mean = np.asarray(state.mean, np.float64)
    std = np.asarray(state.std, np.float64)
    row: dict[str, Any] = {"generation": int(np.asarray(state.generation))}
    row.update({f"mean_{i}": float(v) for i, v in enumerate(mean)})
    row.update({f"std_{i}": float(v) for i, v in enumerate(std)})
    return row


def logging_strategy(strategy, appender: CsvAppender):
    """The strategy with ``ask`` logging the distribution it samples from (host loop only)."""
    ask = strategy.ask

    def logged_ask(key, state):
        appender.append(distribution_row(state))
        return ask(key, state)

    return strategy._replace(ask=logged_ask)


def truncate_csv(path: Path, keep: Callable[[dict], bool]) -> list[dict]:
    """Keeps the rows for which ``keep(row)``; returns them (file rewritten in place)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        columns = reader.fieldnames or []
        rows = [r for r in reader]
    kept = [r for r in rows if keep({k: float(v) for k, v in r.items()})]
    tmp = Path(str(path) + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(kept)
    tmp.replace(path)
    return [{k: float(v) for k, v in r.items()} for r in kept]


# ----------------------------------------------------------------------------------------------
# best_gait.json


def one_cycle(cfg: RunConfig, decision: np.ndarray) -> dict[str, np.ndarray]:
    """Servo targets over one full two-step cycle and the initial state of ``decision [D]``.

    Exactly what the simulator is driven with (:func:`edagait_jax.sim.controls.make_cycle_fn`, the
    same function the long-replay confirmation plays, so a gait file replays bit for bit as it
    was confirmed).
    """
    q, qpos, qvel = _cycle_fn(cfg.spec, cfg.gait)(decision)
    return dict(targets=q, qpos=qpos, qvel=qvel)


@functools.lru_cache(maxsize=8)
def _cycle_fn(spec, gait):
    from edagait_jax.sim.controls import make_cycle_fn

    return make_cycle_fn(spec, gait)


def gait_document(cfg: RunConfig, decision: np.ndarray, *, metrics: dict | None = None,
                  nominal_metrics: dict | None = None, reference=None, source: str = "",
                  degrees: bool = False) -> dict[str, Any]:
    decision = np.asarray(decision, np.float64)
    cyc = one_cycle(cfg, decision)
    spec, gait = cfg.spec, cfg.gait
    nested = decision.reshape(len(KEY_POSES), len(ROLES), len(LEG_JOINTS))
    doc = {
        "format": GAIT_FORMAT,
        "edagait_version": edagait_jax.__version__,
        "source": source,
        "units": "radians, seconds, metres",
        "joint_names": list(JOINT_NAMES),
        "dt": spec.timestep,
        "step_time": gait.step_time,
        "cycle_time": 2 * gait.step_time,
        "num_targets": int(cyc["targets"].shape[0]),
        "key_poses": {
            "values": {n: float(v) for n, v in zip(DECISION_NAMES, decision, strict=True)},
            "nested": nested.tolist(),
            "nested_axes": ["key_pose", "role", "joint"],
            "key_pose_names": list(KEY_POSES),
            "key_pose_times": [0.0, gait.t_a, gait.t_a + gait.t_b],
            "roles": list(ROLES),
            "joints": list(LEG_JOINTS),
        },
        "decision": decision.tolist(),
        "initial_qpos": cyc["qpos"].tolist(),
        "initial_qvel": cyc["qvel"].tolist(),
        "qpos_names": ["root_x", "root_z", "root_pitch", *JOINT_NAMES],
        "targets": cyc["targets"].tolist(),
        "playback": "load model.xml; set qpos/qvel to initial_qpos/initial_qvel; at control "
                    "step k set ctrl = targets[k % num_targets]; mj_step",
        "metrics": metrics,
        "nominal_metrics": nominal_metrics,
        "long_replay": _long_replay_doc(cfg, metrics),
        "reference": list(reference) if reference is not None else None,
        "config": cfg.to_dict(),
    }
    if degrees:
        doc["targets_deg"] = np.degrees(cyc["targets"]).tolist()
    return doc


def _long_replay_doc(cfg: RunConfig, metrics: dict | None) -> dict[str, Any] | None:
    """The long plain-MuJoCo replay of the gait, as recorded in its gait file."""
    if not metrics or "replay_steps_walked" not in metrics:
        return None
    n = cfg.objective.replay_steps
    walks = metrics["replay_walks"] >= 1.0
    feasible = metrics.get("cost", 0.0) < DEFERRED_COST
    return {
        "steps": n,
        "steps_walked": int(metrics["replay_steps_walked"]),
        "distance_m": metrics["replay_distance"],
        "walks": bool(walks),
        "found": bool(walks and feasible),
        "note": (f"replayed {n} steps from this file in native MuJoCo: walks all of them"
                 if walks else
                 f"NO GAIT FOUND that walks {n} steps: this one falls at step "
                 f"{int(metrics['replay_steps_walked'])}"),
        "criterion": f"hip above {cfg.objective.fall_height_ratio:g} of its start height, "
                     f"|torso pitch| < {math.degrees(cfg.objective.fall_pitch):.0f} deg, "
                     f"finite state",
    }


def write_gait(path: Path, doc: dict) -> None:
    _write_json(Path(path), doc)


def load_gait(path: Path) -> tuple[np.ndarray, RunConfig, tuple[float, float] | None, dict]:
    """Reads a gait file: ``(decision [D], config, reference or None, document)``.

    Accepts a ``best_gait.json`` (uses ``decision`` or ``key_poses.values``); a file without a
    ``config`` uses the default robot. Raises RunError on anything malformed.
    """
    path = Path(path)
    doc = _read_json(path)
    if not isinstance(doc, dict):
        raise RunError(f"{path}: a gait file must be a JSON object")
    values = doc.get("decision")
    if values is None:
        kp = doc.get("key_poses")
        if isinstance(kp, dict) and isinstance(kp.get("values"), dict):
            named = kp["values"]
            missing = [n for n in DECISION_NAMES if n not in named]
            if missing:
                raise RunError(f"{path}: key_poses.values lacks {', '.join(missing)}")
            values = [named[n] for n in DECISION_NAMES]
        elif isinstance(kp, dict) and all(n in kp for n in DECISION_NAMES):
            values = [kp[n] for n in DECISION_NAMES]
        else:
            raise RunError(f"{path}: no 'decision' list or 'key_poses' of the 18 key-pose angles")
    try:
        decision = np.asarray(values, np.float64)
    except (TypeError, ValueError):
        raise RunError(f"{path}: key poses must be numbers") from None
    if decision.shape != (NUM_DIMS,):
        raise RunError(f"{path}: expected {NUM_DIMS} key-pose angles, got shape "
                       f"{list(decision.shape)}")
    if not np.all(np.isfinite(decision)):
        raise RunError(f"{path}: key poses must be finite numbers")
    try:
        cfg = RunConfig.from_dict(doc["config"]) if doc.get("config") is not None else RunConfig()
    except ConfigError as e:
        raise RunError(f"{path}: bad config: {e}") from None
    ref = doc.get("reference")
    if ref is not None:
        try:
            ref = (float(ref[0]), float(ref[1]))
        except (TypeError, ValueError, IndexError, KeyError):
            raise RunError(f"{path}: reference must be [f_ref, g_ref]") from None
        if not (ref[0] > 0 and ref[1] > 0):
            raise RunError(f"{path}: reference must be positive, got {list(ref)}")
    return decision, cfg, ref, doc


# ----------------------------------------------------------------------------------------------
# One run, start to finish.


@dataclasses.dataclass
class RunSummary:
    run_dir: Path
    generations: int
    evaluations: int
    best: dict[str, float]
    nominal: dict[str, float]
    wall_time: float
    total_time: float
    backend: str
    figures: list[Path]

    def text(self) -> str:
        b, n = self.best, self.nominal
        walks = b.get("replay_walks", 1.0) >= 1.0
        if b["cost"] >= DEFERRED_COST or not walks:
            why = (f"violation {b['violation']:.3g}" if b["cost"] >= 1000.0 else
                   f"it falls at step {b.get('replay_steps_walked', float('nan')):.0f} of the "
                   f"{self.replay_steps}-step replay")
            verdict = (f"NO GAIT FOUND that meets every constraint and walks the "
                       f"{self.replay_steps}-step replay (best cost {b['cost']:.4f}: {why}); "
                       f"nominal {n['cost']:.4f}")
        else:
            gain = 100 * (1 - b["cost"] / n["cost"]) if n["cost"] else float("nan")
            verdict = (f"Best cost {b['cost']:.4f} vs nominal {n['cost']:.4f} "
                       f"({abs(gain):.1f} % {'lower' if gain >= 0 else 'higher'})")
        replay = ""
        if "replay_steps_walked" in b:
            replay = (f"; long replay (plain MuJoCo): {b['replay_steps_walked']:.0f} of "
                      f"{self.replay_steps} steps, {b['replay_distance']:.2f} m (nominal "
                      f"{n.get('replay_steps_walked', float('nan')):.0f} steps, "
                      f"{n.get('replay_distance', float('nan')):.2f} m); {self.num_replays} "
                      f"long replays confirmed the best so far")
        files = ", ".join([CONFIG_FILE, METRICS_FILE, DISTRIBUTION_FILE, MODEL_FILE, GAIT_FILE,
                           f"{CHECKPOINTS_DIR}/", f"{FIGURES_DIR}/"])
        return (
            f"Done: {self.generations} generations ({self.evaluations} evaluations, "
            f"{self.backend} backend) in {self.wall_time:.1f} s this call "
            f"({self.total_time:.1f} s in all). {verdict}; ZMP deviation {b['zmp_dev']:.3g} m^2 "
            f"(nominal {n['zmp_dev']:.3g}), mean summed |torque| {b['torque']:.3f} N*m "
            f"(nominal {n['torque']:.3f}); steps walked {b['steps_walked']:.0f} of "
            f"{self.steps_total} (nominal {n['steps_walked']:.0f}), distance "
            f"{b['distance']:.3f} m (nominal {n['distance']:.3f} m){replay}. Files in "
            f"{self.run_dir}: {files}."
        )

    steps_total: int = 0
    replay_steps: int = 0
    num_replays: int = 0


def run_optimization(cfg: RunConfig, run_dir: Path, *, prob=None, resume: bool = False,
                     progress: bool = True, degrees: bool = False, figures: bool = True,
                     command: list[str] | None = None) -> RunSummary:
    """Runs (or resumes) the EDA of ``cfg`` into ``run_dir`` and writes every output.

    ``run_dir`` must already have been validated/prepared (:func:`prepare_out_dir`), or hold a
    run when ``resume``. ``prob`` may be passed when already built (with its reference).
    """
    import jax

    from edagait_jax.optimize import CheckpointError, checkpoint_steps, optimize

    run_dir = Path(run_dir)
    start = latest_checkpoint(run_dir) if resume else None
    if resume and start is None and checkpoint_steps(run_dir):
        # Every checkpoint is corrupt: fail before the config and CSVs are touched.
        raise CheckpointError(f"no checkpoint under {run_dir / CHECKPOINTS_DIR} can be restored")
    if prob is None:
        prob = make_problem(cfg)
    strategy = make_strategy(cfg, prob)
    nominal = prob.nominal()
    prob.ensure_reference(cfg.eda.population)
    (run_dir / MODEL_FILE).write_text(prob.mjcf)
    write_config(run_dir, cfg, prob, command=command, status="running")

    metrics_path = run_dir / METRICS_FILE
    dist_path = run_dir / DISTRIBUTION_FILE
    start = start or 0
    if resume:
        old = truncate_csv(metrics_path, lambda r: r["generation"] <= start)
        truncate_csv(dist_path, lambda r: r["generation"] < start)
        offset = old[-1]["elapsed_s"] if old and old[-1]["generation"] == start else 0.0
    else:
        for p in (metrics_path, dist_path):
            p.unlink(missing_ok=True)
        offset = 0.0
    metrics_out = CsvAppender(metrics_path, METRICS_COLUMNS)
    dist_out = CsvAppender(dist_path, distribution_columns())
    strategy = logging_strategy(strategy, dist_out)

    def callback(record):
        metrics_out.append(record_to_row(record, offset))

    objective = host_objective(prob)
    try:
        result = optimize(
            objective, strategy, jax.random.key(cfg.eda.seed),
            np.asarray(nominal, np.float32), cfg.eda.sigma0, cfg.eda.generations,
            run_dir=run_dir, checkpoint_every=cfg.eda.checkpoint_every, progress=progress,
            jit_objective=False, callback=callback, resume=resume,
        )
        dist_out.append(distribution_row(result.state))
    finally:
        metrics_out.close()
        dist_out.close()
    rows = read_csv(metrics_path)
    # Rewrite from the complete history (restored + new) so no generation is doubled or lost.
    by_gen = {int(r["generation"]): r for r in rows}
    final_rows = []
    for rec in result.records:
        g = int(rec["generation"])
        final_rows.append(by_gen[g] if g in by_gen else record_to_row(rec, offset))
    write_csv(metrics_path, METRICS_COLUMNS, final_rows)

    best = np.asarray(result.state.best_solution, np.float64)
    best_m, nom_m = evaluate_gaits(prob, np.stack([best, nominal]))
    doc = gait_document(cfg, best, metrics=best_m, nominal_metrics=nom_m,
                        reference=prob.reference, source=str(run_dir), degrees=degrees)
    write_gait(run_dir / GAIT_FILE, doc)
    if degrees:
        deg = dict(doc, units="degrees, seconds, metres",
                   targets=np.degrees(np.asarray(doc["targets"])).tolist(),
                   initial_qpos=_deg_qpos(doc["initial_qpos"]),
                   initial_qvel=_deg_qpos(doc["initial_qvel"]),
                   decision=np.degrees(best).tolist())
        deg.pop("targets_deg", None)
        deg["key_poses"] = dict(doc["key_poses"],
                                values={k: math.degrees(v)
                                        for k, v in doc["key_poses"]["values"].items()},
                                nested=np.degrees(np.asarray(doc["key_poses"]["nested"])).tolist())
        deg["playback"] = ("degrees for reading; angles (not root x/z) converted; "
                           "MuJoCo's model.xml expects radians: play best_gait.json")
        write_gait(run_dir / GAIT_DEG_FILE, deg)
    figs: list[Path] = []
    if figures:
        from edagait_jax import plots

        figs = plots.run_figures(run_dir, cfg, prob, result.history, read_csv(dist_path), best,
                                 nominal)
    total = final_rows[-1]["elapsed_s"] if final_rows else result.wall_time
    write_config(run_dir, cfg, prob, command=command, status="done",
                 extra={"generations_done": len(final_rows), "wall_time_s": total})
    return RunSummary(run_dir=run_dir, generations=len(final_rows),
                      evaluations=len(final_rows) * cfg.eda.population, best=best_m,
                      nominal=nom_m, wall_time=result.wall_time, total_time=total,
                      backend=prob.backend, figures=figs, steps_total=cfg.gait.num_steps,
                      replay_steps=cfg.objective.replay_steps,
                      num_replays=getattr(objective, "num_replays", 0))


def _deg_qpos(q: list[float]) -> list[float]:
    q = list(q)
    return q[:2] + [math.degrees(v) for v in q[2:]]
