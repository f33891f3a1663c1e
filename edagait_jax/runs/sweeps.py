"""Many runs at once: a grid of population sizes, learning rates and seeds, and its table.

Runs of one population size are vmapped together (one batched evaluation of all their gaits per
generation, :func:`edagait_jax.sweep.vmapped_runs`) where the strategy's runs vmap
(:data:`edagait_jax.eda.STRATEGY_INFO`), the others run one after another. Every run's best
gait is scored again and replayed for the long replay. The sweep directory ``OUT``::

    sweep.json           the base config, the grid, the run names, status
    sweep.csv            one row per run (SWEEP_COLUMNS)
    runs/<name>/         one run directory per run, in the layout ``edagait compare`` reads:
                         config.json, metrics.csv (one row per generation), best_gait.json,
                         model.xml (no checkpoints, no distribution.csv, no figures)

Progress: while a program runs, :class:`SweepProgress` reports it on a stream (stderr in the
CLI): a tqdm bar on a terminal, a plain line at most every 5 s and one for the last generation
elsewhere, from the host loop of :func:`~edagait_jax.sweep.vmapped_runs` (its callback, with the
best-so-far costs it already holds on the host: no extra device work).

Wall time: the runs vmapped together are one program, so a run has no wall time of its own;
``program_wall_s`` is the wall time of the whole program (shared by its ``runs_in_program``
runs), and each run's ``elapsed_s`` in metrics.csv and ``wall_time_s`` in config.json are that
program's too (config.json says so under ``sweep``).
"""

from __future__ import annotations

import itertools
import math
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

import edagait_jax
from edagait_jax.config import RunConfig
from edagait_jax.progress import Progress, optional_phase
from edagait_jax.runs.build import (
    host_objective,
    make_problem,
    strategy_from_config,
)
from edagait_jax.runs.files import (
    CONFIG_FILE,
    GAIT_FILE,
    METRICS_COLUMNS,
    METRICS_FILE,
    MODEL_FILE,
    RunError,
    _read_json,
    _write_json,
    check_out_location,
    is_run_dir,
    record_to_row,
    write_config,
    write_csv,
)
from edagait_jax.runs.gaitfile import gait_document, write_gait
from edagait_jax.runs.handover import hand_over

__all__ = ["SWEEP_COLUMNS", "SWEEP_DOC", "SWEEP_FILE", "SWEEP_FORMAT", "SWEEP_RUNS_DIR",
           "RunError", "SweepProgress", "check_grid", "check_sweep_dir", "format_table",
           "is_sweep_dir", "run_name", "run_sweep", "sweep_run_dirs"]

SWEEP_FILE = "sweep.csv"
SWEEP_DOC = "sweep.json"
SWEEP_RUNS_DIR = "runs"
SWEEP_FORMAT = "edagait-sweep/1"
SWEEP_COLUMNS = ("population", "selected", "learning_rate", "seed", "best_cost", "zmp_dev",
                 "torque", "steps_walked", "distance", "replay_steps_walked", "replay_distance",
                 "robust_share", "robust_lo", "robust_hi", "evaluations", "runs_in_program",
                 "program_wall_s", "program_evals_per_s",
                 "run_dir")
#: What the two program columns mean, printed under the table.
WALL_NOTE = ("program_wall_s: wall time of the one program that ran runs_in_program runs "
             "together (vmapped), shared by them, not a per-run time; program_evals_per_s: "
             "that program's evaluations per second")


class SweepProgress(Progress):
    """Progress of one sweep program (its runs vmapped together), the cadence and wording of
    :class:`~edagait_jax.progress.Progress` but one line for all the program's runs: the
    median and the best of their best-so-far costs, the program's evaluations per second (all
    runs), the time of the program and its ETA::

        sweep P=40, 4 runs (program 1/2): generation 37/200, best so far: median 0.4561, best
        0.4402 of 4 runs, 1820 evals/s, 12 s, about 14 s left

    (one line). :meth:`update` takes ``{"generation": g, "best_so_far": array [R]}``. Plain
    lines come at most every ``interval_s`` seconds, whatever the generations (``every=1``:
    a line is never held back by a count of generations, so a log sees one every
    ``interval_s`` plus one generation), and one for the last generation.
    """

    def __init__(self, total: int, runs: int, population_size: int, *,
                 stream: TextIO | None = None, interval_s: float = 5.0, desc: str = "sweep",
                 clock: Callable[[], float] = time.monotonic, heartbeat: bool = True):
        super().__init__(total, 0, runs * population_size, stream=stream,
                         interval_s=interval_s, every=1, clock=clock, desc=desc,
                         heartbeat=heartbeat)

    def summary(self, record: dict[str, Any]) -> tuple[dict[str, str], str]:
        best = np.asarray(record["best_so_far"], np.float64).reshape(-1)
        median, lowest = float(np.median(best)), float(np.min(best))
        return ({"median": f"{median:.4g}", "best": f"{lowest:.4g}"},
                f"best so far: median {median:.4g}, best {lowest:.4g} of {best.size} "
                f"run{'s' * (best.size > 1)}")


