"""``edagait``: the command line of edagait_jax (optimize, resume, evaluate, sweep, compare,
render, view, benchmark).

Every bad input (unknown option or config key, value out of range, missing or malformed gait
file, an ``--out`` that already holds a run or cannot be written) prints one line ``edagait:
error: ...`` on stderr and exits with status 2, before anything is written; Ctrl-C is one line
and status 130, a reader of stdout that left ends it quietly with status 141 (:func:`main`).
The console script runs :func:`main` through ``edagait.py``, which guards the imports too.
"""

from __future__ import annotations

import _thread
import argparse
import contextlib
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any, NoReturn

from edagait_jax.config import BACKENDS, PRESETS, STRATEGY_NAMES, ConfigError, RunConfig, preset
from edagait_jax.sim.precision import PRECISIONS

PROG = "edagait"


class UsageError(Exception):
    """A bad command line or input; reported as one line and exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage block
        raise UsageError(message)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Help texts with ``(default: X)`` appended where X says something: not for a default of
    None, False or an empty list (the help says what happens then), and not where the help
    already names its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (d is None or d is False or d == [] or d is argparse.SUPPRESS
                or "default" in text or "%(default)" in text):
            return text
        return f"{text} (default: {_show_default(d)})"


def _show_default(value: Any) -> str:
    if isinstance(value, list | tuple):
        return (" " if all(isinstance(v, str) for v in value) else ",").join(
            _show_default(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value).replace("%", "%%")  # argparse %-formats help texts


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _open_share(text: str) -> float:
    """A share strictly between 0 and 1 (``--min-robustness``)."""
    v = _number(text)
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"must lie strictly between 0 and 1, got {text}")
    return v


def _positive_int(text: str) -> int:
    v = _integer(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


_KIND_WORDS = {int: "integers", float: "numbers"}


def _list_of(kind):
    def parse(text: str):
        try:
            return [kind(t) for t in text.split(",") if t.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a comma-separated list of {_KIND_WORDS.get(kind, 'values')}, "
                f"got {text!r}") from None

    return parse


# ----------------------------------------------------------------------------------------------
# The parser.

MAIN_EPILOG = """\
examples:
  edagait optimize --preset paper --out runs/paper      # the paper's setting (~1-2 min on CPU)
  edagait optimize --generations 50 --population 80 --selected 40 --set spec.total_mass=4.6
  edagait resume runs/paper --generations 300           # continue to 300 generations in all
  edagait evaluate runs/paper/best_gait.json --json
  edagait evaluate --nominal --set spec.total_mass=4.6  # the nominal gait of a 4.6 kg robot
  edagait render runs/paper/best_gait.json --out sticks.png
  edagait sweep --seeds 0,1 --learning-rates 0.01,0.05 --generations 30 --out runs/sweep
  edagait compare runs/sweep --out sweep.png           # median and IQR of the seeds
  edagait benchmark --preset quick                      # simulator throughput on this machine

Run `edagait COMMAND --help` for each command's options; docs/cli.md has the reference.
"""

OPT_EPILOG = """\
Config precedence: --preset, then the named options (--population, ...), then --set.
--set takes any dotted config key, e.g. --set spec.total_mass=4.6 --set gait.num_steps=6
--set spec.hip_range=-1.0,1.0 --set objective.w_zc=50 (beta_g follows beta_f).
Sections: spec (robot), gait (timing), objective (eq. 12), eda (search).

The paper's "Q=40, P=20" is read as: sample 40 gaits per generation, keep the best 20.

