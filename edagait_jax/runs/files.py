"""The run directory: file names, the output folder, config.json, metrics.csv and
distribution.csv (the application layer's files; the numerical core never writes any)."""

from __future__ import annotations

import csv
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
from edagait_jax.biped.gait import DECISION_NAMES
from edagait_jax.checkpoint import CHECKPOINTS_DIR
from edagait_jax.columns import (  # the format, shared with plots.py
    distribution_columns,
    distribution_row,
    distribution_value,
)
from edagait_jax.config import RunConfig
from edagait_jax.eda import Strategy, StrategyState
from edagait_jax.objective.bands import DEFERRED, INFEASIBLE

__all__ = [
    "check_out_location",
    "check_out_file",
    "check_run_writable",
    "CHECKPOINTS_DIR",
    "CONFIG_FILE",
    "METRICS_FILE",
    "DISTRIBUTION_FILE",
    "GAIT_FILE",
    "GAIT_DEG_FILE",
    "MODEL_FILE",
    "FIGURES_DIR",
    "GAIT_FORMAT",
    "METRICS_COLUMNS",
    "AUX_NAMES",
    "REPORT_METRICS",
    "METRIC_UNITS",
    "INT_COLUMNS",
    "RunError",
    "is_run_dir",
    "check_out_dir",
    "prepare_out_dir",
    "latest_checkpoint",
    "device_string",
    "write_config",
    "read_config",
    "update_config",
    "record_to_row",
    "read_csv",
    "write_csv",
    "CsvAppender",
    "distribution_columns",
    "distribution_value",
    "distribution_row",
    "logging_strategy",
    "truncate_csv",
]

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
DISTRIBUTION_FILE = "distribution.csv"
GAIT_FILE = "best_gait.json"
GAIT_DEG_FILE = "best_gait_degrees.json"
MODEL_FILE = "model.xml"
FIGURES_DIR = "figures"
GAIT_FORMAT = "edagait-gait/1"

METRICS_COLUMNS = (
    "generation", "evaluations", "best_cost", "best_so_far", "mean_cost", "mean_sigma",
    "best_zmp_dev", "best_torque", "best_steps_walked", "best_distance", "best_replay_steps",
    "num_failed",  # non-finite costs (a simulator blow-up the objective could not score)
    "num_feasible", "num_infeasible",  # cost below / not below objective.bands.INFEASIBLE
    "elapsed_s",
)
AUX_NAMES = ("zmp_dev", "torque", "violation", "steps_walked", "distance")
REPORT_METRICS = ("cost", "cost_raw", "zmp_dev", "torque", "violation", "steps_walked",
                  "distance", "fall", "zc", "scuff", "vc", "gc1", "gc2", "progress",
                  "zmp_cop_gap", "unstable", "replay_steps_walked", "replay_distance",
                  "replay_walks")
#: Unit and one-line meaning of each of REPORT_METRICS (``edagait evaluate``).
METRIC_UNITS: dict[str, tuple[str, str]] = {
    "cost": ("1", "eq. 12 under the feasibility-first rule, normalized so that the nominal gait "
                  f"costs 1; >= {INFEASIBLE:g}: infeasible, {DEFERRED:g}-{INFEASIBLE:g}: not "
                  "confirmed by the long replay"),
    "cost_raw": ("1", "eq. 12 before the feasibility rule: beta_f f/f_ref + beta_g g/g_ref"),
    "zmp_dev": ("m^2", "f of eq. 12: mean over the sample poses of 1/2 (x_zmp - x_desired)^2"),
    "torque": ("N*m", "g of eq. 12: mean over the sample poses of sum_j |tau_j|"),
    "violation": ("1", "weighted sum of the constraint violations below; 0 = feasible"),
    "steps_walked": ("steps", "steps walked before a fall, of gait.num_steps simulated"),
    "distance": ("m", "forward travel of the hip over the rollout"),
    "fall": ("share", "share of the rollout spent fallen (hip too low or torso pitched over)"),
    "zc": ("m", "ZC, eq. 11: mean distance of the ZMP outside the support region"),
    "scuff": ("share", "share of the mid-swing samples in which the swing foot touches down"),
    "vc": ("rad/s", "VC, eq. 8: largest joint speed beyond the servo's limit"),
    "gc1": ("m", "GC1, eq. 4: link positions at the key poses outside their bounds, summed"),
    "gc2": ("rad", "GC2, eq. 5: key-pose angles beyond the joint limits, summed"),
    "progress": ("steps", "shortfall of the distance below objective.min_progress_ratio of "
                          "the nominal path, in step lengths"),
    "zmp_cop_gap": ("m", "mean |ZMP - centre of pressure| while the feet carry > 20 % of the "
                         "weight (a consistency check, not a constraint)"),
    "unstable": ("0/1", "1 when the simulator blew up (NaN state or a reset)"),
    "replay_steps_walked": ("steps", "steps walked in the long plain-MuJoCo replay "
                                     "(confirm.replay_steps)"),
    "replay_distance": ("m", "forward travel of the hip in that replay"),
    "replay_walks": ("0/1", "1 when the gait walked the whole replay"),
}


class RunError(Exception):
    """A run directory or gait file that cannot be used (reported as a usage error)."""


# ----------------------------------------------------------------------------------------------
# Output directory.


def is_run_dir(path: Path) -> bool:
    return (Path(path) / CONFIG_FILE).is_file()


