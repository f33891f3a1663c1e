"""Do MJX and native MuJoCo rank gaits alike? Agreement statistics of two evaluations.

The optimizer only uses the *ranking* of a population (the Q best of P move the distribution,
eqs. 13-14), so the backends agree when they pick the same Q-best gaits, not when their costs are
equal. :func:`backend_agreement` draws N gaits from N(nominal, sigma), evaluates them natively
and with MJX, normalizes both by the native nominal gait's reference (one eq. 12 scale for both),
and reports (:func:`compare`):

* ``feasibility_agreement``: share of gaits with the same feasible / infeasible verdict;
* ``spearman_fitness``: rank correlation of the fitness over all gaits (eq. 12 with the
  feasibility-first rule, so infeasible gaits rank by their violation);
* ``spearman_cost_feasible``: rank correlation of the raw eq. 12 cost over the gaits feasible in
  both backends (``num_jointly_feasible`` of them);
* ``overlap_mean`` / ``overlap_worst``: the share of common gaits in the Q best of each block of P
  consecutive gaits (one EDA generation each; P = 40, Q = 20 as in the paper);
* ``same_best``: whether both backends' best gait (lowest fitness) is the same one.

With ``repeat = K > 1`` MJX evaluates the same gaits K times in the same process: the largest
absolute difference of every metric and the feasibility flips between the first and each later
evaluation measure (non-)determinism.
"""

from __future__ import annotations

import time

import jax
import numpy as np
from scipy.stats import spearmanr

from edagait_jax.objective.bands import INFEASIBLE


def sample_gaits(problem, num_gaits: int, sigma: float, seed: int = 0) -> np.ndarray:
    """``[N, D]`` float32 gaits: the nominal plus N(0, sigma^2) rad noise (numpy, seeded)."""
    rng = np.random.default_rng(seed)
    x = problem.nominal() + rng.normal(0.0, sigma, (num_gaits, problem.num_dims))
    return x.astype(np.float32)


def scored(problem, metrics: dict, reference: tuple[float, float]) -> dict[str, np.ndarray]:
    """Fitness, raw eq. 12 cost and feasibility ``[N]`` of raw metrics under ``reference``."""
    old, problem.reference = problem.reference, (float(reference[0]), float(reference[1]))
    try:
        fitness, cost = problem.cost({k: jax.numpy.asarray(v) for k, v in metrics.items()})
    finally:
        problem.reference = old
    fitness = np.asarray(fitness, np.float64)
    return dict(fitness=fitness, cost=np.asarray(cost, np.float64), feasible=fitness < INFEASIBLE)


def qbest_overlap(fitness_a, fitness_b, block: int = 40, q: int = 20) -> np.ndarray:
    """Share of common members of the ``q`` best (lowest) of each full ``block`` ``[N // block]``.

    Ties are broken by index (a stable sort), as the EDA's ranking does.
    """
    a, b = np.asarray(fitness_a), np.asarray(fitness_b)
    out = []
    for s in range(0, len(a) - block + 1, block):
        best_a = set(np.argsort(a[s:s + block], kind="stable")[:q])
        best_b = set(np.argsort(b[s:s + block], kind="stable")[:q])
        out.append(len(best_a & best_b) / q)
    return np.asarray(out)


def _spearman(a, b) -> float:
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def compare(ref: dict, other: dict, block: int = 40, q: int = 20) -> dict:
    """Agreement of two scored evaluations (:func:`scored`) of the same gaits; ``ref`` is the
    reference backend (native MuJoCo), ``other`` the one under test."""
    joint = ref["feasible"] & other["feasible"]
    overlap = qbest_overlap(ref["fitness"], other["fitness"], block, q)
    return dict(
        num_gaits=int(len(ref["fitness"])),
        num_feasible_ref=int(ref["feasible"].sum()),
        num_feasible_other=int(other["feasible"].sum()),
        num_jointly_feasible=int(joint.sum()),
        feasibility_agreement=float(np.mean(ref["feasible"] == other["feasible"])),
        spearman_fitness=_spearman(ref["fitness"], other["fitness"]),
        spearman_cost_feasible=_spearman(ref["cost"][joint], other["cost"][joint]),
        overlap_mean=float(overlap.mean()) if overlap.size else float("nan"),
        overlap_worst=float(overlap.min()) if overlap.size else float("nan"),
        num_blocks=int(overlap.size),
        same_best=bool(np.argmin(ref["fitness"]) == np.argmin(other["fitness"])),
        best_ref=int(np.argmin(ref["fitness"])),
        best_other=int(np.argmin(other["fitness"])),
        best_ref_feasible_in_other=bool(other["feasible"][np.argmin(ref["fitness"])]),
    )


