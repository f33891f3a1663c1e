"""Compare runs: their convergence curves in one figure and their results in one table.

``edagait compare RUN_DIR...`` reads each run directory (``config.json``, ``metrics.csv`` and,
where it exists, ``best_gait.json``) written by ``edagait optimize`` or by ``edagait sweep``
(whose directory ``OUT`` stands for its runs ``OUT/runs/*``). Runs whose configs differ only in
the seed form a group: the figure draws the group's median best-so-far cost with its
interquartile band, the table adds the group's median and IQR. Costs are normalized by the
nominal gait of each run's robot (eq. 12), so runs of different robots or objectives are
refused unless forced.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edagait_jax.config import ConfigError, RunConfig
from edagait_jax.runs.files import (
    CONFIG_FILE,
    GAIT_FILE,
    METRICS_FILE,
    RunError,
    _read_json,
    check_out_file,
    is_run_dir,
    read_config,
    read_csv,
)
from edagait_jax.runs.sweeps import SWEEP_RUNS_DIR, format_table, is_sweep_dir, sweep_run_dirs
from edagait_jax.stats import median_iqr

__all__ = ["GROUP_COLUMNS", "PROBLEM_SECTIONS", "RUN_COLUMNS", "X_AXES", "Comparison", "Group",
           "Run", "check_figure_path", "compare", "draw", "fig_compare", "group_curve",
           "group_runs", "load_run", "problem_differences", "resolve_run_dirs", "run_curve"]

#: The x axes of the figure and the metrics.csv column each reads.
X_AXES = {"evaluations": "evaluations", "generations": "generation", "seconds": "elapsed_s"}
X_LABELS = {"evaluations": "evaluations (gaits simulated)", "generations": "generation",
            "seconds": "wall time (s)"}
#: The config sections that define the problem (robot, gait timing, eq. 12 and constraints).
PROBLEM_SECTIONS = ("spec", "gait", "objective")
#: Config keys that do not change a run's results, ignored when grouping seeds.
_NOT_RESULTS = ("eda.seed", "eda.checkpoint_every")
RUN_COLUMNS = ("run", "strategy", "P", "Q", "alpha", "sigma0", "seed", "generations",
               "evaluations", "best_cost", "zmp_dev_m2", "torque_Nm", "replay_steps",
               "walks_on", "wall_s")
GROUP_COLUMNS = ("group", "seeds", "best_cost_median", "best_cost_iqr", "zmp_dev_m2_median",
                 "torque_Nm_median", "replay_steps_median", "walks_on_median", "walks_on_iqr",
                 "wall_s_median")


@dataclasses.dataclass(frozen=True)
class Run:
    """One run directory as compare reads it.

    Attributes:
      path: the run directory.
      cfg, doc: its config and the whole config.json.
      metrics: metrics.csv as columns, each ``[G]`` (one row per generation).
      best: the best gait's metrics from best_gait.json (``cost``, ``zmp_dev``, ...), or {}.
      robustness: best_gait.json's robustness check (share, interval, robots, seed), or None.
      wall_s: the run's wall time (config.json ``wall_time_s``, else the last ``elapsed_s``).
      wall_shared_by: how many runs shared that wall time (a sweep's vmapped program), 1 alone.
    """

    path: Path
    cfg: RunConfig
    doc: dict[str, Any]
    metrics: dict[str, np.ndarray]
    best: dict[str, float]
    wall_s: float
    wall_shared_by: int
    robustness: dict[str, Any] | None = None

    @property
    def generations(self) -> int:
        return int(len(self.metrics["generation"]))

    @property
    def evaluations(self) -> int:
        return int(self.metrics["evaluations"][-1])

    @property
    def best_cost(self) -> float:
        """The emitted gait's cost (best_gait.json), else the run's last best-so-far cost."""
        return float(self.best.get("cost", self.metrics["best_so_far"][-1]))


@dataclasses.dataclass(frozen=True)
class Group:
    """Runs whose configs differ only in the seed (a single run is a group of one)."""

    label: str
    runs: tuple[Run, ...]


@dataclasses.dataclass(frozen=True)
class Comparison:
    """What :func:`compare` returns: the runs, their groups, the table rows, the figure."""

    runs: list[Run]
    groups: list[Group]
    run_rows: list[dict[str, Any]]
    group_rows: list[dict[str, Any]]
    x: str
    figure: Path | None
    warnings: list[str]

    def text(self) -> str:
        """The tables as printed by ``edagait compare``."""
        lines = [format_table([_shown(r) for r in self.run_rows], RUN_COLUMNS)]
        if any(r.get("walks_on_of") for r in self.run_rows):
            lines.append("walks_on: share of the robustness check's fresh perturbed robots "
                         "(best_gait.json's robustness) the run's gait walks 100 steps on")
        if any(r["wall_shared_by"] > 1 for r in self.run_rows):
            lines.append("wall_s marked *: wall time of one sweep program that ran several runs "
                         "together (vmapped), shared by them, not a per-run time")
        seeded = [r for r in self.group_rows if r["seeds"] > 1]
        if seeded:
            lines += ["", "groups of seeds (configs equal but for eda.seed): median and "
                          "interquartile range (q25-q75)",
                      format_table([_shown(r) for r in seeded], GROUP_COLUMNS)]
        if self.figure is not None:
            lines += ["", self.figure_line()]
        return "\n".join(lines)

    def figure_line(self) -> str:
        """The line that names the figure written (the last of :meth:`text`)."""
        seeded = any(r["seeds"] > 1 for r in self.group_rows)
        return (f"edagait: wrote {self.figure} (best cost so far against "
                f"{self.x}{'; seeds as median and IQR band' * seeded})")

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (NaN as null)."""
        return _jsonable({"x": self.x, "figure": None if self.figure is None else str(
            self.figure), "warnings": self.warnings, "runs": self.run_rows,
            "groups": self.group_rows})


# ----------------------------------------------------------------------------------------------
# Reading runs.


def resolve_run_dirs(paths: Sequence[str | Path]) -> list[Path]:
    """The run directories named by ``paths``: a run directory stands for itself, a sweep
    directory for its finished runs (``OUT/runs/*``). Raises RunError on anything else."""
    if not paths:
        raise RunError("compare needs at least one RUN_DIR")
    out: list[Path] = []
    for given in paths:
        path = Path(given)
        if not path.exists():
            raise RunError(f"{path}: no such directory")
        if not path.is_dir():
            raise RunError(f"{path} is not a run directory (a file, not a directory)")
        if is_run_dir(path):
            out.append(path)
        elif is_sweep_dir(path):
            found = sweep_run_dirs(path)
            if not found:
                raise RunError(f"{path} is a sweep directory with no finished run under "
                               f"{path / SWEEP_RUNS_DIR}")
            out += found
        else:
            raise RunError(f"{path} is not a run directory (no {CONFIG_FILE}) nor a sweep "
                           f"directory")
    seen: dict[Path, Path] = {}
    for p in out:
        key = p.resolve()
        if key in seen:
            raise RunError(f"{p} is given twice" + (f" (as {seen[key]})" if seen[key] != p
                                                     else ""))
        seen[key] = p
    return out


def load_run(path: Path) -> Run:
    """Reads one run directory; raises RunError (one line) when it cannot be compared."""
    path = Path(path)
    try:
        cfg, doc = read_config(path)
    except ConfigError as e:
        raise RunError(f"{path / CONFIG_FILE}: bad config: {e}") from None
    metrics_path = path / METRICS_FILE
    if not metrics_path.is_file():
        raise RunError(f"{path} has no {METRICS_FILE} (not a finished run?)")
    try:
        rows = read_csv(metrics_path)
    except (ValueError, TypeError) as e:
        raise RunError(f"{metrics_path}: malformed ({e})") from None
    if not rows:
        raise RunError(f"{metrics_path} is empty: no generation recorded")
    needed = ("generation", "evaluations", "best_so_far", "elapsed_s")
    missing = [c for c in needed if c not in rows[0]]
    if missing:
        raise RunError(f"{metrics_path}: no column {', '.join(missing)}")
    metrics = {k: np.asarray([r[k] for r in rows], np.float64) for k in rows[0]}
    best: dict[str, float] = {}
    check = None
    if (path / GAIT_FILE).is_file():
        gait = _read_json(path / GAIT_FILE)
        m = gait.get("metrics") if isinstance(gait, dict) else None
        if isinstance(m, dict):
            best = {k: float(v) for k, v in m.items() if isinstance(v, int | float)}
        c = gait.get("robustness") if isinstance(gait, dict) else None
        if isinstance(c, dict) and isinstance(c.get("share"), int | float):
            check = c
    wall = doc.get("wall_time_s")
    wall = float(wall) if isinstance(wall, int | float) else float(metrics["elapsed_s"][-1])
    sweep = doc.get("sweep")
    shared = int(sweep.get("runs_in_program", 1)) if isinstance(sweep, dict) else 1
    return Run(path=path, cfg=cfg, doc=doc, metrics=metrics, best=best, wall_s=wall,
               wall_shared_by=max(shared, 1), robustness=check)


def _flat(cfg: RunConfig, sections: Sequence[str] | None = None) -> dict[str, Any]:
    return {f"{s}.{k}": v for s, d in cfg.to_dict().items() if sections is None or s in sections
            for k, v in d.items()}


def problem_differences(runs: Sequence[Run]) -> list[str]:
    """The problem keys (spec, gait, objective) on which the runs disagree, as
    ``spec.total_mass (2.0 in A, 4.6 in B)``; empty when all runs solve one problem."""
    first = _flat(runs[0].cfg, PROBLEM_SECTIONS)
    out = []
    for run in runs[1:]:
        other = _flat(run.cfg, PROBLEM_SECTIONS)
        for key in first:
            if other[key] != first[key] and not any(d.startswith(f"{key} ") for d in out):
                out.append(f"{key} ({first[key]} in {runs[0].path}, {other[key]} in "
                           f"{run.path})")
    return out


# ----------------------------------------------------------------------------------------------
# Groups and curves.


def _run_flat(run: Run) -> dict[str, Any]:
    """The run's config as dotted keys, with ``eda.backend`` as the run resolved it (``auto``
    ran as ``mujoco`` or ``mjx``: config.json's ``backend``)."""
    flat = _flat(run.cfg)
    flat["eda.backend"] = run.doc.get("backend", flat["eda.backend"])
    return flat


def _group_key(run: Run) -> tuple:
    return tuple(sorted((k, str(v)) for k, v in _run_flat(run).items()
                        if k not in _NOT_RESULTS))


def _shows(name: str, value: Any) -> bool:
    """Whether a run's folder name already shows a setting's value (``P40_alpha0.01_seed0``
    shows 40, 0.01 and 0): the value, not inside a longer number or word."""
    text = str(value)
    edge = "0-9." if re.fullmatch(r"[-+0-9.e]+", text) else "A-Za-z0-9"
    return re.search(rf"(?<![{edge}]){re.escape(text)}(?![{edge}])", name) is not None


def _run_names(runs: Sequence[Run]) -> list[str]:
    """Each run's name in the legend: its folder as the table names it (:func:`_short`), or
    its path as given where two runs' folders have one name."""
    short = [_short(r.path) for r in runs]
    return [name if short.count(name) == 1 else str(r.path)
            for name, r in zip(short, runs, strict=True)]


def group_runs(runs: Sequence[Run], by_seed: bool = True) -> list[Group]:
    """Runs grouped by config less the seed (in the order first met); ``by_seed=False``: one
    group per run.

    A run alone is labelled by its folder (``runs/fast`` -> ``fast``), followed by the settings
    in which the groups differ that the folder's name does not already show (``fast
    (population=80)``; a sweep's ``P80_alpha0.01_seed0`` alone); a group of seeds by those
    settings and its seeds (``learning_rate=0.01 (seeds 0,1)``). The backend counts as each run
    resolved it, so an ``auto`` run on the native backend does not differ from a ``mujoco``
    one.
    """
    keyed: dict[Any, list[Run]] = {}
    for i, run in enumerate(runs):
        keyed.setdefault(_group_key(run) if by_seed else i, []).append(run)
    members = list(keyed.values())
    flats = [_run_flat(g[0]) for g in members]
    differ = [k for k in flats[0] if k not in _NOT_RESULTS
              and len({str(f[k]) for f in flats}) > 1]
    singles = [g[0] for g in members if len(g) == 1]
    names = dict(zip(map(id, singles), _run_names(singles), strict=True))
    groups = []
    for g, flat in zip(members, flats, strict=True):
        parts = {k: f"{k.split('.', 1)[1] if k.startswith('eda.') else k}={flat[k]}"
                 for k in differ}
        if len(g) > 1:
            seeds = ",".join(str(r.cfg.eda.seed) for r in g)
            label = f"{', '.join(parts.values()) or _settings(g[0].cfg)} (seeds {seeds})"
        else:
            name = names[id(g[0])]
            extra = [part for k, part in parts.items() if not _shows(name, flat[k])]
            label = f"{name} ({', '.join(extra)})" if extra else name
        groups.append(Group(label=label, runs=tuple(g)))
    return groups


def run_curve(run: Run, x: str = "evaluations") -> tuple[np.ndarray, np.ndarray]:
    """``(x [G], best_so_far [G])`` of one run against ``x`` (a key of :data:`X_AXES`)."""
    return run.metrics[X_AXES[x]], run.metrics["best_so_far"]


def group_curve(group: Group, x: str = "evaluations"
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x, median, q25, q75)`` of the best-so-far cost over the group's runs.

    Against generations or evaluations the runs are aligned generation by generation (up to the
    shortest run); against seconds each run's best-so-far step curve is read on a common grid
    of times from the moment every run has its first generation to the end of the longest run
    (a run that has ended keeps its final best).
    """
    curves = [run_curve(r, x) for r in group.runs]
    if x == "seconds":
        lo = max(float(c[0][0]) for c in curves)
        hi = max(float(c[0][-1]) for c in curves)
        grid = np.linspace(lo, hi, 200) if hi > lo else np.asarray([lo])
        ys = np.stack([y[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(y) - 1)]
                       for t, y in curves])
    else:
        n = min(len(c[0]) for c in curves)
        grid = curves[0][0][:n]
        ys = np.stack([y[:n] for _, y in curves])
    med, q25, q75 = median_iqr(ys, axis=0)
    return grid, med, q25, q75


# ----------------------------------------------------------------------------------------------
# Tables.


def _settings(cfg: RunConfig) -> str:
    e = cfg.eda
    return f"{e.strategy}, P={e.population}"


def _short(path: Path) -> str:
    """A run's name in the table: its folder, with its sweep folder when it is a sweep's run."""
    path = Path(path)
    if path.parent.name == SWEEP_RUNS_DIR and is_sweep_dir(path.parent.parent):
        return f"{path.parent.parent.name}/{path.name}"
    return path.name or str(path)


def _takes(cfg: RunConfig) -> tuple[bool, bool]:
    """Whether the run's strategy takes Q (num_selected) and alpha (learning_rate)."""
    from edagait_jax.eda import STRATEGY_INFO

    kw = STRATEGY_INFO[cfg.eda.strategy].kwargs
    return "num_selected" in kw, "learning_rate" in kw


def run_row(run: Run) -> dict[str, Any]:
    """One table row (RUN_COLUMNS, plus ``wall_shared_by``, ``replay_of`` and ``path``)."""
    e = run.cfg.eda
    takes_q, takes_alpha = _takes(run.cfg)
    replay_of = run.cfg.confirm.replay_steps
    return {
        "run": _short(run.path), "path": str(run.path), "strategy": e.strategy,
        "P": e.population, "Q": e.selected if takes_q else None,
        "alpha": e.learning_rate if takes_alpha else None, "sigma0": e.sigma0, "seed": e.seed,
        "generations": run.generations, "evaluations": run.evaluations,
        "best_cost": run.best_cost, "zmp_dev_m2": run.best.get("zmp_dev", math.nan),
        "torque_Nm": run.best.get("torque", math.nan),
        "replay_steps": run.best.get("replay_steps_walked", math.nan) if replay_of else math.nan,
        "walks_on": (float(run.robustness["share"]) if run.robustness else math.nan),
        "walks_on_of": run.robustness["robots"] if run.robustness else None,
        "replay_of": replay_of, "wall_s": run.wall_s, "wall_shared_by": run.wall_shared_by,
    }


def _iqr(values: Sequence[float]) -> tuple[float, float, float]:
    return median_iqr(values)


def group_row(group: Group, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The group's median and IQR of the run rows ``rows`` (GROUP_COLUMNS)."""
    med, q25, q75 = _iqr([r["best_cost"] for r in rows])
    return {
        "group": group.label, "seeds": len(rows), "best_cost_median": med,
        "best_cost_q25": q25, "best_cost_q75": q75, "best_cost_iqr": q75 - q25,
        "zmp_dev_m2_median": _iqr([r["zmp_dev_m2"] for r in rows])[0],
        "torque_Nm_median": _iqr([r["torque_Nm"] for r in rows])[0],
        "replay_steps_median": _iqr([r["replay_steps"] for r in rows])[0],
        **_walks_on(rows),
        "wall_s_median": _iqr([r["wall_s"] for r in rows])[0],
        "wall_shared_by": max(r["wall_shared_by"] for r in rows),
        "runs": [r["run"] for r in rows],
    }


def _walks_on(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Median and IQR of the runs' robustness-check shares (NaN where no run was checked)."""
    shares = [r["walks_on"] for r in rows if not math.isnan(r["walks_on"])]
    if not shares:
        return {"walks_on_median": math.nan, "walks_on_iqr": math.nan}
    med, q25, q75 = _iqr(shares)
    return {"walks_on_median": med, "walks_on_q25": q25, "walks_on_q75": q75,
            "walks_on_iqr": q75 - q25}


def _shown(row: dict[str, Any]) -> dict[str, Any]:
    """A row as the text table shows it: '-' for what a strategy does not take, replay steps
    as 'walked/of', a shared wall time starred, costs with four significant digits."""
    out = {}
    for k, v in row.items():
        if v is None or (isinstance(v, float) and math.isnan(v)):
            out[k] = "-"
        elif k in ("best_cost", "best_cost_median", "best_cost_iqr"):
            out[k] = f"{v:.4f}"
        elif k == "replay_steps":
            out[k] = f"{v:.0f}/{row['replay_of']}"
        elif k == "replay_steps_median":
            out[k] = f"{v:.0f}"
        elif k in ("walks_on", "walks_on_median", "walks_on_iqr"):
            out[k] = f"{100 * v:.1f}%"
        elif k in ("wall_s", "wall_s_median"):
            out[k] = f"{v:.1f}" + ("*" if row.get("wall_shared_by", 1) > 1 else "")
        elif k in ("zmp_dev_m2", "zmp_dev_m2_median"):
            out[k] = f"{v:.3e}"
        elif k in ("torque_Nm", "torque_Nm_median"):
            out[k] = f"{v:.4f}"
        else:
            out[k] = v
    return out


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_jsonable(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return _jsonable(o.item())
    return o


# ----------------------------------------------------------------------------------------------
# The figure and the command.


def fig_compare(groups: Sequence[Group], path: Path, x: str = "evaluations") -> Path:
    """Best-so-far cost against ``x``: one line per single run, the median line and its
    interquartile band per group of seeds (log y; the nominal gait at cost 1)."""
    from edagait_jax._extras import pyplot
    from edagait_jax.stats import DPI

    plt = pyplot()
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    for i, g in enumerate(groups):
        color = f"C{i % 10}"
        if len(g.runs) > 1:
            gx, med, q25, q75 = group_curve(g, x)
            ax.fill_between(gx, q25, q75, color=color, alpha=0.25, lw=0, step="post")
            ax.step(gx, med, where="post", color=color, lw=2, marker=_marker(gx),
                    label=f"{g.label}: median, IQR band")
        else:
            rx, ry = run_curve(g.runs[0], x)
            ax.step(rx, ry, where="post", color=color, lw=1.5, marker=_marker(rx),
                    label=g.label)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="nominal gait (cost 1 by normalization)")
    ax.set_yscale("log")
    if x != "seconds":
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(X_LABELS[x])
    ax.set_ylabel("best cost so far, eq. 12 (normalized)")
    ax.set_title("Convergence of the compared runs")
    ax.legend(fontsize=7, frameon=False)
    ax.grid(alpha=0.3, which="both")
    path = Path(path)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _marker(points: np.ndarray) -> str | None:
    """Dots on a curve of few points (a short run would otherwise draw almost nothing)."""
    return "." if len(points) <= 30 else None


def check_figure_path(out: Path, make_folder: bool = False) -> None:
    """Raises RunError unless ``out`` is a PNG path that can be written (in an existing,
    writable folder, or with ``make_folder`` one that can be created:
    :func:`edagait_jax.runs.files.check_out_file`) and the viz extra, which draws it, is
    installed."""
    from edagait_jax._extras import missing

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise RunError(f"--out {out}: the figure is written as PNG (FILE.png)")
    check_out_file(out, make_folder=make_folder)
    if why := missing("figures"):
        raise RunError(why)


def compare(paths: Sequence[str | Path], *, out: Path | None = None, x: str = "evaluations",
            force: bool = False, by_seed: bool = True, make_folder: bool = False) -> Comparison:
    """Reads the runs of ``paths``, groups them and, with ``out``, draws the figure (with
    ``make_folder``, into a folder created when missing, once everything else passed).

    Raises:
      RunError: a path that is not a run (or sweep) directory, a run without generations, runs
        of different problems without ``force``, a bad ``out``; everything is checked before
        the figure is written.
    """
    if x not in X_AXES:
        raise RunError(f"--x {x!r}: expected one of {', '.join(X_AXES)}")
    if out is not None:
        check_figure_path(out, make_folder)
    runs = [load_run(p) for p in resolve_run_dirs(paths)]
    warnings = []
    diff = problem_differences(runs)
    if diff:
        text = (f"runs of different problems differ in {diff[0]}"
                + (f" and {len(diff) - 1} more key(s)" if len(diff) > 1 else "")
                + "; costs are normalized by each robot's nominal gait and do not compare")
        if not force:
            raise RunError(f"{text}; pass --force to compare them anyway")
        warnings.append(text)
    groups = group_runs(runs, by_seed)
    rows_by_run = {id(r): run_row(r) for r in runs}
    run_rows = [rows_by_run[id(r)] for g in groups for r in g.runs]
    group_rows = [group_row(g, [rows_by_run[id(r)] for r in g.runs]) for g in groups]
    result = Comparison(runs=runs, groups=groups, run_rows=run_rows, group_rows=group_rows,
                        x=x, figure=None, warnings=warnings)
    return result if out is None else draw(result, out, make_folder)


def draw(result: Comparison, out: Path, make_folder: bool = False) -> Comparison:
    """``result`` with its figure drawn into ``out`` (checked by :func:`check_figure_path`
    beforehand; with ``make_folder``, its folder is created when missing)."""
    if make_folder:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
    return dataclasses.replace(result, figure=fig_compare(result.groups, out, result.x))
