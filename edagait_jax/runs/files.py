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
from edagait_jax.biped.gait import NUM_DIMS
from edagait_jax.checkpoint import CHECKPOINTS_DIR
from edagait_jax.config import RunConfig

__all__ = [
    "CHECKPOINTS_DIR",
    "CONFIG_FILE",
    "METRICS_FILE",
    "DISTRIBUTION_FILE",
    "GAIT_FILE",
    "GAIT_DEG_FILE",
    "MODEL_FILE",
    "FIGURES_DIR",
    "GAIT_FORMAT",
    "DEFERRED_COST",
    "METRICS_COLUMNS",
    "AUX_NAMES",
    "REPORT_METRICS",
    "INT_COLUMNS",
    "RunError",
    "is_run_dir",
    "check_out_dir",
    "prepare_out_dir",
    "latest_checkpoint",
    "device_string",
    "write_config",
    "read_config",
    "record_to_row",
    "read_csv",
    "write_csv",
    "CsvAppender",
    "distribution_columns",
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


