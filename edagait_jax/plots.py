"""Figures of a run: the paper's Figs. 4-6, a stick-figure strip and the convergence curve.

* fig4_q1_distribution.png: the Gaussian N(mu_1, sigma_1^2) of q1 (decision dimension 0,
  ``toe_off.swing.hip``) at about ten generations, as the paper's Fig. 4.
* fig5_torque.png: the mean summed |joint torque| of each generation's best gait and of the
  best-so-far gait (Fig. 5), above the eq. 12 cost by which the best-so-far gait is chosen.
* fig6_zmp.png: the ZMP x of the learned gait over one two-step cycle, with the stable region,
  the desired ZMP (its middle line) and the measured centre of pressure (Fig. 6).
* sticks.png: sagittal stick figures of the learned gait at ten instants of one cycle.
* convergence.png: best so far, generation best and mean cost per generation (log scale).

Everything is drawn with matplotlib's Agg backend from numpy data (matplotlib is imported by the
functions that draw, so the data helpers work without it: the ``viz`` extra; a figure without it
raises :class:`~edagait_jax._extras.ExtraMissing`, one line); the gait is re-simulated with
the native MuJoCo backend at every control step (not only the sample poses) for Figs. 6 and the
strip. The ZMP helpers recompute eqs. 9-11 the way :func:`edagait_jax.problem.make_metrics_fn`
does.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from edagait_jax._extras import pyplot
from edagait_jax.biped.gait import DECISION_NAMES
from edagait_jax.columns import distribution_value
from edagait_jax.objective.bands import FEASIBLE_CAP, INFEASIBLE
from edagait_jax.stats import DPI, save_figure

FIGURE_FILES = {
    "fig4": "fig4_q1_distribution.png",
    "fig5": "fig5_torque.png",
    "fig6": "fig6_zmp.png",
    "sticks": "sticks.png",
    "convergence": "convergence.png",
}
_DENSE: dict = {}


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, DPI)


# ----------------------------------------------------------------------------------------------
# Dense re-simulation and the ZMP of one gait.


def simulate_dense(cfg, decision: np.ndarray):
    """Native MuJoCo rollout of one gait recorded at every control step (a Trajectory, no P)."""
    import jax

    from edagait_jax.problem import BipedProblem

    key = (cfg.spec, cfg.gait, cfg.objective)
    if key not in _DENSE:
        if len(_DENSE) >= 4:
            _DENSE.pop(next(iter(_DENSE)))
        _DENSE[key] = BipedProblem(spec=cfg.spec, gait=cfg.gait.replace(samples_per_step=0),
                                   objective=cfg.objective, backend="mujoco",
                                   reference=(1.0, 1.0))
    prob = _DENSE[key]
    traj = prob.native_trajectories(np.asarray(decision, np.float32)[None])
    return jax.tree.map(lambda a: np.asarray(a)[0], traj)


def zmp_series(cfg, traj) -> dict[str, np.ndarray]:
    """ZMP x (eq. 9), stable region (eq. 11), desired ZMP and CoP at every sample of ``traj``:
    :func:`edagait_jax.objective.zmp.zmp_series`, the series the metrics are computed from."""
    import jax
    import jax.numpy as jnp

    from edagait_jax.objective import zmp as Z

    masses, inertias = (jnp.asarray(a, jnp.float32) for a in Z.link_mass_inertia(cfg.spec))
    times = np.asarray(traj.time, np.float64)
    sched = Z.support_schedule(cfg.gait, times)
    t = jax.tree.map(jnp.asarray, traj)  # a None push_force stays None
    z = {k: np.asarray(v) for k, v in Z.zmp_series(
        masses, inertias, cfg.spec.contact_radius, t, jnp.asarray(sched.single),
        jnp.asarray(sched.stance_right)).items()}
    return dict(time=times, zmp=z["zmp"], lo=z["lo"], hi=z["hi"], desired=z["desired"],
                cop=z["cop"], fz=z["fz"], single=sched.single, step=sched.step_index)


def cycle_window(cfg, times: np.ndarray) -> tuple[np.ndarray, float]:
    """Indices of the last full two-step cycle of a rollout, and its start time."""
    T = cfg.gait.step_time
    n_steps = cfg.gait.num_steps
    first_step = max(0, n_steps - 2)
    t0 = first_step * T
    t1 = t0 + 2 * T
    idx = np.flatnonzero((times >= t0 - 1e-9) & (times < t1 - 1e-9))
    return idx, t0


def joint_positions(spec, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """Sagittal (x, z) of the hip, torso top, knees, ankles, heels and toes for ``qpos [..., 9]``
    (:func:`edagait_jax.biped.kinematics.make_skeleton`, the package's planar kinematics)."""
    import jax
    import jax.numpy as jnp

    from edagait_jax.biped.kinematics import make_skeleton

    q = np.asarray(qpos, np.float32)
    flat = q.reshape(-1, q.shape[-1])
    pts = jax.vmap(make_skeleton(spec))(jnp.asarray(flat))
    return {k: np.asarray(v, np.float64).reshape(q.shape[:-1] + (2,)) for k, v in pts.items()}


# ----------------------------------------------------------------------------------------------
# The figures.


def fig_q1_distribution(dist_rows: list[dict[str, float]], path: Path, dim: int = 0,
                        count: int = 10) -> Path:
    """Fig. 4: Gaussian pdf of decision dimension ``dim`` at ~``count`` generations."""
    gens = np.asarray([r["generation"] for r in dist_rows])
    mean = np.asarray([distribution_value(r, "mean", dim) for r in dist_rows])
    std = np.asarray([distribution_value(r, "std", dim) for r in dist_rows])
    order = np.argsort(gens)
    gens, mean, std = gens[order], mean[order], std[order]
    picks = np.unique(np.round(np.linspace(0, len(gens) - 1, min(count, len(gens)))).astype(int))
    lo = np.min(mean[picks] - 4 * std[picks])
    hi = np.max(mean[picks] + 4 * std[picks])
    x = np.linspace(lo, hi, 600)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    cmap = plt.get_cmap("viridis")
    for j, i in enumerate(picks):
        s = max(std[i], 1e-12)
        pdf = np.exp(-0.5 * ((x - mean[i]) / s) ** 2) / (s * np.sqrt(2 * np.pi))
        ax.plot(x, pdf, color=cmap(j / max(len(picks) - 1, 1)), lw=1.6,
                label=f"gen {int(gens[i])}: mu={mean[i]:.3f}, sigma={std[i]:.3f}")
    ax.set_xlabel(f"q1 = {DECISION_NAMES[dim]} (rad)")
    ax.set_ylabel("probability density Pro(q1) (1/rad)")
    ax.set_title("Fig. 4: probability model of q1 over the generations (PBILc)")
    ax.legend(fontsize=7, loc="upper left", frameon=False)
    ax.grid(alpha=0.3)
    return _save(fig, path)


FIG5_NOTE = ("The best-so-far gait is the one of lowest eq. 12 cost (ZMP deviation and torque\n"
             "together), so its torque can rise while its cost falls. Generations without a "
             "feasible gait yet have no cost.")


def fig_torque(history: dict[str, np.ndarray], path: Path,
               nominal_torque: float | None = None) -> Path:
    """Fig. 5: torque (mean over samples of sum_j |tau_j|) during learning, with the cost.

    Top: the torque of each generation's best gait and of the best-so-far gait; bottom: the
    eq. 12 cost of the best-so-far gait, by which that gait is chosen (so a reader sees why its
    torque can rise while the cost falls; :data:`FIG5_NOTE` is printed under the figure).
    """
    g = np.asarray(history["generation"])
    tq = np.asarray(history["aux_torque"], np.float64)
    has_cost = "best_cost" in history
    plt = pyplot()
    fig, axes = plt.subplots(2 if has_cost else 1, 1, sharex=True, squeeze=False,
                             figsize=(7.5, 6.0 if has_cost else 4.0),
                             gridspec_kw={"height_ratios": [3, 2]} if has_cost else None)
    ax = axes[0, 0]
    ax.plot(g, tq, lw=1.0, alpha=0.6, label="best gait of the generation")
    if len(tq) >= 5:
        w = max(3, len(tq) // 20)
        smooth = np.convolve(tq, np.ones(w) / w, mode="valid")
        ax.plot(g[w - 1:], smooth, lw=1.6, color="C0", label=f"running mean ({w} generations)")
    if has_cost:
        cost = np.asarray(history["best_cost"], np.float64)
        best_tq, best_cost = np.empty_like(tq), np.empty_like(cost)
        best_c, cur = np.inf, np.nan
        for i, (c, v) in enumerate(zip(cost, tq, strict=True)):
            if c < best_c:
                best_c, cur = c, v
            best_tq[i], best_cost[i] = cur, best_c
        ax.plot(g, best_tq, lw=2.2, color="C3", drawstyle="steps-post",
                label="best-so-far gait (chosen by eq. 12 cost)")
    if nominal_torque is not None:
        ax.axhline(nominal_torque, color="k", ls="--", lw=1, label="nominal (IK) gait")
    ax.set_ylabel("mean sum_j |tau_j| (N*m)")
    ax.set_title("Fig. 5: joint torque of the best gait during learning")
    ax.legend(fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    if has_cost:
        ax_c = axes[1, 0]
        feasible = best_cost < FEASIBLE_CAP  # eq. 12 costs; deferred and infeasible ones left out
        ax_c.plot(g, np.where(feasible, best_cost, np.nan), lw=2.2, color="C3",
                  drawstyle="steps-post", label="best-so-far gait: cost, eq. 12")
        ax_c.axhline(1.0, color="k", ls="--", lw=1, label="nominal gait (cost 1)")
        ax_c.set_ylabel("cost, eq. 12 (normalized)")
        ax_c.legend(fontsize=8, frameon=False)
        ax_c.grid(alpha=0.3, which="both")
        fig.text(0.5, -0.01, FIG5_NOTE, ha="center", va="top", fontsize=8)
    axes[-1, 0].set_xlabel("generation")
    return _save(fig, path)


def fig_zmp(cfg, decision: np.ndarray, path: Path, traj=None) -> Path:
    """Fig. 6: ZMP x of a gait over its last full two-step cycle, stable region, CoP."""
    plt = pyplot()  # before the simulation: without matplotlib, say so at once
    traj = simulate_dense(cfg, decision) if traj is None else traj
    z = zmp_series(cfg, traj)
    idx, t0 = cycle_window(cfg, z["time"])
    t = z["time"][idx] - t0
    weight = float(np.sum(cfg.spec.link_masses)) * 9.81
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    ax.fill_between(t, z["lo"][idx], z["hi"][idx], step="post", color="C2", alpha=0.2,
                    label="stable region (support polygon)")
    ax.plot(t, z["desired"][idx], color="C2", ls="--", lw=1.4, label="desired ZMP (middle line)")
    zmp = np.clip(z["zmp"][idx], z["lo"][idx].min() - 0.1, z["hi"][idx].max() + 0.1)
    ax.plot(t, zmp, color="C0", lw=2.6, label="ZMP x (eq. 9)")
    cop = np.where(z["fz"][idx] > 0.2 * weight, z["cop"][idx], np.nan)
    ax.plot(t, cop, color="C1", lw=1.2, ls=":", label="centre of pressure (contact forces)")
    T = cfg.gait.step_time
    for k in range(2):
        ax.axvspan(k * T + cfg.gait.t_a + cfg.gait.t_b, (k + 1) * T, color="0.85", alpha=0.5,
                   lw=0, label="double support" if k == 0 else None)
    ax.set_xlabel(f"time in the cycle (s), from t = {t0:.2f} s of the rollout")
    ax.set_ylabel("x (m)")
    ax.set_xlim(0, 2 * T)
    ax.set_title("Fig. 6: ZMP trajectory of the learned gait in one cycle (two steps)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.grid(alpha=0.3)
    return _save(fig, path)


STICKS_PER_ROW = 8  # at most this many stick figures side by side


def stick_picks(cfg, times: np.ndarray, count: int) -> tuple[np.ndarray, float]:
    """Indices of ``count`` instants evenly spread over the last full cycle of a rollout, and
    the cycle's start time: ``t0 + k * 2T / count`` for k < count, so the end pose (the first
    pose of the next cycle, equal to the first one of a periodic gait) is not repeated. At most
    one instant per sample."""
    idx, t0 = cycle_window(cfg, times)
    count = max(1, min(int(count), len(idx)))
    return idx[(np.arange(count) * len(idx)) // count], t0


def stick_figure(cfg, traj, count: int = 10,
                 title: str = "Learned gait: one cycle (two steps), sagittal view"):
    """The stick figures of ``traj`` (a dense Trajectory without P) at ``count`` instants of its
    last full cycle (:func:`stick_picks`): rows of at most :data:`STICKS_PER_ROW` panels, every
    panel over the same x range, so the walk's progress shows. Returns the matplotlib figure."""
    times = np.asarray(traj.time)
    picks, t0 = stick_picks(cfg, times, count)
    count = len(picks)
    pts = joint_positions(cfg.spec, np.asarray(traj.qpos)[picks])
    xs = np.concatenate([v[..., 0].ravel() for v in pts.values()])
    x_lo, x_hi = float(np.min(xs)) - 0.02, float(np.max(xs)) + 0.02
    height = cfg.spec.torso_length + cfg.spec.leg_length + 0.03
    rows = -(-count // STICKS_PER_ROW)
    cols = -(-count // rows)
    panel_h = 2.0  # inches
    panel_w = float(np.clip(panel_h * (x_hi - x_lo) / (height + 0.01), 0.8, 4.0))
    plt = pyplot()
    fig, axes = plt.subplots(rows, cols, sharex=True, sharey=True, squeeze=False,
                             figsize=(panel_w * cols + 0.6, panel_h * rows + 0.7))
    hip0 = pts["hip"][0, 0]
    for j, ax in enumerate(axes.ravel()):
        if j >= count:  # an empty place in the last row: the panel above shows the x axis
            ax.set_visible(False)
            axes.ravel()[j - cols].tick_params(labelbottom=True)
            axes.ravel()[j - cols].set_xlabel("x (m)", fontsize=7)
            continue
        p = {k: v[j] for k, v in pts.items()}
        ax.axhline(0.0, color="0.4", lw=1)
        ax.axvline(hip0, color="0.6", lw=0.8, ls=":")
        for side, color in (("l", "C0"), ("r", "C3")):
            chain = np.stack([p["hip"], p[f"knee_{side}"], p[f"ankle_{side}"]])
            ax.plot(chain[:, 0], chain[:, 1], "-o", color=color, lw=2.2, ms=3)
            foot = np.stack([p[f"ankle_{side}"], p[f"heel_{side}"], p[f"toe_{side}"],
                             p[f"ankle_{side}"]])
            ax.plot(foot[:, 0], foot[:, 1], "-", color=color, lw=1.8)
        torso = np.stack([p["hip"], p["head"]])
        ax.plot(torso[:, 0], torso[:, 1], "-", color="k", lw=4)
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(-0.01, height)
        ax.set_aspect("equal")
        ax.set_title(f"t={times[picks[j]] - t0:.2f} s", fontsize=8)
        ax.tick_params(labelsize=6)
    for ax in axes[-1][: count - (rows - 1) * cols]:
        ax.set_xlabel("x (m)", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("z (m)", fontsize=7)
    fig.suptitle(f"{title}\nblue = left leg, red = right leg, dotted line = the hip at the "
                 f"first instant", fontsize=10)
    return fig


def fig_sticks(cfg, decision: np.ndarray, path: Path, traj=None, count: int = 10,
               title: str = "Learned gait: one cycle (two steps), sagittal view") -> Path:
    """Stick figures at ``count`` instants of the last full cycle (:func:`stick_figure`)."""
    pyplot()  # before the simulation: without matplotlib, say so at once
    traj = simulate_dense(cfg, decision) if traj is None else traj
    return _save(stick_figure(cfg, traj, count, title), path)


def fig_convergence(history: dict[str, np.ndarray], path: Path) -> Path:
    g = np.asarray(history["generation"])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    ax.plot(g, history["mean_cost"], color="0.6", lw=1, label="mean cost of the generation")
    ax.plot(g, history["best_cost"], color="C0", lw=1, alpha=0.8, label="best of the generation")
    ax.plot(g, history["best_so_far"], color="C3", lw=2, label="best so far")
    ax.axhline(1.0, color="k", ls="--", lw=1, label="nominal gait (cost 1 by normalization)")
    ax.set_yscale("log")
    ax.set_xlabel("generation")
    ax.set_ylabel(f"cost, eq. 12 (normalized; >= {INFEASIBLE:g}: infeasible)")
    ax.set_title("Convergence of PBILc")
    ax.legend(fontsize=8, frameon=False)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def run_figures(run_dir: Path, cfg, prob, history: dict[str, Any],
                dist_rows: list[dict[str, float]], best: np.ndarray,
                nominal: np.ndarray) -> list[Path]:
    """All figures of a run into ``RUN_DIR/figures``; returns their paths."""
    out = Path(run_dir) / "figures"
    paths = []
    if dist_rows:
        paths.append(fig_q1_distribution(dist_rows, out / FIGURE_FILES["fig4"]))
    nominal_torque = None
    if prob.reference is not None:
        nominal_torque = float(prob.reference[1])
    if history and "aux_torque" in history:
        paths.append(fig_torque(history, out / FIGURE_FILES["fig5"], nominal_torque))
    traj = simulate_dense(cfg, best)
    paths.append(fig_zmp(cfg, best, out / FIGURE_FILES["fig6"], traj=traj))
    paths.append(fig_sticks(cfg, best, out / FIGURE_FILES["sticks"], traj=traj))
    if history:
        paths.append(fig_convergence(history, out / FIGURE_FILES["convergence"]))
    return paths


def fig_robustness(report, path: Path) -> Path:
    """``edagait robustness --out``: per gait file, the share of the robots it walks with its
    95 % Wilson interval, and the histogram of the steps walked before a fall (a
    :class:`~edagait_jax.runs.robustness.RobustnessReport`)."""
    plt = pyplot()
    rows = report.gaits
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    names = [Path(r["gait"]).parent.name or Path(r["gait"]).name for r in rows]
    rate = [r["success_rate"] for r in rows]
    err = np.array([[r["success_rate"] - r["ci95"][0], r["ci95"][1] - r["success_rate"]]
                    for r in rows]).T
    ax[0].bar(range(len(rows)), rate, yerr=err, capsize=4, color="C0")
    ax[0].set_xticks(range(len(rows)), names, rotation=15, fontsize=8)
    ax[0].set(ylim=(0, 1), ylabel=f"share walking {report.steps} steps",
              title=f"{report.num} perturbed robots, 95 % Wilson intervals")
    bins = np.arange(0, report.steps + 2) - 0.5
    for i, name in enumerate(names):
        ax[1].hist(report.steps_walked[i], bins=bins, histtype="step", label=name, lw=1.3)
    ax[1].set(xlabel="steps walked before a fall", ylabel="robots", yscale="log",
              title="steps walked")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
