"""One ``cmd_<command>(args, argv) -> status`` per subcommand (:data:`COMMANDS`): each checks
what it was given (a :class:`~edagait_jax.cli.parser.UsageError` before any work), hands the
work to :mod:`edagait_jax.runs` (or :mod:`edagait_jax.benchmark`) and prints what came back.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from edagait_jax.cli.config_args import (
    apply_process_numerics,
    config_from_args,
    config_with_overrides,
    default_check_robots,
    name_options,
    perturbation_ranges,
    search_settings,
)
from edagait_jax.cli.parser import PROG, UsageError
from edagait_jax.config import ConfigError
from edagait_jax.sim import backends


def _print(*a: Any) -> None:
    print(*a, flush=True)

def cmd_optimize(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import runs

    cfg = config_from_args(args)
    apply_process_numerics(cfg)  # before the first JAX computation
    out = Path(args.out) if args.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    try:
        runs.check_out_dir(out, args.overwrite)
    except runs.RunError as e:
        raise UsageError(str(e)) from None
    runs.check_robust(cfg)
    prob = runs.make_problem(cfg)  # validates the robot before anything is written
    runs.strategy_from_config(cfg, prob)
    out = runs.prepare_out_dir(out, args.overwrite)
    _print(f"edagait: optimizing into {out} ({search_settings(cfg)}, "
           f"{cfg.eda.generations} generation{'s' * (cfg.eda.generations != 1)}, backend "
           f"{prob.backend})")
    summary = runs.run_optimization(cfg, out, prob=prob, progress=not args.no_progress,
                                    degrees=args.degrees, figures=not args.no_figures,
                                    video=not args.no_video, command=[PROG, *argv])
    _print(summary.text())
    return 0


def cmd_resume(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import runs

    run_dir = Path(args.run_dir)
    try:
        cfg, doc = runs.read_config(run_dir)
        runs.check_run_writable(run_dir)
    except runs.RunError as e:
        raise UsageError(str(e)) from None
    apply_process_numerics(cfg)  # the run's own mode, before the first JAX computation
    done = runs.latest_checkpoint(run_dir)
    if done is None:
        raise UsageError(f"{run_dir} has no checkpoint to resume from")
    if args.generations is not None:
        if args.generations < done:
            raise UsageError(f"--generations {args.generations} is below the {done} generations "
                             f"already done in {run_dir}")
        cfg = cfg.with_overrides({"eda.generations": args.generations})
    if args.check is not None:  # the check is the gait's, after the search: it moves no result
        cfg = _with_check(cfg, args.check)
    ref = doc.get("reference")
    prob = runs.make_problem(cfg, reference=ref, backend=doc.get("backend"))
    _print(f"edagait: resuming {run_dir} from generation {done} to {cfg.eda.generations} "
           f"(backend {prob.backend})")
    summary = runs.run_optimization(cfg, run_dir, prob=prob, resume=True,
                                    progress=not args.no_progress, degrees=args.degrees,
                                    figures=not args.no_figures, video=not args.no_video,
                                    command=[PROG, *argv])
    _print(summary.text())
    return 0


def _with_check(cfg, n: int):
    """``cfg`` with a robustness check on ``n`` robots (``--check N``); a bad ``n`` is a usage
    error that names the option."""
    try:
        return cfg.with_overrides({"check.robots": n})
    except ConfigError as e:
        raise UsageError(name_options(str(e), {"check.robots": "--check"})) from None


def check_out_file(path: Path, option: str = "--out", **kw) -> Path:
    """:func:`edagait_jax.runs.files.check_out_file` with its error as a usage error: an output
    file of a command, checked before the command's work starts."""
    from edagait_jax import runs

    try:
        return runs.check_out_file(path, option, **kw)
    except runs.RunError as e:
        raise UsageError(str(e)) from None


def check_out_location(path: Path, option: str = "--out") -> None:
    """:func:`edagait_jax.runs.files.check_out_location` with its error as a usage error: an
    output folder of a command, checked before the command's work starts."""
    from edagait_jax import runs

    try:
        runs.check_out_location(path, option)
    except runs.RunError as e:
        raise UsageError(str(e)) from None


