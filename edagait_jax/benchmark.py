"""Throughput of the gait evaluation on the current machine: MJX against native MuJoCo.

Everything is measured in one process, so the ratios compare like with like:

* ``mjx``: the full evaluation (MJX rollout + trajectory + ZMP/constraints/eq. 12 metrics),
  jitted, vmapped over the population (chunked with ``lax.map`` beyond ``chunk_size``);
* ``mujoco``: the full evaluation through the native backend (``mujoco.rollout`` on every CPU
  thread, then the same JAX metrics);
* ``raw``: ``mujoco.rollout`` alone on the same model, controls and initial states: the ceiling
  the native backend is measured against.

Reported per row: physics steps/s, gait evaluations/s, seconds per EDA generation (evaluation +
ask/tell), the ask/tell time and its share, compile time (first call minus a steady call), peak
device memory where the device reports it, and simulated robot-seconds per wall-second.

Optionally (``profile=True``): where the MJX evaluation at the largest P spends its time, phase
by phase (:mod:`edagait_jax.profiling`, written to ``profile.md``); and (``real_generations``)
gaits/s of a real PBILc generation (the population as the EDA samples it, from the nominal at
sigma0 0.02 and 0.05) evaluated lockstep and segmented (:mod:`edagait_jax.sim.segmented`),
written to ``real_generation.csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.objective.bands import INFEASIBLE
from edagait_jax.problem import BipedProblem

FIELDS = (
    "backend", "solver", "population", "physics_steps_per_s", "evals_per_s", "s_per_generation",
    "eda_ms", "eda_share", "compile_s", "peak_mem_mb", "robot_s_per_wall_s", "wall_s", "device",
)


def _block(tree):
    return jax.block_until_ready(tree)


def _population(problem: BipedProblem, p: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (problem.nominal() + rng.normal(0.0, 0.03, (p, problem.num_dims))).astype(np.float32)


def _peak_mb() -> float:
    try:
        stats = jax.local_devices()[0].memory_stats() or {}
    except Exception:  # noqa: BLE001 - not every backend reports memory
        return float("nan")
    peak = stats.get("peak_bytes_in_use")
    return float("nan") if peak is None else peak / 2**20


def eda_update_ms(p: int, d: int = 18, reps: int = 5) -> float:
    """Median milliseconds of one jitted PBILc ask + tell at population ``p``."""
    from edagait_jax.eda import pbilc

    eda = pbilc(num_dims=d, population_size=p, num_selected=max(2, p // 2), learning_rate=0.01)
    state = eda.init(jax.random.key(0), jnp.zeros(d), 0.05)

    @jax.jit
    def step(key, state):
        pop, state = eda.ask(key, state)
        return eda.tell(state, pop, jnp.sum(pop**2, axis=1))

    key = jax.random.key(1)
    _block(step(key, state))
    times = []
    for i in range(reps):
        t0 = time.perf_counter()
        _block(step(jax.random.fold_in(key, i), state))
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _row(backend, solver, p, steps, wall, compile_s, eda_ms, sim_seconds, peak=float("nan")):
    gen = wall + eda_ms / 1e3
    return dict(
        backend=backend, solver=solver, population=p, physics_steps_per_s=p * steps / wall,
        evals_per_s=p / wall, s_per_generation=gen, eda_ms=eda_ms,
        eda_share=(eda_ms / 1e3) / gen, compile_s=compile_s, peak_mem_mb=peak,
        robot_s_per_wall_s=p * sim_seconds / wall, wall_s=wall,
        device=str(jax.local_devices()[0].device_kind),
    )


def bench_mjx(problem: BipedProblem, p: int, reps: int = 3) -> dict:
    problem.reset_compiled()  # measure this P itself, not padded to an earlier, larger one
    x = jnp.asarray(_population(problem, p))
    t0 = time.perf_counter()
    _block(problem.raw_metrics(x))
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        _block(problem.raw_metrics(x))
        times.append(time.perf_counter() - t0)
    wall = float(np.median(times))
    steps = problem.gait.control_steps_per_step(problem.spec.timestep) * problem.gait.num_steps
    problem.reset_compiled()
    return _row("mjx", problem.spec.solver, p, steps, wall, first - wall, eda_update_ms(p),
                steps * problem.spec.timestep, _peak_mb())


def bench_native(problem: BipedProblem, p: int, reps: int = 3) -> list[dict]:
    """Full native evaluation and raw ``mujoco.rollout`` on identical inputs."""
    from mujoco import rollout as mj_rollout

    problem.reset_compiled()
    x = _population(problem, p)
    _block(problem.raw_metrics(x))  # compiles the JAX pre/post-processing for this P
    sim = problem.simulator
    ctrl, qpos, qvel = sim.controls(x)
    roll = sim.rollout
    init = roll.initial_states(qpos, qvel)
    full, raw = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        _block(problem.raw_metrics(x))
        full.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        mj_rollout.rollout(roll.model, roll.datas, init, ctrl)
        raw.append(time.perf_counter() - t0)
    steps = ctrl.shape[1]
    sim_s = steps * problem.spec.timestep
    eda = eda_update_ms(p)
    label = f"{problem.spec.solver}"
    return [
        _row("mujoco", label, p, steps, float(np.median(full)), 0.0, eda, sim_s),
        _row("raw", label, p, steps, float(np.median(raw)), 0.0, 0.0, sim_s),
    ]


def physics_check(spec: BipedSpec, backend: str, num_steps: int = 10) -> dict:
    """Does the nominal gait still walk at these solver settings? (10 steps by default)."""
    problem = BipedProblem(spec=spec, gait=GaitConfig(num_steps=num_steps), backend=backend)
    m = jax.device_get(problem.raw_metrics(problem.nominal()[None]))
    return dict(backend=backend, solver=f"{spec.solver} {spec.iterations}/{spec.ls_iterations}",
                steps=num_steps,
                steps_walked=float(m["steps_walked"][0]), distance=float(m["distance"][0]),
                fall=float(m["fall"][0]), zmp_cop_gap_mm=1e3 * float(m["zmp_cop_gap"][0]),
                feasible=bool(m["violation"][0] == 0))


def physics_line(check: dict) -> str:
    """One line of a :func:`physics_check`, in words::

        physics check, mjx Newton 2/4: the nominal gait walks 10 of 10 steps (0.505 m),
        feasible; ZMP-CoP gap 0.12 mm, fallen 0 % of the rollout
    """
    c = check
    return (f"physics check, {c['backend']} {c['solver']}: the nominal gait walks "
            f"{c['steps_walked']:.0f} of {c['steps']} steps ({c['distance']:.3f} m), "
            f"{'feasible' if c['feasible'] else 'INFEASIBLE'}; ZMP-CoP gap "
            f"{c['zmp_cop_gap_mm']:.2f} mm, fallen {100 * c['fall']:.0f} % of the rollout")


def solver_spec(name: str) -> BipedSpec:
    """``"Newton2/4"`` -> BipedSpec(solver="Newton", iterations=2, ls_iterations=4).

    A suffix ``"-nolimits"`` also drops the joint-limit constraint rows (``joint_limits=False``).
    """
    limits = not name.endswith("-nolimits")
    name = name.removesuffix("-nolimits")
    solver = "CG" if name.upper().startswith("CG") else "Newton"
    its, ls = name[len(solver):].split("/")
    return BipedSpec(solver=solver, iterations=int(its), ls_iterations=int(ls),
                     joint_limits=limits)


def real_generations(p: int, sigmas=(0.02, 0.05), generations: int = 3, segments=(1, None),
                     log=print) -> list[dict]:
    """Gaits/s of real PBILc generations (P, Q = P/2, alpha 0.01, from the nominal) on MJX.

    For each sigma0 and each ``segments`` (1: lockstep; None: one segment per gait step), the
    median seconds per evaluation over generations 2.. (the first compiles), the feasible share
    and, when segmented, the share of gait-segments simulated.
    """
    from edagait_jax.eda import pbilc

    ref = BipedProblem(backend="mujoco").ensure_reference()
    rows = []
    for k in segments:
        prob = BipedProblem(backend="mjx", reference=ref,
                            segments=k or GaitConfig().num_steps)
        for sigma in sigmas:
            eda = pbilc(num_dims=prob.num_dims, population_size=p, num_selected=max(2, p // 2),
                        learning_rate=0.01, lower=prob.lower, upper=prob.upper)
            key = jax.random.key(0)
            state = eda.init(key, jnp.asarray(prob.nominal(), jnp.float32), sigma)
            times, feasible, simulated = [], [], []
            for _ in range(max(2, generations)):
                key, sub = jax.random.split(key)
                pop, state = eda.ask(sub, state)
                t0 = time.perf_counter()
                fit = np.asarray(prob.evaluate(pop)[0])
                times.append(time.perf_counter() - t0)
                state = eda.tell(state, pop, jnp.asarray(fit))
                feasible.append(float(np.mean(fit < INFEASIBLE)))
                counts = getattr(prob.simulator, "last_counts", None)
                if counts:
                    simulated.append(sum(counts) / (len(counts) * p))
            wall = float(np.median(times[1:]))
            row = dict(mode="lockstep" if prob.segments == 1 else f"segmented ({prob.segments})",
                       population=p, sigma0=sigma, s_per_evaluation=wall, evals_per_s=p / wall,
                       feasible_share=float(np.mean(feasible)),
                       simulated_share=float(np.mean(simulated)) if simulated else 1.0,
                       device=str(jax.local_devices()[0].device_kind))
            log(f"real generation: {row['mode']:>14} P={p} sigma0={sigma}: "
                f"{row['evals_per_s']:10.1f} gaits/s, feasible {row['feasible_share']:.0%}, "
                f"gait-segments simulated {row['simulated_share']:.0%}")
            rows.append(row)
    return rows


def run(populations, backends=("mjx", "mujoco"), solvers=("Newton2/4",), out_dir="runs/bench",
        time_budget_s: float = 1e9, native_max_population: int = 16384, reps: int = 3,
        check_physics: bool = True, million: bool = False, chunk_size: int = 32768,
        profile: bool = False, real_generation: bool = False, log=print) -> list[dict]:
    """Run the benchmark grid; write ``bench_throughput.csv`` and a log-log plot to ``out_dir``
    (the plot with the viz extra; without it, one line says so; with ``profile``, also
    ``profile.md``; with ``real_generation``, ``real_generation.csv``:
    both for MJX at the largest population)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rows, checks = [], []
    csv_path = out / "bench_throughput.csv"
    log(f"device: {jax.local_devices()[0].device_kind} ({jax.default_backend()}), "
        f"jax {jax.__version__}, CPU threads {os.cpu_count()}")
    for solver in solvers:
        spec = solver_spec(solver)
        if check_physics:
            for backend in backends:
                c = physics_check(spec, backend)
                checks.append(c)
                log(physics_line(c))
        for backend in backends:
            problem = BipedProblem(spec=spec, backend=backend, chunk_size=chunk_size)
            for p in populations:
                if time.perf_counter() - t_start > time_budget_s:
                    log(f"time budget spent: skipping {backend} {solver} P={p}")
                    continue
                if backend == "mujoco":
                    if p > native_max_population:
                        continue
                    new = bench_native(problem, p, reps)
                else:
                    new = [bench_mjx(problem, p, reps)]
                for r in new:
                    r["solver"] = solver
                    rows.append(r)
                    log(format_row(r))
                _write_csv(csv_path, rows)
    if million and "mjx" in backends:
        if time.perf_counter() - t_start > time_budget_s:
            log("time budget spent: skipping P = 1,000,000")
        else:
            problem = BipedProblem(spec=solver_spec(solvers[0]), backend="mjx",
                                   chunk_size=chunk_size)
            r = bench_mjx(problem, 1_000_000, reps=1)
            r["solver"] = solvers[0] + " chunked"
            rows.append(r)
            log(format_row(r))
            _write_csv(csv_path, rows)
    if checks:
        with open(out / "physics_checks.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(checks[0]))
            w.writeheader()
            w.writerows(checks)
    from edagait_jax._extras import missing

    png = out / "bench_throughput.png"
    no_plot = missing("figures") if rows else None  # the table is the result; the plot: viz
    if no_plot:
        log(f"no {png}: {no_plot}")
    elif rows:
        plot(rows, png)
    log(f"wrote {csv_path}" + ("" if no_plot else f" and {png}"))
    if (profile or real_generation) and "mjx" in backends:
        p = max(populations)
        if profile:
            from edagait_jax.agreement import sample_gaits
            from edagait_jax.profiling import profile_evaluation, profile_table

            problem = BipedProblem(spec=solver_spec(solvers[0]), backend="mjx",
                                   chunk_size=chunk_size, reference=(1.0, 1.0))
            prof = profile_evaluation(problem, sample_gaits(problem, p, 0.02),
                                      str(out / "trace"), calls=1)
            (out / "profile.md").write_text(profile_table(prof) + "\n")
            for r in prof["phases"][:8]:
                log(f"profile P={p}: {r['share']:6.1%}  {r['name']}")
            log(f"profile P={p}: device busy {prof['busy_s'] / prof['wall_s']:.0%} of the "
                f"wall time; wrote {out / 'profile.md'}")
        if real_generation:
            real = real_generations(p, log=log)
            with open(out / "real_generation.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(real[0]))
                w.writeheader()
                w.writerows(real)
            log(f"wrote {out / 'real_generation.csv'}")
    return rows


def _write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in FIELDS})