def check_out_location(path: Path, option: str = "--out") -> None:
    """Raises RunError when ``path`` is a file, or when the nearest existing folder on the way
    to it is a file or is not writable (the check every output folder shares: ``--out`` of
    optimize, sweep and benchmark; creates nothing)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunError(f"{option} {path} exists and is not a directory")
    _check_folder(path, f"{option} {path}", missing_ok=True)


def check_out_file(path: Path, option: str = "--out", *, make_folder: bool = False,
                   error: type[RunError] | None = None) -> Path:
    """``path`` if a file may be written there, else raises ``error`` (RunError by default) in
    one line that starts with ``option path`` (with ``option=""``, with the path alone).

    The check every output file shares (``render --out`` and ``--video``, ``compare --out``,
    ``robustness --out``), made before any work so that nothing computed is lost to a figure
    that cannot be written: ``path`` is not a folder, nor an existing file that cannot be
    written; its folder exists (with ``make_folder``: or can be created), is a folder and is
    writable. The file's kind (its extension) is the caller's to check. Creates nothing.
    """
    path = Path(path)
    error = error or RunError
    prefix = f"{option} {path}" if option else str(path)
    if path.is_dir():
        raise error(f"{prefix} is a directory")
    if path.exists() and not os.access(path, os.W_OK):
        raise error(f"{prefix} exists and cannot be written")
    _check_folder(path.parent, prefix, missing_ok=make_folder, error=error)
    return path


def _check_folder(folder: Path, prefix: str, *, missing_ok: bool,
                  error: type[RunError] = RunError) -> None:
    """Raises ``error`` unless ``folder`` is a writable directory or, with ``missing_ok``, would
    be created under one (the nearest existing folder on the way to it). ``os.access`` asks
    the system, which knows what the permission bits do not tell: root, read-only mounts,
    immutable folders."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing != folder and not missing_ok:
        raise error(f"{prefix}: directory {folder} does not exist")
    if not existing.is_dir():
        raise error(f"{prefix}: {existing} is not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise error(f"{prefix}: directory {existing} is not writable")


def check_run_writable(run_dir: Path) -> None:
    """Raises RunError unless ``resume`` may write into ``run_dir``: the folder, its
    checkpoints/ and figures/ folders and the files a run rewrites, where they exist (creates
    nothing)."""
    run_dir = Path(run_dir)
    prefix = f"cannot resume {run_dir}"
    for folder in (run_dir, run_dir / CHECKPOINTS_DIR, run_dir / FIGURES_DIR):
        if folder == run_dir or folder.exists():
            _check_folder(folder, prefix, missing_ok=False)
    for name in (CONFIG_FILE, METRICS_FILE, DISTRIBUTION_FILE, MODEL_FILE, GAIT_FILE,
                 GAIT_DEG_FILE):
        if (run_dir / name).exists() and not os.access(run_dir / name, os.W_OK):
            raise RunError(f"{prefix}: {run_dir / name} cannot be written")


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
    check_out_location(path)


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


def update_config(run_dir: Path, **fields: Any) -> dict:
    """Sets ``fields`` in an existing ``config.json`` (and ``updated``), the rest kept; written
    atomically. Returns the new document. E.g. the record of an interrupted run:
    ``status="interrupted", generations_done=37``."""
    path = Path(run_dir) / CONFIG_FILE
    doc = _read_json(path)
    doc.update(fields, updated=time.strftime("%Y-%m-%dT%H:%M:%S"))
    _write_json(path, doc)
    return doc


def _numerics(prob) -> dict:
    """Precision, deterministic GPU ops, XLA_FLAGS, device of this process (edagait_jax.device)."""
    from edagait_jax.device import numerics_record
    from edagait_jax.sim import backends

    doc = numerics_record(getattr(prob, "precision", None))
    note = backends.resolve(prob.backend).note
    if note:
        doc["note"] = note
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


INT_COLUMNS = {"generation", "evaluations", "num_failed", "num_feasible", "num_infeasible",
               "population", "selected", "seed"}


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
        "num_feasible": _count(record, "num_feasible"),
        "num_infeasible": _count(record, "num_infeasible"),
        "elapsed_s": round(float(record.get("elapsed", 0.0)) + elapsed_offset, 4),
    }


def _count(record: dict[str, Any], name: str) -> float:
    """An integer count of ``record``, NaN where it was not recorded (a generation restored from
    a checkpoint written before the count existed)."""
    v = record.get(name)
    return math.nan if v is None or not math.isfinite(v) else int(v)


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


def logging_strategy(strategy: Strategy, appender: CsvAppender,
                     names: tuple[str, ...] = DECISION_NAMES) -> Strategy:
    """The strategy with ``ask`` logging the distribution it samples from (host loop only)."""
    ask = strategy.ask

    def logged_ask(key, state: StrategyState):
        appender.append(distribution_row(state, names))
        return ask(key, state)

    return strategy._replace(ask=logged_ask)


def truncate_csv(path: Path, keep: Callable[[dict], bool],
                 columns: list[str] | tuple[str, ...] | None = None,
                 renames: dict[str, str] | None = None) -> list[dict]:
    """Keeps the rows for which ``keep(row)``; returns them (file rewritten in place).

    With ``columns``, the file is rewritten with exactly those columns, so that rows appended
    afterwards line up with its header: an older file's columns are first renamed by
    ``renames`` (old name -> new name), a column it lacks is ``nan`` in its rows, one it has
    beyond ``columns`` is dropped.
    """
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        fieldnames = reader.fieldnames or []
        rows = [r for r in reader]
    if columns is not None:
        renames = renames or {}
        rows = [{renames.get(k, k): v for k, v in r.items()} for r in rows]
        rows = [{c: r.get(c, "nan") for c in columns} for r in rows]
        fieldnames = list(columns)
    kept = [r for r in rows if keep({k: float(v) for k, v in r.items()})]
    tmp = Path(str(path) + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fieldnames)
        w.writeheader()
        w.writerows(kept)
    tmp.replace(path)
    return [{k: float(v) for k, v in r.items()} for r in kept]