def run_name(population: int, learning_rate: float, seed: int) -> str:
    """The folder of one run under ``OUT/runs/``: ``P40_alpha0.01_seed0``."""
    return f"P{population}_alpha{learning_rate:g}_seed{seed}"


def is_sweep_dir(path: Path) -> bool:
    """Whether ``path`` holds a sweep (its sweep.json or sweep.csv)."""
    path = Path(path)
    return (path / SWEEP_DOC).is_file() or (path / SWEEP_FILE).is_file()


def sweep_run_dirs(path: Path) -> list[Path]:
    """The run directories of the sweep in ``path``, in grid order (sweep.json), finished ones
    only; runs of an older sweep without sweep.json in name order."""
    path = Path(path)
    names: list[str] = []
    if (path / SWEEP_DOC).is_file():
        doc = _read_json(path / SWEEP_DOC)
        names = [str(n) for n in doc.get("runs", [])] if isinstance(doc, dict) else []
    elif (path / SWEEP_RUNS_DIR).is_dir():
        names = sorted(p.name for p in (path / SWEEP_RUNS_DIR).iterdir())
    return [path / SWEEP_RUNS_DIR / n for n in names
            if is_run_dir(path / SWEEP_RUNS_DIR / n)
            and (path / SWEEP_RUNS_DIR / n / METRICS_FILE).is_file()]


def check_grid(populations: Sequence[int], learning_rates: Sequence[float],
               seeds: Sequence[int], strategy: str | None = None) -> None:
    """Raises RunError on an empty axis or a value listed twice (the options named), and on
    more than one learning rate for a ``strategy`` that takes none (CMA-ES, the GA:
    ``"learning_rate"`` not in its :data:`~edagait_jax.eda.STRATEGY_INFO` keywords), whose
    runs at different rates would repeat each other, or on one rate other than
    ``eda.learning_rate``'s default for it (the strategy would ignore it)."""
    from edagait_jax.config import EDAConfig
    from edagait_jax.eda import STRATEGY_INFO

    for option, values in (("--populations", populations),
                           ("--learning-rates", learning_rates), ("--seeds", seeds)):
        if not values:
            raise RunError(f"{option} is empty: the sweep grid has no run")
        twice = sorted({v for v in values if list(values).count(v) > 1})
        if twice:
            raise RunError(f"{option} lists {', '.join(f'{v:g}' for v in twice)} more than "
                           "once")
    if (strategy is not None and len(learning_rates) > 1
            and "learning_rate" not in STRATEGY_INFO[strategy].kwargs):
        takers = ", ".join(n for n, i in STRATEGY_INFO.items() if "learning_rate" in i.kwargs)
        raise RunError(f"--learning-rates {','.join(f'{a:g}' for a in learning_rates)}: "
                       f"strategy {strategy} takes no learning rate, so its runs at these "
                       f"rates would repeat each other; leave --learning-rates out, or "
                       f"sweep a strategy that takes one ({takers})")
    if (strategy is not None and learning_rates[0] != EDAConfig.learning_rate
            and "learning_rate" not in STRATEGY_INFO[strategy].kwargs):
        raise RunError(f"{strategy} ignores --learning-rates {learning_rates[0]:g} (it has no "
                       "such parameter); drop --learning-rates")