def repeat_differences(runs: list[dict]) -> dict:
    """Largest |difference| of each metric, and feasibility flips, of runs 2..K against run 1."""
    first = runs[0]
    diffs = {k: 0.0 for k in first}
    flips = 0
    for r in runs[1:]:
        for k in first:
            a, b = np.asarray(first[k], np.float64), np.asarray(r[k], np.float64)
            diffs[k] = max(diffs[k], float(np.max(np.abs(a - b))) if a.size else 0.0)
        flips = max(flips, int(np.sum((first["violation"] <= 0) != (r["violation"] <= 0))))
    return dict(max_abs_diff=diffs, max_abs_diff_any=max(diffs.values()), feasibility_flips=flips,
                bit_identical=all(
                    np.array_equal(np.asarray(first[k]), np.asarray(r[k]))
                    for r in runs[1:] for k in first))


def backend_agreement(num_gaits: int = 400, sigma: float = 0.02, steps: int = 4,
                      precision: str = "highest", repeat: int = 1, seed: int = 0,
                      block: int = 40, q: int = 20, spec=None, objective=None,
                      problems: tuple | None = None) -> dict:
    """Evaluate ``num_gaits`` gaits natively and with MJX; return :func:`compare`'s statistics.

    Args:
      num_gaits, sigma, seed: the gaits, ``nominal + N(0, sigma^2)`` rad (:func:`sample_gaits`).
      steps: walking steps simulated (``gait.num_steps``).
      precision: the MJX precision (:mod:`edagait_jax.sim.precision`).
      repeat: evaluate MJX this many times on the same gaits (>= 2: the determinism check).
      block, q: the Q-best overlap is computed over blocks of ``block`` gaits.
      spec, objective: the robot and objective (defaults: the library's).
      problems: an existing ``(native, mjx)`` pair of BipedProblems (reuses their compiled
        evaluators; ``steps``, ``precision``, ``spec`` and ``objective`` are then theirs).

    Returns:
      A dict with the settings, :func:`compare`'s statistics, timings (``native_s``, ``mjx_s``
      of the first MJX call, compile included) and, for ``repeat >= 2``, ``repeats``
      (:func:`repeat_differences`).
    """
    from edagait_jax.biped.gait import GaitConfig
    from edagait_jax.problem import BipedProblem

    if problems is None:
        kw = dict(gait=GaitConfig(num_steps=steps))
        if spec is not None:
            kw["spec"] = spec
        if objective is not None:
            kw["objective"] = objective
        native = BipedProblem(backend="mujoco", **kw)
        mjx = BipedProblem(backend="mjx", precision=precision, **kw)
    else:
        native, mjx = problems
    x = sample_gaits(native, num_gaits, sigma, seed)
    # Nominal first (row 0), then the gaits: one batch, one compiled shape per backend.
    batch = np.concatenate([native.nominal()[None].astype(np.float32), x])

    t0 = time.perf_counter()
    m_nat = jax.device_get(native.raw_metrics(batch))
    native_s = time.perf_counter() - t0
    reference = (float(m_nat["zmp_dev"][0]), float(m_nat["torque"][0]))
    runs, mjx_s = [], []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        runs.append(jax.device_get(mjx.raw_metrics(batch)))
        mjx_s.append(time.perf_counter() - t0)
    m_mjx = runs[0]
    drop = {k: v[1:] for k, v in m_nat.items()}
    a = scored(native, drop, reference)
    b = scored(mjx, {k: v[1:] for k, v in m_mjx.items()}, reference)
    out = dict(
        sigma=sigma, steps=mjx.gait.num_steps, precision=mjx.precision,
        seed=seed, block=block, q=q, reference=list(reference),
        nominal_mjx_cost=float(scored(mjx, {k: v[:1] for k, v in m_mjx.items()},
                                      reference)["cost"][0]),
        **compare(a, b, block, q),
        native_s=native_s, mjx_s=mjx_s[0], mjx_repeat_s=mjx_s[1:],
        device=str(jax.devices()[0].device_kind),
    )
    if repeat >= 2:
        out["repeats"] = repeat_differences([{k: v[1:] for k, v in r.items()} for r in runs])
    return out


SUMMARY_KEYS = ("precision", "num_gaits", "steps", "feasibility_agreement", "spearman_fitness",
                "spearman_cost_feasible", "num_jointly_feasible", "overlap_mean",
                "overlap_worst", "same_best", "best_ref_feasible_in_other")


def markdown_table(results: list[dict]) -> str:
    """One row per result: the statistics of :data:`SUMMARY_KEYS` (and the repeat check)."""
    keys = list(SUMMARY_KEYS)
    if any("repeats" in r for r in results):
        keys += ["repeat_max_abs_diff", "repeat_flips", "repeat_bit_identical"]
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in results:
        row = dict(r)
        if "repeats" in r:
            row.update(repeat_max_abs_diff=r["repeats"]["max_abs_diff_any"],
                       repeat_flips=r["repeats"]["feasibility_flips"],
                       repeat_bit_identical=r["repeats"]["bit_identical"])
        cells = []
        for k in keys:
            v = row.get(k, "")
            cells.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