def _load_gait(path: str):
    from edagait_jax import runs

    try:
        return runs.load_gait(Path(path))
    except runs.RunError as e:
        raise UsageError(str(e)) from None


def cmd_evaluate(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import runs

    if args.nominal == (args.gait is not None):
        raise UsageError("evaluate takes GAIT.json or --nominal (one of them)")
    if not args.nominal and (args.preset is not None or args.set):
        raise UsageError("--preset and --set apply to --nominal only (GAIT.json carries the "
                         "config of its robot)")
    precision = {"eda.precision": args.precision}  # None: the file's, or the preset's
    if args.nominal:
        cfg = config_with_overrides(args.preset or "paper", precision, args.set)
        prob = runs.make_problem(cfg, backend=args.backend)  # reference: this nominal gait
        decision, name = prob.nominal(), "the nominal gait"
    else:
        decision, cfg, ref, _ = _load_gait(args.gait)
        if args.precision is not None:
            cfg = cfg.with_overrides(precision)
        prob = runs.make_problem(cfg, reference=ref, backend=args.backend)
        name = str(args.gait)
    has_precision = backends.resolve(prob.backend).numerics
    numerics = f", precision {prob.precision}" if has_precision else ""
    (m,) = runs.evaluate_gaits(prob, decision[None], cfg.confirm.replay_steps)
    # The check's size is this command's (--check, else the default), the robot the gait's.
    n = default_check_robots() if args.check is None else args.check
    if n != cfg.check.robots:
        cfg = _with_check(cfg, n)
    check = None
    if cfg.check.robots > 0:
        from edagait_jax import progress

        with progress.Phase("robustness check", "replays") as report:
            (check,) = runs.check_gaits(prob, decision[None], cfg.check,
                                        on_progress=report)
    if args.json:
        _print(json.dumps({"gait": "nominal" if args.nominal else str(args.gait),
                           "backend": prob.backend,
                           "precision": prob.precision if has_precision else None,
                           "reference": list(prob.reference),
                           "metrics": m, "units": {k: runs.METRIC_UNITS[k][0] for k in m},
                           "robustness": check}, indent=2))
        return 0
    steps = cfg.gait.num_steps
    _print(f"{name} on the {prob.backend} backend{numerics} ({steps} step{'s' * (steps != 1)} "
           f"simulated, {cfg.confirm.replay_steps} in the long replay):")
    for k, v in m.items():
        unit, meaning = runs.METRIC_UNITS[k]
        _print(f"  {k:<19} {v:>12.6g} {'-' if unit == '1' else unit:<6} {meaning}")
    if check is not None:
        from edagait_jax.runs.gaitfile import check_line

        _print(f"  robustness: {check_line(check)}")
    return 0


def _video_error(e: Exception, clip: Path) -> str:
    """A video module error as the command line reports it: the option before the path."""
    return f"--video {e}" if str(e).startswith(str(clip)) else str(e)


def cmd_render(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import plots
    from edagait_jax.runs import video

    decision, cfg, _, _ = _load_gait(args.gait)
    gait_path = Path(args.gait)
    out = None
    if args.out is not None or args.video is None:
        out = Path(args.out) if args.out else gait_path.with_name(gait_path.stem + "_sticks.png")
        if out.suffix.lower() != ".png":
            raise UsageError(f"--out {out}: only PNG output is supported")
        check_out_file(out, "--out" if args.out else "the stick strip")
        _require_viz()
    clip = None
    if args.video is not None:
        clip = Path(args.video)
        if out is not None and clip.resolve() == out.resolve():
            raise UsageError(f"--video and --out name the same file {clip}")
        try:  # everything checked, GL included, before anything is written
            video.check_render(cfg, clip, steps=args.steps, fps=args.fps, size=args.size)
        except video.VideoError as e:
            raise UsageError(_video_error(e, clip)) from None
    if out is not None:
        path = plots.fig_sticks(cfg, decision, out, count=args.frames,
                                title=f"{gait_path.name}: last full cycle")
        _print(f"edagait: wrote {path}")
    if clip is not None:
        try:
            path = video.render_video(cfg, decision, clip, steps=args.steps, fps=args.fps,
                                      size=args.size)
        except video.VideoError as e:
            raise UsageError(_video_error(e, clip)) from None
        frames = video.frame_count(cfg, args.steps, args.fps)
        _print(f"edagait: wrote {path} ({args.steps} step{'s' * (args.steps != 1)}, {frames} "
               f"frames at {args.fps:g} fps, {args.size[0]}x{args.size[1]})")
    return 0


def cmd_view(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax.runs import viewer

    decision, cfg, _, _ = _load_gait(args.gait)

    def started(viewer) -> None:
        _print(f"edagait: playing {args.gait} in the MuJoCo viewer ({args.steps} "
               f"step{'s' * (args.steps != 1)}, then "
               f"again from the start); close the window to stop")

    try:
        viewer.view_gait(cfg, decision, steps=args.steps, on_start=started)
    except viewer.VideoError as e:
        raise UsageError(f"{e}; `{PROG} render GAIT.json --video out.mp4` needs no display"
                         if isinstance(e, viewer.RenderUnavailable) else str(e)) from None
    return 0


#: The learning rates of a sweep without --learning-rates, for a strategy that takes one.
SWEEP_LEARNING_RATES = (0.01, 0.05)


def cmd_sweep(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax.eda import STRATEGY_INFO
    from edagait_jax.runs import sweeps

    base = config_from_args(args)  # the search options it has (SWEEP_SEARCH), as optimize's
    apply_process_numerics(base)  # before the first JAX computation
    out = Path(args.out) if args.out else Path("runs") / time.strftime("sweep-%Y%m%d-%H%M%S")
    populations = [base.eda.population] if args.populations is None else args.populations
    learning_rates = args.learning_rates
    if learning_rates is None:  # one rate for a strategy without one: no repeated runs
        learning_rates = (list(SWEEP_LEARNING_RATES)
                          if "learning_rate" in STRATEGY_INFO[base.eda.strategy].kwargs
                          else [base.eda.learning_rate])
    try:
        sweeps.check_grid(populations, learning_rates, args.seeds, strategy=base.eda.strategy)
        sweeps.check_sweep_dir(out, args.overwrite)
    except sweeps.RunError as e:
        raise UsageError(str(e)) from None
    log = None if args.no_progress else _print
    try:
        rows = sweeps.run_sweep(base, populations, learning_rates, args.seeds, out,
                                overwrite=args.overwrite, command=[PROG, *argv], log=_print,
                                progress=log,
                                progress_stream=None if args.no_progress else sys.stderr)
    except sweeps.RunError as e:
        raise UsageError(str(e)) from None
    _print(sweeps.format_table(rows, sweeps.SWEEP_COLUMNS))
    _print(sweeps.WALL_NOTE)
    _print(f"edagait: wrote {out / sweeps.SWEEP_FILE} and {len(rows)} run directories under "
           f"{out / sweeps.SWEEP_RUNS_DIR} (`{PROG} compare {out}` draws them)")
    return 0


def cmd_compare(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax.runs import compare

    default = Path("runs") / time.strftime("compare-%Y%m%d-%H%M%S.png")
    out = Path(args.out) if args.out else default
    make_folder = args.out is None
    try:
        compare.check_figure_path(out, make_folder)  # before the runs are read
        result = compare.compare(args.run_dirs, x=args.x, force=args.force,
                                 by_seed=not args.no_groups)
    except compare.RunError as e:
        raise UsageError(str(e)) from None
    for warning in result.warnings:
        print(f"{PROG}: warning: {warning}", file=sys.stderr, flush=True)
    if args.json:  # one document, which names the figure: drawn first
        _print(json.dumps(compare.draw(result, out, make_folder).to_json(), indent=2))
        return 0
    _print(result.text())  # the tables first, the figure after
    _print(f"\n{compare.draw(result, out, make_folder).figure_line()}")
    return 0


def cmd_benchmark(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import benchmark

    preset_ = benchmark.PRESETS[args.preset]
    solvers = args.solvers or list(preset_.solvers)
    for name in solvers:
        try:
            benchmark.solver_spec(name)
        except (ValueError, TypeError) as e:
            raise UsageError(f"bad solver {name!r} (expected e.g. Newton2/4 or CG2/4): {e}") from e
    pops = args.populations or list(preset_.populations)
    if any(p < 2 for p in pops):
        raise UsageError(f"--populations must all be >= 2, got {pops}")
    check_out_location(Path(args.out))
    benchmark.run(pops, backends=tuple(args.backends), solvers=tuple(solvers),
                  out_dir=args.out,
                  time_budget_s=float("inf") if args.time_budget is None else args.time_budget,
                  native_max_population=args.native_max_population, reps=args.reps,
                  check_physics=not args.no_physics_check, million=args.million,
                  chunk_size=args.chunk_size, profile=args.profile,
                  real_generation=args.real_generation)
    return 0

def cmd_robustness(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import plots, progress
    from edagait_jax.runs import robustness

    ranges = perturbation_ranges(args.set)
    if args.as_check and args.set:
        raise UsageError("--as-check: a run's check draws the default ranges; drop --set")
    if args.out is not None:
        out_path = Path(args.out)
        if out_path.suffix.lower() != ".png":
            raise UsageError(f"--out {out_path}: only PNG output is supported")
        check_out_file(out_path)  # before the replays: their results are not lost to it
        _require_viz()
    try:
        robustness.load_gaits_of_one_robot(args.gait)
    except robustness.RunError as e:
        raise UsageError(str(e)) from None
    with progress.Phase("robustness", "replays") as report:
        result = robustness.robustness_of_files(args.gait, ranges, args.num, args.seed,
                                                args.steps, as_check=args.as_check,
                                                on_progress=report)
    # The results first, the figure after: a figure that cannot be written loses nothing.
    _print(json.dumps(result.to_json(), indent=2) if args.json else result.text())
    if args.out:
        with progress.Phase("robustness figure"):
            plots.fig_robustness(result, Path(args.out))
        if not args.json:
            _print(f"edagait: wrote {args.out}")
    return 0


def cmd_transfer(args: argparse.Namespace, argv: list[str]) -> int:
    from edagait_jax import progress
    from edagait_jax.runs import transfer
    from edagait_jax.sim.drake import drake_missing

    if why := drake_missing():
        raise UsageError(why)
    if args.seed is not None and args.robots is None:
        raise UsageError("--seed is the check seed of --robots N; give --robots")
    if not all(s < float("inf") for s in args.stiffness_scale):
        raise UsageError("--stiffness-scale: must be finite numbers > 0")
    if (args.grid or args.robots) and args.stiffness_scale != [1.0]:
        raise UsageError("--stiffness-scale is for the plain replays; --grid and --robots "
                         "choose their own")
    try:
        with progress.Phase("transfer", "replays") as report:
            if args.robots is not None:
                result = transfer.transfer_robots(args.gait, args.robots, args.steps, args.seed,
                                                  on_progress=report)
            elif args.grid:
                result = transfer.transfer_grid(args.gait, args.steps, on_progress=report)
            else:
                result = transfer.transfer_files(args.gait, args.steps, args.stiffness_scale,
                                                 on_progress=report)
    except transfer.RunError as e:
        raise UsageError(str(e)) from None
    _print(json.dumps(result.to_json(), indent=2) if args.json else result.text())
    return 0


def _require_viz(what: str = "figures") -> None:
    """UsageError (one line naming the extra, status 2) where ``what`` needs the viz extra and
    it is not installed; called before the command's work starts."""
    from edagait_jax._extras import missing

    if why := missing(what):
        raise UsageError(why)

COMMANDS = {"benchmark": cmd_benchmark, "robustness": cmd_robustness, "optimize": cmd_optimize,
            "resume": cmd_resume,
            "evaluate": cmd_evaluate, "sweep": cmd_sweep, "compare": cmd_compare,
            "render": cmd_render, "view": cmd_view, "transfer": cmd_transfer}