def check_sweep_dir(out: Path, overwrite: bool = False) -> None:
    """Raises RunError unless ``out`` may receive a sweep (creates nothing).

    Refused: a file; a run directory of ``edagait optimize`` (its files would mix with the
    sweep's); a non-empty directory that holds no sweep; a sweep, unless ``overwrite``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} exists and is not a directory")
    if out.is_dir():
        if is_run_dir(out):
            raise RunError(f"--out {out} holds an optimize run ({CONFIG_FILE}); a sweep would "
                           "mix its files with the run's; choose another --out")
        if is_sweep_dir(out):
            if not overwrite:
                raise RunError(f"--out {out} already holds a sweep ({SWEEP_FILE}); pass "
                               "--overwrite to replace it")
        elif any(out.iterdir()):
            raise RunError(f"--out {out} is a non-empty directory that holds no sweep; choose "
                           "another --out")
    check_out_location(out)


def _prepare_sweep_dir(out: Path, overwrite: bool) -> None:
    """Creates ``out``; with ``overwrite``, first removes the files of a sweep it holds (its
    sweep.json, sweep.csv and runs/, nothing else)."""
    check_sweep_dir(out, overwrite)
    if overwrite and out.is_dir() and is_sweep_dir(out):
        for name in (SWEEP_DOC, SWEEP_FILE):
            (out / name).unlink(missing_ok=True)
        if (out / SWEEP_RUNS_DIR).is_dir():
            shutil.rmtree(out / SWEEP_RUNS_DIR)
    (out / SWEEP_RUNS_DIR).mkdir(parents=True, exist_ok=True)


def run_sweep(base: RunConfig, populations: Sequence[int], learning_rates: Sequence[float],
              seeds: Sequence[int], out: Path, *, overwrite: bool = False,
              command: list[str] | None = None, log: Callable[[str], None] | None = None,
              progress: Callable[[str], None] | None = None,
              progress_stream: TextIO | None = None,
              progress_interval_s: float = 5.0) -> list[dict]:
    """Runs the grid ``populations x learning_rates x seeds`` of ``base`` into ``out``; writes
    and returns the table rows (``SWEEP_COLUMNS``).

    Everything is checked (the grid, ``out``, every run's config, the robot) before anything is
    written. Each run's directory (``out/runs/<name>``) is written when its program ends.

    Args:
      log: receives the start line.
      progress: receives a line per run and per program after each program (and the
        robustness check's line).
      progress_stream: where :class:`SweepProgress` reports each program while it runs (a bar
        on a terminal, plain lines elsewhere); None: nothing.
      progress_interval_s: least seconds between two of its plain lines.
    """
    from edagait_jax.eda import STRATEGY_INFO
    from edagait_jax.sweep import vmapped_runs

    out = Path(out)
    check_grid(populations, learning_rates, seeds, strategy=base.eda.strategy)
    check_sweep_dir(out, overwrite)
    grid = [base.with_overrides({"eda.population": p, "eda.selected": max(2, p // 2),
                                 "eda.learning_rate": a, "eda.seed": s})
            for p, a, s in itertools.product(populations, learning_rates, seeds)]
    prob = make_problem(base)  # validates the robot: an error here is the command's one line
    prob.ensure_reference()
    vmappable = STRATEGY_INFO[base.eda.strategy].vmappable
    groups: dict[int, list] = {}
    for cfg in grid:  # runs of one population size share shapes: vmapped together
        groups.setdefault(cfg.eda.population if vmappable else id(cfg), []).append(cfg)
    strategies = [strategy_from_config(group[0], prob) for group in groups.values()]
    names = [run_name(c.eda.population, c.eda.learning_rate, c.eda.seed) for c in grid]
    _prepare_sweep_dir(out, overwrite)
    doc = {"format": SWEEP_FORMAT, "edagait_version": edagait_jax.__version__,
           "base_config": base.to_dict(),
           "grid": {"populations": list(populations), "learning_rates": list(learning_rates),
                    "seeds": list(seeds)},
           "runs": names, "runs_dir": SWEEP_RUNS_DIR, "status": "running",
           "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if command is not None:
        doc["command"] = command
    _write_json(out / SWEEP_DOC, doc)
    nominal = np.asarray(prob.nominal(), np.float32)
    if log is not None:
        g = base.eda.generations
        log(f"edagait: sweep of {len(grid)} run{'s' * (len(grid) != 1)} x {g} "
            f"generation{'s' * (g != 1)} "
            f"(backend {prob.backend}) -> {out}")
    rows: list[dict] = []
    for number, (group, strategy) in enumerate(zip(groups.values(), strategies, strict=True), 1):
        records: list[list[dict]] = [[] for _ in group]

        def keep(per_run, records=records):
            for mine, record in zip(records, per_run, strict=True):
                mine.append(record)

        meter = None
        if progress_stream is not None:
            meter = SweepProgress(
                group[0].eda.generations, len(group), group[0].eda.population,
                stream=progress_stream, interval_s=progress_interval_s,
                desc=f"sweep P={group[0].eda.population}, {len(group)} "
                     f"run{'s' * (len(group) > 1)} (program {number}/{len(groups)})")

        def report(generation, best, meter=meter):
            meter.update({"generation": generation, "best_so_far": best})

        objective = host_objective(prob, base)
        t0 = time.perf_counter()
        try:
            states, _ = vmapped_runs(objective, strategy,
                                     [c.eda.seed for c in group],
                                     [c.eda.learning_rate for c in group], nominal,
                                     group[0].eda.sigma0, group[0].eda.generations,
                                     callback=report if meter is not None else None,
                                     on_records=keep)
        finally:
            if meter is not None:
                meter.close()
        wall = time.perf_counter() - t0
        best = np.asarray(states.best_solution)
        done = hand_over(
            base, prob, objective, best, nominal,
            say=(lambda text: progress(f"  {text}")) if progress is not None else print_nothing,
            phase=lambda desc, unit="items": optional_phase(progress_stream, desc, unit,
                                                            interval_s=progress_interval_s))
        scored, nominal_m, checks = done.metrics, done.nominal, done.checks
        for i, (cfg, m) in enumerate(zip(group, scored, strict=True)):
            name = run_name(cfg.eda.population, cfg.eda.learning_rate, cfg.eda.seed)
            _write_run(out / SWEEP_RUNS_DIR / name, cfg, prob, best[i], m, nominal_m,
                       records[i], wall, len(group), command, checks[i],
                       done.certificates[i])
            c = checks[i] or {"share": float("nan"), "interval": [float("nan")] * 2}
            evals = cfg.eda.generations * cfg.eda.population
            row = dict(population=cfg.eda.population, selected=cfg.eda.selected,
                       learning_rate=cfg.eda.learning_rate, seed=cfg.eda.seed,
                       best_cost=m["cost"], zmp_dev=m["zmp_dev"], torque=m["torque"],
                       steps_walked=m["steps_walked"], distance=m["distance"],
                       replay_steps_walked=m.get("replay_steps_walked", float("nan")),
                       replay_distance=m.get("replay_distance", float("nan")),
                       robust_share=c["share"], robust_lo=c["interval"][0],
                       robust_hi=c["interval"][1], evaluations=evals, runs_in_program=len(group),
                       program_wall_s=round(wall, 3),
                       program_evals_per_s=round(evals * len(group) / wall, 1),
                       run_dir=str(out / SWEEP_RUNS_DIR / name))
            rows.append(row)
            if progress is not None:
                progress(f"  [{len(rows)}/{len(grid)}] P={row['population']} "
                         f"alpha={row['learning_rate']} seed={row['seed']}: best cost "
                         f"{row['best_cost']:.4f}"
                         + (f", walks on {100 * c['share']:.1f} % of the check's robots"
                            if checks[i] else ""))
        if progress is not None:
            progress(f"  {len(group)} run{'s' * (len(group) > 1)} of P={group[0].eda.population}"
                     f" in one program{' (vmapped together)' * (len(group) > 1)}: {wall:.1f} s")
    write_csv(out / SWEEP_FILE, SWEEP_COLUMNS, rows)
    doc.update(status="done", updated=time.strftime("%Y-%m-%dT%H:%M:%S"))
    _write_json(out / SWEEP_DOC, doc)
    return rows


def print_nothing(text: str) -> None:
    """The sweep's line of a hand-over step without ``progress``: nothing."""
    del text


def _write_run(run_dir: Path, cfg: RunConfig, prob, best: np.ndarray, metrics: dict,
               nominal_metrics: dict, records: list[dict], wall: float, shared_by: int,
               command: list[str] | None, check: dict | None = None,
               certificate: dict | None = None) -> None:
    """One sweep run's directory: model.xml, metrics.csv, best_gait.json (with its check and,
    under ``confirm.min_robustness``, its certificate), config.json."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / MODEL_FILE).write_text(prob.mjcf)
    write_csv(run_dir / METRICS_FILE, METRICS_COLUMNS, [record_to_row(r) for r in records])
    write_gait(run_dir / GAIT_FILE,
               gait_document(cfg, np.asarray(best, np.float64), metrics=metrics,
                             nominal_metrics=nominal_metrics, reference=prob.reference,
                             source=str(run_dir), robustness=check, certificate=certificate))
    note = ("this run was one of the runs_in_program runs vmapped together in one program: "
            "wall_time_s and the elapsed_s of metrics.csv are that program's wall time, "
            "shared by its runs" if shared_by > 1 else
            "this run was a program of its own: wall_time_s is its wall time")
    write_config(run_dir, cfg, prob, command=command, status="done",
                 extra={"generations_done": len(records), "wall_time_s": round(wall, 4),
                        "sweep": {"dir": "../..", "runs_in_program": shared_by,
                                  "wall_time_shared": shared_by > 1, "note": note},
                        "summary": {"best_cost": metrics["cost"],
                                    "nominal_cost": nominal_metrics["cost"],
                                    "replay_steps_walked": metrics.get("replay_steps_walked"),
                                    "robustness": check,
                                    **({"certificate": certificate}
                                       if certificate is not None else {})}})


def format_table(rows: list[dict], columns) -> str:
    """A right-aligned text table of ``rows`` (dicts) in ``columns`` order."""
    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}" if math.isfinite(v) else str(v)
        return str(v)

    cells = [[cell(r[c]) for c in columns] for r in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) if cells else len(c)
              for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)