def format_row(r: dict) -> str:
    """One printed row of the table; the peak device memory last, and only where the device
    reports it (a GPU's MJX rows; not a CPU, nor the native backend, whose memory is the
    host's)."""
    peak = r["peak_mem_mb"]
    return (f"{r['backend']:>6} {r['solver']:>9} P={r['population']:>7}  "
            f"{r['physics_steps_per_s'] / 1e6:8.3f} M steps/s  {r['evals_per_s']:10.1f} evals/s  "
            f"{r['s_per_generation']:8.4f} s/gen  eda {r['eda_ms']:7.2f} ms "
            f"({100 * r['eda_share']:.2f} %)  compile {r['compile_s']:6.1f} s  "
            f"{r['robot_s_per_wall_s']:10.0f} robot-s/s"
            + (f"  peak {peak:8.0f} MB" if np.isfinite(peak) else ""))


def plot(rows, path):
    """The log-log figure of the rows (needs the viz extra: ExtraMissing without it)."""
    from edagait_jax._extras import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    series = sorted({(r["backend"], r["solver"]) for r in rows})
    for backend, solver in series:
        rs = sorted((r for r in rows if (r["backend"], r["solver"]) == (backend, solver)),
                    key=lambda r: r["population"])
        ps = [r["population"] for r in rs]
        label = f"{backend} ({solver})"
        axes[0].loglog(ps, [r["physics_steps_per_s"] for r in rs], "o-", label=label)
        axes[1].loglog(ps, [r["s_per_generation"] for r in rs], "o-", label=label)
    axes[0].set(xlabel="population P", ylabel="physics steps / s", title="Throughput")
    axes[1].set(xlabel="population P", ylabel="seconds per generation",
                title="Time per EDA generation")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"edagait_jax on {rows[0]['device']}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclasses.dataclass(frozen=True)
class Preset:
    populations: tuple[int, ...]
    solvers: tuple[str, ...]


PRESETS = {
    "quick": Preset((64, 256, 1024), ("Newton2/4",)),
    "cpu": Preset((64, 256, 1024, 4096), ("Newton2/4",)),
    # Largest first where it matters: the 32,768 target is measured before the budget runs out.
    "gpu": Preset((32768, 1024, 8192, 65536, 256), ("Newton2/4", "CG2/4")),
}
