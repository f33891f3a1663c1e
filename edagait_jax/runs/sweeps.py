"""Many runs at once: a grid of population sizes, learning rates and seeds, and its table.

Runs of one population size are vmapped together (one batched evaluation of all their gaits per
generation, :func:`edagait_jax.sweep.vmapped_runs`) where the strategy's runs vmap
(:data:`edagait_jax.eda.STRATEGY_INFO`), the others run one after another. Every run's best
gait is scored again and replayed for the long replay; the rows go to ``OUT/sweep.csv``.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from edagait_jax.config import RunConfig
from edagait_jax.runs.build import evaluate_gaits, host_objective, make_problem, make_strategy
from edagait_jax.runs.files import RunError, write_csv

__all__ = ["SWEEP_COLUMNS", "SWEEP_FILE", "RunError", "check_sweep_dir", "format_table",
           "run_sweep"]

SWEEP_FILE = "sweep.csv"
SWEEP_COLUMNS = ("population", "selected", "learning_rate", "seed", "best_cost", "zmp_dev",
                 "torque", "steps_walked", "distance", "replay_steps_walked", "replay_distance",
                 "evaluations", "wall_s", "evals_per_s")


def check_sweep_dir(out: Path) -> None:
    """Raises RunError unless ``out`` may receive a sweep (creates nothing)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} exists and is not a directory")
    if (out / SWEEP_FILE).exists():
        raise RunError(f"--out {out} already holds a {SWEEP_FILE}")


def run_sweep(base: RunConfig, populations: Sequence[int], learning_rates: Sequence[float],
              seeds: Sequence[int], out: Path, *, log: Callable[[str], None] | None = None,
              progress: Callable[[str], None] | None = None) -> list[dict]:
    """Runs the grid ``populations x learning_rates x seeds`` of ``base``; writes and returns
    the table rows (``SWEEP_COLUMNS``)."""
    from edagait_jax.eda import STRATEGY_INFO
    from edagait_jax.sweep import vmapped_runs

    out = Path(out)
    check_sweep_dir(out)
    grid = [base.with_overrides({"eda.population": p, "eda.selected": max(2, p // 2),
                                 "eda.learning_rate": a, "eda.seed": s})
            for p, a, s in itertools.product(populations, learning_rates, seeds)]
    prob = make_problem(base)
    prob.ensure_reference()
    out.mkdir(parents=True, exist_ok=True)
    nominal = np.asarray(prob.nominal(), np.float32)
    if log is not None:
        log(f"edagait: sweep of {len(grid)} runs x {base.eda.generations} generations "
            f"(backend {prob.backend}) -> {out / SWEEP_FILE}")
    vmappable = STRATEGY_INFO[base.eda.strategy].vmappable
    groups: dict[int, list] = {}
    for cfg in grid:  # runs of one population size share shapes: vmapped together
        groups.setdefault(cfg.eda.population if vmappable else id(cfg), []).append(cfg)
    rows: list[dict] = []
    for group in groups.values():
        strategy = make_strategy(group[0], prob)
        t0 = time.perf_counter()
        states, _ = vmapped_runs(host_objective(prob), strategy, [c.eda.seed for c in group],
                                 [c.eda.learning_rate for c in group], nominal,
                                 group[0].eda.sigma0, group[0].eda.generations)
        wall = time.perf_counter() - t0
        best = np.asarray(states.best_solution)
        for cfg, m in zip(group, evaluate_gaits(prob, best), strict=True):
            evals = cfg.eda.generations * cfg.eda.population
            row = dict(population=cfg.eda.population, selected=cfg.eda.selected,
                       learning_rate=cfg.eda.learning_rate, seed=cfg.eda.seed,
                       best_cost=m["cost"], zmp_dev=m["zmp_dev"], torque=m["torque"],
                       steps_walked=m["steps_walked"], distance=m["distance"],
                       replay_steps_walked=m.get("replay_steps_walked", float("nan")),
                       replay_distance=m.get("replay_distance", float("nan")),
                       evaluations=evals, wall_s=round(wall / len(group), 3),
                       evals_per_s=round(evals * len(group) / wall, 1))
            rows.append(row)
            if progress is not None:
                progress(f"  [{len(rows)}/{len(grid)}] P={row['population']} "
                         f"alpha={row['learning_rate']} seed={row['seed']}: best cost "
                         f"{row['best_cost']:.4f}")
        if progress is not None:
            progress(f"  {len(group)} runs of P={group[0].eda.population} vmapped together: "
                     f"{wall:.1f} s")
    write_csv(out / SWEEP_FILE, SWEEP_COLUMNS, rows)
    return rows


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
