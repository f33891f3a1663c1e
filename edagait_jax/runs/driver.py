"""One run, start to finish: optimize (or resume) into a run directory and write every output."""

from __future__ import annotations

import dataclasses
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from edagait_jax.config import RunConfig
from edagait_jax.objective.bands import Band, classify
from edagait_jax.progress import optional_phase
from edagait_jax.runs.build import (
    check_robust,
    evaluate_gaits,
    host_objective,
    make_problem,
    strategy_from_config,
)
from edagait_jax.runs.files import (
    CHECKPOINTS_DIR,
    CONFIG_FILE,
    DISTRIBUTION_FILE,
    FIGURES_DIR,
    GAIT_DEG_FILE,
    GAIT_FILE,
    METRICS_COLUMNS,
    METRICS_FILE,
    MODEL_FILE,
    CsvAppender,
    distribution_columns,
    distribution_row,
    latest_checkpoint,
    logging_strategy,
    read_csv,
    record_to_row,
    truncate_csv,
    write_config,
    write_csv,
)
from edagait_jax.runs.gaitfile import (
    certificate_line,
    check_line,
    degrees_document,
    gait_document,
    write_gait,
)
from edagait_jax.runs.handover import hand_over

# ----------------------------------------------------------------------------------------------
# One run, start to finish.


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a run; its ``config.json`` says so (``status: "interrupted"``, the
    generations done), its ``best_gait.json`` holds the best gait so far (``status:
    "interrupted"``, with a note) and ``edagait resume RUN_DIR`` continues it.

    Attributes:
      run_dir: the run directory.
      generations_done: generations of the newest checkpoint, where resume starts (0: none).
      generations: the planned total.
      stage: what was under way: ``"setup"``, ``"generations"`` or an after-the-loop step
        (``"the long replay of the best gait"``, ``"the figures"``, ``"the video"``).
      gait_file: the best gait so far written at the interruption, or None (none was written:
        no generation done, or the run's complete ``best_gait.json`` already stood).
    """

    def __init__(self, run_dir: Path, generations_done: int, generations: int, stage: str,
                 gait_file: Path | None = None):
        self.run_dir, self.stage = Path(run_dir), stage
        self.generations_done, self.generations = generations_done, generations
        self.gait_file = gait_file
        super().__init__(self.line())

    def line(self, prog: str = "edagait") -> str:
        """The one line the command line prints."""
        resume = f"{prog} resume {shlex.quote(str(self.run_dir))}"
        done, total = self.generations_done, self.generations
        gait = f"; the best gait so far is in {self.gait_file}" if self.gait_file else ""
        if self.stage not in ("setup", "generations"):
            return (f"interrupted after generation {done} of {total}, during {self.stage}"
                    f"{gait}; finish with: {resume}")
        if done == 0:
            again = " with --overwrite" if (self.run_dir / CONFIG_FILE).is_file() else ""
            return (f"interrupted before the first generation was done; nothing to resume in "
                    f"{self.run_dir} (start the run again{again})")
        return f"interrupted at generation {done} of {total}{gait}; continue with: {resume}"


def _say(progress: bool, text: str) -> None:
    """One line on stderr (the progress stream) for a step after the loop, if progress is on."""
    if progress:
        print(f"edagait: {text}", file=sys.stderr, flush=True)


def _phase(progress: bool, desc: str, unit: str = "items"):
    """The report of a step after the loop: a :class:`~edagait_jax.progress.Phase` on stderr
    (a line at least every 5 s while it runs, counted in ``unit`` where the step reports a
    count; a bar on a terminal), or nothing with progress off."""
    return optional_phase(sys.stderr if progress else None, desc, unit)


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
        band = classify(b["cost"])
        if band != Band.FEASIBLE or not walks:
            why = (f"violation {b['violation']:.3g}" if band == Band.INFEASIBLE else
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
                      f"long replay{'s' * (self.num_replays != 1)} run to confirm the best so far")
        robust = ""
        if self.robust_models > 0:  # the costs above are the exact model's; say what was ranked
            robust = (f" (ranked over {self.robust_models} perturbed robots: best robust fitness "
                      f"{self.robust_best:.4f}"
                      + (f", NO GAIT feasible on all {self.robust_models}; the figures here are "
                         f"the exact model's" if classify(self.robust_best) == Band.INFEASIBLE
                         else "") + ")")
        files = ", ".join(self.files())
        check = (f" Robustness: the gait {check_line(self.robustness)}." if self.robustness
                 else "")
        if self.certificate is not None:
            check = f" The gait is {certificate_line(self.certificate)}." + check
        return (
            f"Done: {self.generations} generation{'s' * (self.generations != 1)} "
            f"({self.evaluations} evaluations, "
            f"{self.backend} backend) in {self.wall_time:.1f} s this call "
            f"({self.total_time:.1f} s in all). {verdict}{robust}; ZMP deviation "
            f"{b['zmp_dev']:.3g} m^2 "
            f"(nominal {n['zmp_dev']:.3g}), mean summed |torque| {b['torque']:.3f} N*m "
            f"(nominal {n['torque']:.3f}); steps walked {b['steps_walked']:.0f} of "
            f"{self.steps_total} (nominal {n['steps_walked']:.0f}), distance "
            f"{b['distance']:.3f} m (nominal {n['distance']:.3f} m){replay}.{check} Files in "
            f"{self.run_dir}: {files}."
        )

    steps_total: int = 0
    replay_steps: int = 0
    num_replays: int = 0
    # A robust run (robust.models = K > 0): K and the best robust fitness found.
    robust_models: int = 0
    robust_best: float = float("nan")
    # The robustness check of the gait handed over (edagait_jax.robust.check), or None.
    robustness: dict | None = None
    # Its certificate (confirm.min_robustness; confirm.CertifiedReplay.certify), or None.
    certificate: dict | None = None

    def files(self) -> list[str]:
        """The run's files and folders that exist on disk (folders with a trailing slash)."""
        names = [CONFIG_FILE, METRICS_FILE, DISTRIBUTION_FILE, MODEL_FILE, GAIT_FILE,
                 GAIT_DEG_FILE]
        found = [n for n in names if (self.run_dir / n).is_file()]
        found += [f"{d}/" for d in (CHECKPOINTS_DIR, FIGURES_DIR) if (self.run_dir / d).is_dir()]
        return found


def run_optimization(cfg: RunConfig, run_dir: Path, *, prob=None, resume: bool = False,
                     progress: bool = True, degrees: bool = False, figures: bool = True,
                     video: bool = True, command: list[str] | None = None) -> RunSummary:
    """Runs (or resumes) the EDA of ``cfg`` into ``run_dir`` and writes every output.

    ``run_dir`` must already have been validated/prepared (:func:`prepare_out_dir`), or hold a
    run when ``resume``. ``prob`` may be passed when already built (with its reference).
    With ``figures`` and ``video``, the figures include ``figures/gait.mp4`` where this machine
    can render it (:func:`edagait_jax.runs.video.run_video`); where not, one line on stderr says
    why and the run goes on. Without the viz extra (matplotlib) a run writes no figures and no
    video, as with ``figures=False``, and says so once on stderr, at the start.
    """
    from edagait_jax._extras import missing
    from edagait_jax.checkpoint import CheckpointError, checkpoint_steps

    if figures and (why := missing("figures")):  # everything else is written as usual
        print(f"edagait: {why}; this run writes no figures and no video", file=sys.stderr,
              flush=True)
        figures = False
    run_dir = Path(run_dir)
    start = latest_checkpoint(run_dir) if resume else None
    if resume and start is None and checkpoint_steps(run_dir):
        # Every checkpoint is corrupt: fail before the config and CSVs are touched.
        raise CheckpointError(f"no checkpoint under {run_dir / CHECKPOINTS_DIR} can be restored")
    where = {"stage": "setup", "done": start or 0, "prob": prob, "best": None}
    try:
        return _run(cfg, run_dir, where, prob=prob, resume=resume, progress=progress,
                    degrees=degrees, figures=figures, video=video, command=command)
    except KeyboardInterrupt as e:
        from edagait_jax.checkpoint import sigint_deferred
        from edagait_jax.optimize import Interrupted

        if isinstance(e, Interrupted):
            where["done"] = e.checkpoint or 0
            if e.result.records:  # the best of the complete generations
                state = e.result.state
                where["best"] = (np.asarray(state.best_solution, np.float64),
                                 float(np.asarray(state.best_fitness)))
        gait_file = None
        with sigint_deferred():  # a second Ctrl-C waits for the record
            if (run_dir / CONFIG_FILE).is_file():
                _record_interrupt(run_dir, where["done"], cfg.eda.generations, where["stage"])
                if where["best"] is not None and where["prob"] is not None:
                    try:
                        gait_file = _write_interrupted_gait(
                            cfg, run_dir, where["prob"], *where["best"], done=where["done"],
                            stage=where["stage"], degrees=degrees)
                    except Exception as err:  # noqa: BLE001 - the interruption is reported anyway
                        print(f"edagait: {GAIT_FILE} of the best gait so far not written: "
                              f"{' '.join(str(err).split())}", file=sys.stderr, flush=True)
        raise RunInterrupted(run_dir, where["done"], cfg.eda.generations, where["stage"],
                             gait_file) from None


def _record_interrupt(run_dir: Path, done: int, total: int, stage: str) -> None:
    """``config.json`` with ``status: "interrupted"``, the generations done and what was under
    way (the rest of the file as it was)."""
    from edagait_jax.runs.files import update_config

    update_config(run_dir, status="interrupted", generations_done=done,
                  generations_planned=total, interrupted_during=stage,
                  interrupted_at=time.strftime("%Y-%m-%dT%H:%M:%S"))


def _write_interrupted_gait(cfg: RunConfig, run_dir: Path, prob, best: np.ndarray,
                            best_fitness: float, *, done: int, stage: str,
                            degrees: bool) -> Path:
    """``best_gait.json`` of a run stopped before its end: the best gait of the ``done``
    complete generations, ``status: "interrupted"`` and a note saying what its metrics are and
    how to finish; returns its path.

    Only what is quick runs here, inside the interrupt: one evaluation of the best and the
    nominal gait (``gait.num_steps`` steps, at the batch size the run compiled), not the long
    replay nor the robustness check of a finished run (``edagait resume`` does those and
    rewrites the file). With the long-replay confirmation on, a best fitness in the feasible
    band (:func:`edagait_jax.objective.bands.classify`) is a gait that walked the long replay
    when it became the best (:mod:`edagait_jax.confirm`).
    """
    nominal = prob.nominal()
    best_m, nom_m = evaluate_gaits(prob, np.stack([best, nominal]))
    o = cfg.confirm
    band = classify(best_fitness)
    if band == Band.INFEASIBLE:
        found = "; NO GAIT FOUND yet that meets every constraint"
    elif o.replay_steps > 0 and band == Band.DEFERRED:
        found = f"; NO GAIT FOUND yet that walks the {o.replay_steps}-step long replay"
    elif o.replay_steps > 0:
        found = (f"; it walked the {o.replay_steps}-step long replay in native MuJoCo when it "
                 f"became the best")
    else:
        found = ""
    when = (f"generation {done} of {cfg.eda.generations}" if stage in ("setup", "generations")
            else f"the last generation, during {stage}")
    fitness = f"{best_fitness:.6g}" if np.isfinite(best_fitness) else "none finite"
    note = (f"the run was interrupted at {when}: this is the best gait of its {done} "
            f"complete generation{'s' * (done != 1)} (best fitness {fitness}, as the run ranks "
            f"gaits{found}). "
            f"metrics and nominal_metrics are one {cfg.gait.num_steps}-step evaluation, "
            f"without the long replay and the robustness check of a finished run. Finish "
            f"the run with `edagait resume {shlex.quote(str(run_dir))}`, which rewrites this "
            f"file.")
    doc = gait_document(cfg, best, metrics=best_m, nominal_metrics=nom_m,
                        reference=prob.reference, source=str(run_dir), degrees=degrees,
                        status="interrupted", note=note)
    write_gait(run_dir / GAIT_FILE, doc)
    if degrees:
        write_gait(run_dir / GAIT_DEG_FILE, degrees_document(doc))
    return run_dir / GAIT_FILE


def _run(cfg: RunConfig, run_dir: Path, where: dict, *, prob, resume: bool, progress: bool,
         degrees: bool, figures: bool, video: bool, command: list[str] | None) -> RunSummary:
    """:func:`run_optimization`'s work; ``where`` follows the stage and the generations done."""
    import jax

    from edagait_jax.optimize import optimize

    start = where["done"] if resume else None
    check_robust(cfg)
    if prob is None:
        prob = make_problem(cfg)
    where["prob"] = prob
    strategy = strategy_from_config(cfg, prob)
    nominal = prob.nominal()
    prob.ensure_reference(cfg.eda.population)
    (run_dir / MODEL_FILE).write_text(prob.mjcf)
    write_config(run_dir, cfg, prob, command=command, status="running")

    metrics_path = run_dir / METRICS_FILE
    dist_path = run_dir / DISTRIBUTION_FILE
    start = start or 0
    dist_columns = distribution_columns(prob.decision_names)
    if resume:
        # Rewritten with today's columns, so the rows appended below line up with the header
        # (a run written before num_feasible/num_infeasible gets nan there; one whose
        # distribution.csv named the dimensions by index gets their names).
        old = truncate_csv(metrics_path, lambda r: r["generation"] <= start, METRICS_COLUMNS)
        by_index = {f"{stat}_{i}": f"{stat}_{n}" for stat in ("mean", "std")
                    for i, n in enumerate(prob.decision_names)}
        truncate_csv(dist_path, lambda r: r["generation"] < start, dist_columns, by_index)
        offset = old[-1]["elapsed_s"] if old and old[-1]["generation"] == start else 0.0
    else:
        for p in (metrics_path, dist_path):
            p.unlink(missing_ok=True)
        offset = 0.0
    metrics_out = CsvAppender(metrics_path, METRICS_COLUMNS)
    dist_out = CsvAppender(dist_path, dist_columns)
    strategy = logging_strategy(strategy, dist_out, prob.decision_names)

    def callback(record):
        metrics_out.append(record_to_row(record, offset))

    objective = host_objective(prob, cfg)
    where["stage"] = "generations"
    try:
        result = optimize(
            objective, strategy, jax.random.key(cfg.eda.seed),
            np.asarray(nominal, np.float32), cfg.eda.sigma0, cfg.eda.generations,
            run_dir=run_dir, checkpoint_every=cfg.eda.checkpoint_every, progress=progress,
            jit_objective=False, callback=callback, resume=resume,
        )
        dist_out.append(distribution_row(result.state, prob.decision_names))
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
    where["done"] = len(final_rows)

    best = np.asarray(result.state.best_solution, np.float64)
    # Until best_gait.json is written below, an interruption writes this gait as the best so far.
    where["best"] = (best, float(np.asarray(result.state.best_fitness)))
    done = hand_over(cfg, prob, objective, best[None], nominal,
                     say=lambda text: _say(progress, text),
                     phase=lambda desc, unit="items": _phase(progress, desc, unit),
                     on_stage=lambda stage: where.__setitem__("stage", stage),
                     writing=GAIT_FILE)
    (best_m,), nom_m = done.metrics, done.nominal
    (certificate,), (check,) = done.certificates, done.checks
    doc = gait_document(cfg, best, metrics=best_m, nominal_metrics=nom_m,
                        reference=prob.reference, source=str(run_dir), degrees=degrees,
                        robustness=check, certificate=certificate)
    write_gait(run_dir / GAIT_FILE, doc)
    if degrees:
        write_gait(run_dir / GAIT_DEG_FILE, degrees_document(doc))
    where["best"] = None  # the complete best_gait.json stands
    figs: list[Path] = []
    if figures:
        from edagait_jax import plots

        where["stage"] = "the figures"
        _say(progress, f"drawing the figures into {run_dir / FIGURES_DIR}")
        with _phase(progress, "figures"):
            figs = plots.run_figures(run_dir, cfg, prob, result.history, read_csv(dist_path),
                                     best, nominal)
        if video:
            from edagait_jax.runs.video import RUN_VIDEO_FILE, run_video

            where["stage"] = "the video"
            _say(progress, f"rendering the video of the gait ({FIGURES_DIR}/{RUN_VIDEO_FILE}) "
                           f"with MuJoCo")
            with _phase(progress, "video"):
                clip, why = run_video(run_dir, cfg, best)
            if clip is not None:
                figs.append(clip)
            else:
                print(f"edagait: {why}", file=sys.stderr, flush=True)
    total = final_rows[-1]["elapsed_s"] if final_rows else result.wall_time
    where["stage"] = "the final config.json"
    write_config(run_dir, cfg, prob, command=command, status="done",
                 extra={"generations_done": len(final_rows), "wall_time_s": total,
                        "summary": _summary_doc(best_m, nom_m, check, certificate)})
    return RunSummary(run_dir=run_dir, generations=len(final_rows),
                      evaluations=len(final_rows) * cfg.eda.population, best=best_m,
                      nominal=nom_m, wall_time=result.wall_time, total_time=total,
                      backend=prob.backend, figures=figs, steps_total=cfg.gait.num_steps,
                      replay_steps=cfg.confirm.replay_steps,
                      num_replays=getattr(objective, "num_replays", 0),
                      robust_models=cfg.robust.models,
                      robust_best=(float(final_rows[-1]["best_so_far"]) if final_rows
                                   else float("nan")),
                      robustness=check, certificate=certificate)


def _summary_doc(best: dict, nominal: dict, check: dict | None,
                 certificate: dict | None = None) -> dict:
    """``config.json``'s summary of a finished run: the handed-over gait's exact-model cost,
    long replay and robustness check (None when the check is off), its certificate (a run with
    ``confirm.min_robustness``), and the nominal's cost."""
    return {"best_cost": best["cost"], "nominal_cost": nominal["cost"],
            "replay_steps_walked": best.get("replay_steps_walked"),
            "robustness": check,
            **({"certificate": certificate} if certificate is not None else {})}