RUN_DIR receives config.json, metrics.csv, distribution.csv, checkpoints/<gen>/, model.xml,
best_gait.json (and best_gait_degrees.json with --degrees), figures/*.png. The figures and
the video need the viz extra (pip install 'edagait_jax[viz]'); without it a run writes
everything else, as with --no-figures, and says so once.

example:
  edagait optimize --preset paper --out runs/paper --seed 1
"""


def build_parser() -> argparse.ArgumentParser:
    """The ``edagait`` parser: the top level, one ``_add_<command>`` per subcommand, then
    ``--no-compile-cache`` on the commands that use the persistent compilation cache."""
    p = _Parser(
        prog=PROG, formatter_class=_Formatter,
        description="Biped gait optimization with PBILc, an Estimation of Distribution "
                    "Algorithm (after Hu, Zhou & Sun), on a MuJoCo model of the 7-link "
                    "Robo-Erectus biped.",
        epilog=MAIN_EPILOG,
    )
    from edagait_jax import __version__

    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser,
                           help="one of the commands below (`edagait COMMAND --help` for its "
                                "options)")
    _add_optimize(sub)
    _add_resume(sub)
    _add_evaluate(sub)
    _add_sweep(sub)
    _add_compare(sub)
    _add_render(sub)
    _add_view(sub)
    _add_robustness(sub)
    _add_benchmark(sub)
    for name in CACHED_COMMANDS:
        sub.choices[name].add_argument(
            "--no-compile-cache", action="store_true",
            help="compile every JAX program afresh: no persistent compilation cache (by "
                 "default on, in $JAX_COMPILATION_CACHE_DIR or $XDG_CACHE_HOME/edagait_jax/jax; "
                 "EDAGAIT_COMPILE_CACHE=0 turns it off too)")
    return p


# ----------------------------------------------------------------------------------------------
# One parser per subcommand, in the order `edagait --help` lists them.


def _add_optimize(sub) -> None:
    o = sub.add_parser(
        "optimize", formatter_class=_Formatter, epilog=OPT_EPILOG,
        help="optimize a gait into a run directory",
        description="Optimize the 18 key-pose angles of the gait with the EDA, starting from "
                    "the nominal inverse-kinematics gait; writes a run directory.",
    )
    o.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                   help="base settings (paper: sample 40 keep 20, alpha 0.01, 200 generations, "
                        "under a minute on 2 cores; best: CMA-ES, 4,000 evaluations, its "
                        "knee; robust: for a real robot, CMA-ES over perturbed robots, about 3 "
                        "minutes on 2 cores)")
    _search_options(o)
    o.add_argument("--out", metavar="RUN_DIR", default=None,
                   help="run directory (default: runs/<timestamp>)")
    o.add_argument("--overwrite", action="store_true",
                   help="replace an existing run in RUN_DIR")
    _output_options(o)


def _add_resume(sub) -> None:
    r = sub.add_parser(
        "resume", formatter_class=_Formatter,
        help="continue a run from its newest checkpoint",
        description="Continue RUN_DIR from its newest checkpoint with its saved config and "
                    "normalization reference, then rewrite metrics.csv (no duplicated rows), "
                    "best_gait.json and the figures. A resumed run ends where a straight run of "
                    "the same total length ends.",
        epilog="example:\n  edagait resume runs/paper --generations 300\n",
    )
    r.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by optimize")
    r.add_argument("--generations", type=_positive_int, default=None,
                   help="total generations (default: the saved config's)")
    _output_options(r)


def _add_evaluate(sub) -> None:
    e = sub.add_parser(
        "evaluate", formatter_class=_Formatter,
        help="simulate a gait file (or the nominal gait) and print its metrics",
        description="Simulate the key poses of GAIT.json (a best_gait.json) on its robot "
                    "(the config stored in the file; the default robot otherwise) and print "
                    "its metrics with their units and meaning. The cost uses the file's "
                    "normalization reference when it has one, else the nominal gait of that "
                    "robot (cost 1). With --nominal, score the nominal inverse-kinematics gait "
                    "of the robot that --preset and --set describe instead (cost 1 by "
                    "normalization).",
        epilog="examples:\n  edagait evaluate runs/paper/best_gait.json --json\n"
               "  edagait evaluate --nominal --set spec.total_mass=4.6\n",
    )
    e.add_argument("gait", metavar="GAIT.json", nargs="?", default=None,
                   help="a gait file written by optimize (best_gait.json)")
    e.add_argument("--nominal", action="store_true",
                   help="score the nominal gait of the --preset/--set robot, not a file")
    e.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="with --nominal: the robot and gait of this preset (default: paper)")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="with --nominal: any spec/gait/objective field by dotted key, as "
                        "optimize takes it (repeatable)")
    e.add_argument("--backend", choices=BACKENDS, default="mujoco",
                   help="simulator (mujoco: native; mjx compiles for ~30 s on CPU)")
    _precision_option(e, "default: the gait file's, as its run evaluated it; with --nominal, "
                         "auto")
    e.add_argument("--json", action="store_true",
                   help="print JSON (metric names, values and units) instead of a table")
    _check_options(e)


def _add_sweep(sub) -> None:
    s = sub.add_parser(
        "sweep", formatter_class=_Formatter,
        help="grid of seeds x learning rates x populations",
        description="Run one optimization per combination of --seeds, --learning-rates and "
                    "--populations (selected = population/2), in this process, without "
                    "checkpoints: the runs of one population size are vmapped together (one "
                    "batched evaluation of all their gaits per generation) where the "
                    "strategy's runs vmap (eda.STRATEGY_INFO), others run one after another. "
                    "Prints a table and writes OUT/sweep.csv, OUT/sweep.json and one run "
                    "directory per run under OUT/runs/ (config.json, metrics.csv, "
                    "best_gait.json, model.xml), which `edagait compare OUT` reads. Runs "
                    "vmapped together are one program: program_wall_s is that program's wall "
                    "time, shared by its runs_in_program runs.",
        epilog="examples:\n  edagait sweep --seeds 0,1,2 --learning-rates 0.01,0.05 "
               "--populations 20,40 --generations 50 --out runs/sweep\n"
               "  edagait compare runs/sweep --out sweep.png   # median and IQR over the seeds\n",
    )
    s.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                   help="base settings of every run")
    s.add_argument("--seeds", type=_list_of(int), default=[0, 1],
                   help="comma-separated PRNG seeds")
    s.add_argument("--learning-rates", type=_list_of(float), default=None,
                   help="comma-separated alphas (default: 0.01,0.05; for a strategy without "
                        "one, CMA-ES or the GA, the preset's single value, and more than one "
                        "is refused)")
    s.add_argument("--populations", type=_list_of(int), default=None,
                   help="comma-separated P (default: the preset's)")
    _search_options(s, SWEEP_SEARCH, "search of each run (default: the preset's value)")
    s.add_argument("--out", metavar="DIR", default=None,
                   help="the sweep directory: sweep.csv, sweep.json, runs/<name>/ (default: "
                        "runs/sweep-<timestamp>)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace a sweep already in DIR (its sweep.csv, sweep.json and runs/)")
    s.add_argument("--no-progress", action="store_true",
                   help="no progress on stderr while each program runs (a bar on a "
                        "terminal, a line at most every 5 s elsewhere) and no lines per run "
                        "and per program after it; the start line, the table and the last "
                        "line stay")


def _add_compare(sub) -> None:
    c = sub.add_parser(
        "compare", formatter_class=_Formatter,
        help="convergence curves and results of several runs side by side",
        description="Overlay the best-so-far cost of each run (metrics.csv) in one PNG and "
                    "print a table of each run's strategy and settings (config.json), "
                    "generations, evaluations, best cost, ZMP deviation, torque and long-replay "
                    "steps of its best gait (best_gait.json) and wall time. A RUN_DIR is a run "
                    "directory of optimize or a sweep directory (standing for its runs). Runs "
                    "whose configs differ only in the seed form a group, drawn as the median "
                    "with its interquartile band and summarized by the median and IQR. Runs of "
                    "different robots or objectives are refused unless --force (costs are "
                    "normalized by each robot's nominal gait).",
        epilog="examples:\n  edagait compare runs/paper runs/paper-seed1 --out paper.png\n"
               "  edagait compare runs/sweep --x generations --json   # a sweep's runs\n",
    )
    c.add_argument("run_dirs", metavar="RUN_DIR", nargs="+",
                   help="run directories (optimize) or sweep directories (sweep)")
    c.add_argument("--out", metavar="FILE.png", default=None,
                   help="the figure (default: runs/compare-<timestamp>.png; the viz extra "
                        "draws it)")
    c.add_argument("--x", choices=("evaluations", "generations", "seconds"),
                   default="evaluations", help="x axis of the curves")
    c.add_argument("--json", action="store_true",
                   help="print JSON (runs, groups, figure) instead of the tables")
    c.add_argument("--no-groups", action="store_true",
                   help="one curve per run, even for runs that differ only in the seed")
    c.add_argument("--force", action="store_true",
                   help="compare runs of different problems (robot, gait or objective) anyway, "
                        "with a warning")


def _add_render(sub) -> None:
    d = sub.add_parser(
        "render", formatter_class=_Formatter,
        help="stick-figure strip or video of a gait file",
        description="Draw the gait of GAIT.json (a best_gait.json). --out: sagittal stick "
                    "figures at --frames instants of its last full two-step cycle (native "
                    "simulation) in a PNG, at most 8 to a row. --video: the gait played from "
                    "the file in MuJoCo for --steps steps and rendered by MuJoCo's offscreen "
                    "renderer (EGL where MUJOCO_GL is unset), in real time at --fps, by a "
                    "camera that follows the torso, with the stable region (green), the desired "
                    "ZMP (dark line) and the ZMP (red inside the region, yellow outside) on the "
                    "floor; .mp4 or .gif. Without --video, the strip goes next to the gait "
                    "file. Both need the viz extra (pip install 'edagait_jax[viz]').",
        epilog="examples:\n  edagait render runs/paper/best_gait.json --out sticks.png\n"
               "  edagait render runs/paper/best_gait.json --video gait.mp4 --steps 10\n"
               "  edagait render runs/paper/best_gait.json --video gait.gif --size 400x300 "
               "--fps 20\n",
    )
    d.add_argument("gait", metavar="GAIT.json")
    d.add_argument("--out", metavar="FILE", default=None,
                   help="PNG path of the stick strip (default without --video: next to the "
                        "gait file, <name>_sticks.png)")
    d.add_argument("--frames", type=_positive_int, default=10, help="stick figures in the strip")
    d.add_argument("--video", metavar="FILE", default=None,
                   help="write a video of the gait: FILE.mp4 or FILE.gif")
    d.add_argument("--steps", type=_positive_int, default=6, help="with --video: gait steps")
    d.add_argument("--fps", type=_positive_number, default=30.0,
                   help="with --video: frames per second of simulated time (real time)")
    d.add_argument("--size", type=_video_size, default=(640, 480), metavar="WxH",
                   help="with --video: width x height in pixels (default: 640x480)")


def _add_view(sub) -> None:
    v = sub.add_parser(
        "view", formatter_class=_Formatter,
        help="play a gait file in the interactive MuJoCo viewer",
        description="Play the gait of GAIT.json in the interactive mujoco.viewer, stepped in "
                    "real time as the file plays, with the ZMP and the stable region on the "
                    "floor; after --steps steps it starts again from the initial state, until "
                    "the window is closed. Needs a display: without one (no DISPLAY or "
                    "WAYLAND_DISPLAY) it says so in one line and exits with status 2 (render "
                    "--video works without). On macOS run it under mjpython.",
        epilog="example:\n  edagait view runs/paper/best_gait.json\n",
    )
    v.add_argument("gait", metavar="GAIT.json")
    v.add_argument("--steps", type=_positive_int, default=100,
                   help="steps played before it starts again")


def _add_robustness(sub) -> None:
    q = sub.add_parser(
        "robustness", formatter_class=_Formatter,
        help="the success rate of gait files on freshly perturbed robots",
        description="Replay each GAIT.json (as its file plays, in native MuJoCo) for --steps "
                    "steps on --num robots drawn from the perturbation ranges (link masses and "
                    "the torso's centre of mass, floor friction, servo gain, lag and backlash, "
                    "floor slope: edagait_jax.robust, docs/robustness.md), the same draws for "
                    "every file, and print per file the share that walk all steps with its "
                    "95 % Wilson interval and the spread of steps walked; --out draws a figure.",
        epilog="examples:\n  edagait robustness runs/paper/best_gait.json --num 200\n"
               "  edagait robustness runs/a/best_gait.json runs/b/best_gait.json --num 1000 "
               "--out robust.png\n",
    )
    q.add_argument("gait", metavar="GAIT.json", nargs="+", help="gait files written by optimize")
    q.add_argument("--num", type=_positive_int, default=200,
                   help="perturbed robots drawn (the same for every file)")
    q.add_argument("--seed", type=int, default=12345,
                   help="seed of the perturbation draws (default 12345, the robots of the "
                        "studies' 1,000-robot check; robust runs train on robust_seed 0)")
    q.add_argument("--steps", type=_positive_int, default=100, help="steps of each replay")
    q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a perturbation range, e.g. mass=0.2, friction=0.4,1.0, slope_deg=5 "
                        "(repeatable; settings of edagait_jax.robots.Perturbations)")
    q.add_argument("--out", metavar="FILE.png", default=None,
                   help="also draw the success rates and the steps walked (needs the viz "
                        "extra)")
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _add_benchmark(sub) -> None:
    b = sub.add_parser(
        "benchmark", formatter_class=_Formatter,
        help="throughput of MJX and native MuJoCo on this machine",
        description="Measure, in one process and on identical inputs, the full gait evaluation "
                    "through MJX and through native MuJoCo (mujoco.rollout on every CPU "
                    "thread), and raw mujoco.rollout as the native ceiling: physics steps/s, "
                    "evaluations/s, seconds per generation, EDA update time, compile time, peak "
                    "device memory. Prints a table; writes bench_throughput.csv and a log-log "
                    "plot into --out. Also checks that the nominal gait still walks 10 steps at "
                    "each solver setting. (Same as experiments/bench_throughput.py.)",
        epilog="examples:\n  edagait benchmark --preset quick\n"
               "  edagait benchmark --preset gpu --solvers Newton2/4 CG2/4 --out runs/bench_gpu\n",
    )
    b.add_argument("--preset", choices=("quick", "cpu", "gpu"), default="cpu",
                   help="population list (quick: 64-1024, cpu: 64-4096, gpu: 256-65536)")
    b.add_argument("--populations", type=_list_of(int), default=None,
                   help="comma-separated P, overriding the preset")
    b.add_argument("--solvers", nargs="+", default=None, metavar="SOLVER",
                   help='e.g. Newton2/4 CG2/4 (suffix "-nolimits" drops joint-limit rows)')
    b.add_argument("--backends", nargs="+", choices=("mjx", "mujoco"), default=["mjx", "mujoco"],
                   help="simulators to measure")
    b.add_argument("--profile", action="store_true",
                   help="also profile the MJX evaluation at the largest P: the share of time in "
                        "each phase (collision, constraints, solver, ...), written to profile.md")
    b.add_argument("--real-generation", action="store_true",
                   help="also measure gaits/s of real PBILc generations at the largest P, "
                        "lockstep and segmented (one segment per step), to real_generation.csv")
    b.add_argument("--time-budget", type=_number, default=None, metavar="SECONDS",
                   help="skip the rows left once this many seconds have passed (default: no "
                        "limit)")
    b.add_argument("--no-physics-check", action="store_true",
                   help="skip the check that the nominal gait walks 10 steps at each solver")
    b.add_argument("--reps", type=_positive_int, default=3, help="timed calls per row")
    b.add_argument("--native-max-population", type=_positive_int, default=16384,
                   help="largest P run natively")
    b.add_argument("--million", action="store_true",
                   help="also evaluate P = 1,000,000 with MJX, chunked (GPU memory check)")
    b.add_argument("--chunk-size", type=_positive_int, default=32768,
                   help="MJX chunk for --million")
    b.add_argument("--out", metavar="DIR", default="runs/bench", help="output folder")


#: Commands that use JAX's persistent compilation cache (benchmark does not: it measures
#: compile times).
CACHED_COMMANDS = ("optimize", "resume", "evaluate", "sweep", "render")


def _output_options(o: argparse.ArgumentParser) -> None:
    """What optimize and resume write besides the run itself."""
    o.add_argument("--degrees", action="store_true",
                   help="also write best_gait_degrees.json and a targets_deg field")
    o.add_argument("--no-progress", action="store_true",
                   help="no progress bar or progress lines, and no lines for the steps after "
                        "the last generation")
    o.add_argument("--no-figures", action="store_true",
                   help="skip the figures (and the video); without the viz extra they are "
                        "skipped anyway, with one line that says so")
    o.add_argument("--no-video", action="store_true",
                   help="skip figures/gait.mp4, the short MuJoCo-rendered video of the gait")


#: The search options of optimize that a sweep takes too (by dest): its grid's --seeds,
#: --populations and --learning-rates stand for --seed, --population and --learning-rate.
SWEEP_SEARCH = ("generations", "sigma0", "beta_f", "backend", "check", "set")


def _search_options(o: argparse.ArgumentParser, only: tuple[str, ...] | None = None,
                    title: str = "search (default: the preset's value)") -> None:
    """The search options (:data:`FLAG_KEYS` and ``--set``), each declared here once: all of
    them for optimize, those whose dest is in ``only`` for sweep, so the two commands' options
    of one name take the same values and say the same."""
    g = o.add_argument_group(title)

    def add(*flags: str, **kw: Any) -> None:
        if only is None or kw.get("dest", flags[0][2:].replace("-", "_")) in only:
            g.add_argument(*flags, **kw)

    add("--generations", type=_positive_int, default=None, help="total generations (paper: 200)")
    add("--population", type=_integer, default=None,
        help="gaits sampled per generation; --selected follows as P/2 unless given (paper: 40)")
    add("--selected", type=_integer, default=None,
        help="best gaits kept for the sigma update, eq. 14 (paper: 20)")
    add("--learning-rate", type=_number, default=None, help="alpha (paper: 0.01)")
    add("--sigma0", type=_number, default=None,
        help="initial std (rad) around the nominal gait (paper: 0.02)")
    add("--beta-f", type=_number, default=None,
        help="weight of the ZMP term of eq. 12; beta_g = 1 - beta_f (paper: 0.5)")
    add("--seed", type=_integer, default=None, help="PRNG seed (paper: 0)")
    add("--backend", choices=BACKENDS, default=None,
        help="simulator: auto = native mujoco on CPU, mjx on GPU (paper: auto)")
    add("--strategy", choices=STRATEGY_NAMES, default=None, help="the EDA (paper: pbilc)")
    add("--checkpoint-every", type=_positive_int, default=None,
        help="checkpoint every N generations and at the last (paper: 10)")
    if only is None or "precision" in only:
        _precision_option(g, "paper: auto")
    add("--deterministic", action="store_const", const=True, default=None,
        help="bit-reproducible GPU kernels (XLA_FLAGS --xla_gpu_deterministic_ops=true, set "
             "before JAX starts; slower on GPUs)")
    add("--robust", type=_integer, default=None, metavar="K",
        help="rank gaits by eq. 12 over K perturbed robots (masses, friction, servos, slope; "
             "native MuJoCo, or MJX with batched models; objective.robust_risk picks mean, "
             "cvar or worst); 0: the exact model (paper: 0)")
    add("--min-robustness", type=_open_share, default=None, metavar="R",
        help="hand over the cheapest gait the run can certify walks on at least a share R of "
             "perturbed robots (0 < R < 1, e.g. 0.95): a would-be best gait must walk the long "
             "replay and then reach a one-sided 95 %% lower confidence bound >= R on fresh "
             "robots of its own, tested sequentially (objective.min_robustness; paper: off)")
    if only is None or "check" in only:
        _check_options(g)
    add("--set", action="append", default=[], metavar="KEY=VALUE",
        help="any config field by dotted key (repeatable)")


def _precision_option(g, without: str) -> None:
    """``--precision``: the MJX numerics (optimize, evaluate); ``without`` says what applies
    without it, as the help shows it (``paper: auto``)."""
    g.add_argument("--precision", choices=PRECISIONS, default=None,
                   help=f"MJX numerics ({without}): auto = float64 on a GPU, highest on a "
                        "CPU; highest = float32 without TF32; default = JAX's default matmul "
                        "precision (TF32 on recent GPUs, fastest); float64. Native MuJoCo "
                        "ignores it (float64)")


def _check_options(g) -> None:
    """The robustness check of the gait handed over (optimize, sweep, evaluate)."""
    g.add_argument("--check", type=_integer, default=None, metavar="N",
                   help="robustness check of the gait handed over: the share of N fresh "
                        "perturbed robots it walks 100 steps on (objective.check_robots; "
                        "default 200; 0 = off)")
    g.add_argument("--no-check", action="store_const", const=0, dest="check",
                   help="no robustness check (the same as --check 0)")


# ----------------------------------------------------------------------------------------------
# Config from arguments.

FLAG_KEYS = {
    "generations": "eda.generations", "population": "eda.population", "selected": "eda.selected",
    "learning_rate": "eda.learning_rate", "sigma0": "eda.sigma0", "beta_f": "objective.beta_f",
    "seed": "eda.seed", "backend": "eda.backend", "strategy": "eda.strategy",
    "checkpoint_every": "eda.checkpoint_every", "precision": "eda.precision",
    "deterministic": "eda.deterministic", "robust": "objective.robust_models",
    "check": "objective.check_robots", "min_robustness": "objective.min_robustness",
}
#: The option a user types for each config key that has one (``eda.population`` ->
#: ``--population``), so that errors name what was typed.
KEY_OPTIONS = {key: "--" + name.replace("_", "-") for name, key in FLAG_KEYS.items()}


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The config of ``optimize``'s (or ``sweep``'s) arguments: preset, then the named options
    it has (a sweep: :data:`SWEEP_SEARCH`), then ``--set``. Refuses (one line) a search setting
    that the strategy would ignore (``--learning-rate`` for CMA-ES), before any work."""
    flags = {key: getattr(args, name, None) for name, key in FLAG_KEYS.items()}
    cfg = config_with_overrides(args.preset, flags, args.set)
    try:
        cfg.eda.strategy_kwargs()
    except ConfigError as e:  # name the options typed, not their config keys
        typed = {k: KEY_OPTIONS[k] for k, v in flags.items() if v is not None and k in KEY_OPTIONS}
        raise UsageError(name_options(str(e), typed)) from None
    return cfg


def default_check_robots() -> int:
    """Robots of the robustness check when no option names them: ``$EDAGAIT_CHECK_ROBOTS``
    where set (e.g. 0 on a machine that runs many small jobs; the test suite uses 4), else
    ``objective.check_robots``'s default, 200."""
    from edagait_jax.objective.cost import ObjectiveConfig

    text = os.environ.get("EDAGAIT_CHECK_ROBOTS", "").strip()
    if not text:
        return ObjectiveConfig().check_robots
    if not text.isdigit():
        raise UsageError(f"EDAGAIT_CHECK_ROBOTS must be an integer >= 0, got {text!r}")
    return int(text)


def config_with_overrides(preset_name: str, flags: dict[str, Any], sets: list[str]) -> RunConfig:
    """Preset, then the given dotted keys (None = not given), then ``--set KEY=VALUE`` items.
    The robustness check's size, when not given, is :func:`default_check_robots`."""
    flags = {k: v for k, v in flags.items() if v is not None}
    if "objective.check_robots" not in flags and "EDAGAIT_CHECK_ROBOTS" in os.environ:
        flags["objective.check_robots"] = default_check_robots()
    typed = {k: KEY_OPTIONS[k] for k in flags if k in KEY_OPTIONS}
    if "eda.population" in flags and "eda.selected" not in flags:
        flags["eda.selected"] = max(2, flags["eda.population"] // 2)
    try:
        cfg = preset(preset_name).with_overrides(flags)
    except ConfigError as e:  # name the options typed, not their config keys
        raise UsageError(name_options(str(e), typed)) from None
    return cfg.with_overrides(_parse_sets(sets))


def name_options(message: str, options: dict[str, str]) -> str:
    """``message`` with each config key of ``options`` replaced by its option:
    ``eda.population = 1 is out of range`` -> ``--population 1 is out of range``."""
    for key, option in options.items():
        message = re.sub(rf"(?<![\w.-]){re.escape(key)} = ", f"{option} ", message)
        message = re.sub(rf"(?<![\w.-]){re.escape(key)}(?![\w])", option, message)
    return message


# ----------------------------------------------------------------------------------------------
# Commands.


def _print(*a: Any) -> None:
    print(*a, flush=True)


def apply_compile_cache(args: argparse.Namespace) -> Path | None:
    """JAX's persistent compilation cache for this command, set before its first compilation;
    returns the directory, or None when off.

    On for :data:`CACHED_COMMANDS` unless ``--no-compile-cache`` or ``EDAGAIT_COMPILE_CACHE=0``
    (then off altogether, even where ``JAX_COMPILATION_CACHE_DIR`` is set); in
    ``$JAX_COMPILATION_CACHE_DIR`` when set, else ``$XDG_CACHE_HOME/edagait_jax/jax``
    (:func:`edagait_jax.device.compile_cache_dir`). Left alone in a process that has already
    started JAX (``main()`` called from a program, whose JAX configuration is its own), and,
    with one line on stderr, where the directory cannot be written.
    """
    import os

    from edagait_jax import device

    if args.command not in CACHED_COMMANDS or device.initialized_platforms() != []:
        return None
    path = device.compile_cache_dir(enabled=not args.no_compile_cache)
    if path is None:  # off, also for a cache that JAX_COMPILATION_CACHE_DIR would turn on
        device.disable_compile_cache()
        return None
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not (existing.is_dir() and os.access(existing, os.W_OK | os.X_OK)):
        print(f"{PROG}: compilation cache off: {path} cannot be written", file=sys.stderr,
              flush=True)
        return None
    return device.enable_compile_cache(path)


def apply_process_numerics(cfg: RunConfig) -> None:
    """What must precede any device use: deterministic GPU kernels (eda.deterministic)."""
    if cfg.eda.deterministic:
        from edagait_jax.device import DeterminismError, enable_deterministic

        try:
            enable_deterministic()
        except DeterminismError as e:
            raise UsageError(str(e)) from None


def search_settings(cfg: RunConfig) -> str:
    """``pbilc, P=40, Q=20, alpha=0.01, sigma0=0.02``: only the settings the strategy takes
    (:data:`edagait_jax.eda.STRATEGY_INFO`; CMA-ES and the GA take no Q and no alpha)."""
    from edagait_jax.eda import STRATEGY_INFO

    e, takes = cfg.eda, STRATEGY_INFO[cfg.eda.strategy].kwargs
    parts = [e.strategy, f"P={e.population}"]
    if "num_selected" in takes:
        parts.append(f"Q={e.selected}")
    if "learning_rate" in takes:
        parts.append(f"alpha={e.learning_rate}")
    parts.append(f"sigma0={e.sigma0}")
    return ", ".join(parts)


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
    runs.make_strategy(cfg, prob)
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
    numerics = f", precision {prob.precision}" if prob.backend == "mjx" else ""
    (m,) = runs.evaluate_gaits(prob, decision[None])
    # The check's size is this command's (--check, else the default), the robot the gait's.
    n = default_check_robots() if args.check is None else args.check
    if n != cfg.objective.check_robots:
        try:
            cfg = cfg.with_overrides({"objective.check_robots": n})
        except ConfigError as e:
            raise UsageError(name_options(str(e), {"objective.check_robots": "--check"})) \
                from None
    check = None
    if cfg.objective.check_robots > 0:
        (check,) = runs.check_gaits(prob, decision[None], cfg.objective)
    if args.json:
        _print(json.dumps({"gait": "nominal" if args.nominal else str(args.gait),
                           "backend": prob.backend,
                           "precision": prob.precision if prob.backend == "mjx" else None,
                           "reference": list(prob.reference),
                           "metrics": m, "units": {k: runs.METRIC_UNITS[k][0] for k in m},
                           "robustness": check}, indent=2))
        return 0
    steps = cfg.gait.num_steps
    _print(f"{name} on the {prob.backend} backend{numerics} ({steps} step{'s' * (steps != 1)} "
           f"simulated, {cfg.objective.replay_steps} in the long replay):")
    for k, v in m.items():
        unit, meaning = runs.METRIC_UNITS[k]
        _print(f"  {k:<19} {v:>12.6g} {'-' if unit == '1' else unit:<6} {meaning}")
    if check is not None:
        from edagait_jax.runs.gaitfile import check_line

        _print(f"  robustness: {check_line(check)}")
    return 0


def _positive_number(text: str) -> float:
    v = _number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _video_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` -> ``(width, height)``; the range is the video module's to check."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x480, got {text!r}")
    return int(m.group(1)), int(m.group(2))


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
    from edagait_jax.runs import video

    decision, cfg, _, _ = _load_gait(args.gait)

    def started(viewer) -> None:
        _print(f"edagait: playing {args.gait} in the MuJoCo viewer ({args.steps} "
               f"step{'s' * (args.steps != 1)}, then "
               f"again from the start); close the window to stop")

    try:
        video.view_gait(cfg, decision, steps=args.steps, on_start=started)
    except video.VideoError as e:
        raise UsageError(f"{e}; `{PROG} render GAIT.json --video out.mp4` needs no display"
                         if isinstance(e, video.RenderUnavailable) else str(e)) from None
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


def _perturbations(items: list[str]):
    import difflib

    from edagait_jax import robots

    fields = robots.Perturbations.defaults()
    kw = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else \
                f"; fields: {', '.join(fields)}"
            raise UsageError(f"--set {item}: not a perturbation range{hint}")
        try:
            parts = [float(v) for v in value.split(",")]
        except ValueError:
            raise UsageError(f"--set {item}: not a number") from None
        pair = isinstance(fields[key], tuple)
        if len(parts) != (2 if pair else 1):
            raise UsageError(f"--set {item}: {key} takes {'low,high' if pair else 'one number'}")
        kw[key] = tuple(parts) if pair else parts[0]
    try:
        return robots.Perturbations(**kw)
    except ValueError as e:
        raise UsageError(f"--set: {e}") from None


def cmd_robustness(args: argparse.Namespace, argv: list[str]) -> int:

    import numpy as np

    from edagait_jax import robust

    ranges = _perturbations(args.set)
    if args.out is not None:
        out_path = Path(args.out)
        if out_path.suffix.lower() != ".png":
            raise UsageError(f"--out {out_path}: only PNG output is supported")
        check_out_file(out_path)  # before the replays: their results are not lost to it
        _require_viz()
    loaded = [_load_gait(g) for g in args.gait]
    cfg0 = loaded[0][1]
    for g, (_, cfg, _, _) in zip(args.gait, loaded, strict=True):
        if (cfg.spec, cfg.gait) != (cfg0.spec, cfg0.gait):
            raise UsageError(f"{g}: another robot or gait timing than {args.gait[0]}; run "
                             "robustness on gaits of one robot at a time")
    decisions = np.stack([d for d, _, _, _ in loaded])
    o = cfg0.objective
    t0 = time.perf_counter()
    out = robust.robustness(cfg0.spec, cfg0.gait, decisions, ranges, args.num, args.seed,
                            num_steps=args.steps, height_ratio=o.fall_height_ratio,
                            max_pitch=o.fall_pitch)
    wall = time.perf_counter() - t0
    rows = []
    for i, g in enumerate(args.gait):
        steps = out["steps_walked"][i]
        lo, hi = out["interval"][i]
        rows.append(dict(gait=str(g), success_rate=float(out["success_rate"][i]),
                         ci95=[float(lo), float(hi)], median_steps=float(np.median(steps)),
                         q10_steps=float(np.quantile(steps, 0.1)),
                         median_distance_m=float(np.median(out["distance"][i]))))
    # The results first, the figure after: a figure that cannot be written loses nothing.
    if args.json:
        _print(json.dumps(dict(num=args.num, seed=args.seed, steps=args.steps,
                               ranges=ranges.as_dict(), wall_s=wall, gaits=rows),
                          indent=2))
    else:
        _print(f"{args.num} perturbed robots (seed {args.seed}), {args.steps}-step replays, "
               f"{wall:.1f} s:")
        for r in rows:
            _print(f"  {r['gait']}: walks {r['success_rate']:.1%} (95 % CI {r['ci95'][0]:.1%} "
                   f"to {r['ci95'][1]:.1%}); steps walked median {r['median_steps']:.0f}, 10th "
                   f"percentile {r['q10_steps']:.0f}")
    if args.out:
        _robustness_figure(Path(args.out), rows, out, args)
        if not args.json:
            _print(f"edagait: wrote {args.out}")
    return 0


def _require_viz(what: str = "figures") -> None:
    """UsageError (one line naming the extra, status 2) where ``what`` needs the viz extra and
    it is not installed; called before the command's work starts."""
    from edagait_jax._extras import missing

    if why := missing(what):
        raise UsageError(why)


def _robustness_figure(path: Path, rows, out, args) -> None:
    import numpy as np

    from edagait_jax._extras import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    names = [Path(r["gait"]).parent.name or Path(r["gait"]).name for r in rows]
    rate = [r["success_rate"] for r in rows]
    err = np.array([[r["success_rate"] - r["ci95"][0], r["ci95"][1] - r["success_rate"]]
                    for r in rows]).T
    ax[0].bar(range(len(rows)), rate, yerr=err, capsize=4, color="C0")
    ax[0].set_xticks(range(len(rows)), names, rotation=15, fontsize=8)
    ax[0].set(ylim=(0, 1), ylabel=f"share walking {args.steps} steps",
              title=f"{args.num} perturbed robots, 95 % Wilson intervals")
    bins = np.arange(0, args.steps + 2) - 0.5
    for i, name in enumerate(names):
        ax[1].hist(out["steps_walked"][i], bins=bins, histtype="step", label=name, lw=1.3)
    ax[1].set(xlabel="steps walked before a fall", ylabel="robots", yscale="log",
              title="steps walked")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


COMMANDS = {"benchmark": cmd_benchmark, "robustness": cmd_robustness, "optimize": cmd_optimize,
            "resume": cmd_resume,
            "evaluate": cmd_evaluate, "sweep": cmd_sweep, "compare": cmd_compare,
            "render": cmd_render, "view": cmd_view}


#: What ``main`` returns when the reader of stdout left (``edagait ... | head``): the shell's
#: status of a process ended by SIGPIPE, quietly, as ``yes | head`` ends.
BROKEN_PIPE_STATUS = 141


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``edagait`` console script; returns the exit status.

    Nothing the user can cause ends in a traceback: a bad input or an output that cannot be
    written is one line ``edagait: error: ...`` and status 2, before the command's work starts
    (a file operation that fails later, e.g. on a full disk, is one line and status 2 too);
    Ctrl-C is one line and status 130; a closed pipe on stdout ends quietly with status 141.
    """
    try:
        status = _main(argv)
        if sys.stdout is not None:  # what is still buffered (a --help) fails here, not in
            sys.stdout.flush()      # Python's exit with "Exception ignored" and status 120
        return status
    except BrokenPipeError:  # `edagait ... | head`: the reader left; no traceback, no line
        try:  # Python's flush of stdout at exit would raise again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, AttributeError, ValueError):  # not a file (a program's own stdout)
            pass
        return BROKEN_PIPE_STATUS


def _main(argv: list[str] | None) -> int:
    """:func:`main` but for a closed pipe."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        command = args.command
        if args.command is None:  # bare `edagait`: a short usage, not the whole help
            print(f"{parser.format_usage().strip()}\n{PROG}: a command is needed, one of "
                  f"{', '.join(sorted(_commands(parser)))} (`{PROG} --help` tells more)",
                  file=sys.stderr, flush=True)
            return 2
        if sys.stdout is None:  # started with stdout closed (`edagait ... >&-`)
            raise UsageError("stdout is closed, so nothing could be printed; redirect it to a "
                             "file or to /dev/null instead")
        apply_compile_cache(args)  # before the command's first compilation
        with _interrupts_delivered(), _plain_warnings():
            return COMMANDS[args.command](args, argv)
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    except (UsageError, ConfigError) as e:
        _error_line(f"error: {_one_line(e)}")
        return 2
    except ImportError as e:  # a figure or a video without the viz extra: the line names it
        from edagait_jax._extras import ExtraMissing

        if not isinstance(e, ExtraMissing):
            raise
        _error_line(f"error: {_one_line(e)}")
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C: one line, no traceback, the shell's status 130
        driver = sys.modules.get("edagait_jax.runs.driver")
        if driver is not None and isinstance(e, driver.RunInterrupted):
            line = e.line(PROG)  # config.json records it; the progress bar is closed by now
        elif command in ("optimize", "resume"):
            line = f"interrupted (a run continues with `{PROG} resume RUN_DIR`)"
        else:
            line = "interrupted"
        _error_line(line)
        return 130
    except OSError as e:  # a file that could not be read or written after the checks
        if e.filename is None or isinstance(e, BrokenPipeError):
            raise
        _error_line(f"error: {_os_error(e)}")
        return 2


@contextlib.contextmanager
def _plain_warnings():
    """The package's own warnings (a corrupt checkpoint moved aside, an objective called on the
    host) as one line ``edagait: warning: ...`` on stderr, as the command line's other warnings
    read, instead of Python's ``FILE:LINE: Category: message`` and the source line under it.
    Other libraries' warnings keep Python's format."""
    import warnings

    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if not category.__module__.startswith("edagait_jax"):
            previous(message, category, filename, lineno, file, line)
            return
        _error_line(f"warning: {' '.join(str(message).split())}")

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


@contextlib.contextmanager
def _interrupts_delivered():
    """A Ctrl-C that lands where Python cannot raise it, in a callback whose exceptions are
    only reported (JAX's garbage-collection callback runs at any allocation), is raised again
    in the main thread a moment later, once it has left the callback, instead of ending as an
    "Exception ignored" traceback while the command goes on."""
    import threading

    previous = sys.unraisablehook
    timers: list[threading.Timer] = []

    def hook(unraisable) -> None:
        if unraisable.exc_type is not None and issubclass(unraisable.exc_type,
                                                          KeyboardInterrupt):
            # From another thread: raised from the callback itself, it would be lost again.
            timer = threading.Timer(0.005, _thread.interrupt_main)
            timer.daemon = True
            timer.start()
            timers.append(timer)
        else:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous
        for timer in timers:
            timer.cancel()


def exit_process(status: int) -> NoReturn:
    """Ends the process with ``status``, as the console script does with :func:`main`'s: after
    a Ctrl-C (130) at once, with stdout and stderr flushed but without Python's shutdown, in
    which JAX can crash with a segmentation fault when the interrupt came during an XLA
    compilation (jax 0.10)."""
    if status != 130:
        sys.exit(status)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, AttributeError, ValueError):
            stream.flush()
    os._exit(130)


def _error_line(text: str) -> None:
    """``edagait: TEXT`` on stderr; nothing where stderr itself is closed."""
    try:
        print(f"{PROG}: {text}", file=sys.stderr, flush=True)
    except (OSError, AttributeError):
        pass


def _os_error(e: OSError) -> str:
    """``runs/x/metrics.csv: No space left on device``: the path and what went wrong."""
    path = e.filename if e.filename2 is None else f"{e.filename} -> {e.filename2}"
    return f"{path}: {e.strerror or _one_line(e)}"


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    """The subcommand names of the parser."""
    return [name for a in parser._actions if isinstance(a, argparse._SubParsersAction)
            for name in a.choices]


if __name__ == "__main__":
    exit_process(main())
