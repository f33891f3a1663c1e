"""The ``edagait`` parser: the value types of its options, one ``_add_<command>`` per
subcommand, the option groups several commands share, and the config key of each named search
option (:data:`FLAG_KEYS`). Building it imports nothing heavy; :mod:`edagait_jax.cli.commands`
runs what it parses.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from edagait_jax.config import PRESETS, STRATEGY_NAMES
from edagait_jax.sim import backends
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
    _add_transfer(sub)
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
                        "knee; robust: for a real robot, CMA-ES over perturbed robots, 300 "
                        "generations, 7 to 11 minutes on 2 cores; every preset runs native "
                        "MuJoCo on the host's threads, on a GPU machine too, where 40 gaits a "
                        "generation are latency on the card: docs/gpu.md)")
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
        epilog="examples:\n  edagait resume runs/paper --generations 300\n"
               "  edagait resume runs/paper --check 1000   # the same search, a larger check\n",
    )
    r.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by optimize")
    r.add_argument("--generations", type=_positive_int, default=None,
                   help="total generations (default: the saved config's)")
    _check_options(r, "the saved config's; the search is the same whatever N")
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
    e.add_argument("--backend", choices=backends.names(), default="mujoco",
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
                   help="seed of the perturbation draws (default 12345; robust runs train on "
                        "robust_seed 0)")
    q.add_argument("--as-check", action="store_true",
                   help="the robots of a run's robustness check instead of this command's own "
                        "draw: a gait gets what `optimize --check N` reported with --num N and "
                        "check seed --seed (the default ranges only: no --set)")
    q.add_argument("--steps", type=_positive_int, default=100, help="steps of each replay")
    q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a perturbation range, e.g. mass=0.2, friction=0.4,1.0, slope_deg=5 "
                        "(repeatable; settings of edagait_jax.robots.Perturbations)")
    q.add_argument("--out", metavar="FILE.png", default=None,
                   help="also draw the success rates and the steps walked (needs the viz "
                        "extra)")
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _add_transfer(sub) -> None:
    t = sub.add_parser(
        "transfer", formatter_class=_Formatter,
        help="replay gait files in a second physics engine (Drake) beside MuJoCo",
        description="Replay each GAIT.json for --steps steps in native MuJoCo and in Drake (the "
                    "robot built from the same compiled MuJoCo model, the same servo, targets "
                    "and fall test; compliant point contact matched to MuJoCo's: "
                    "docs/transfer.md) and print the steps walked and the distance of each. "
                    "--grid replays over contact stiffness x friction x time step; --robots N "
                    "on the robustness check's N robots, the share that walks in each engine. "
                    "Needs the drake extra: pip install 'edagait_jax[drake]'.",
        epilog="examples:\n  edagait transfer runs/paper/best_gait.json --stiffness-scale 1 4\n"
               "  edagait transfer runs/paper/best_gait.json --robots 50\n",
    )
    t.add_argument("gait", metavar="GAIT.json", nargs="+", help="gait files written by optimize")
    t.add_argument("--engine", choices=["drake"], default="drake", help="the second engine")
    t.add_argument("--steps", type=_positive_int, default=100, help="steps of each replay")
    t.add_argument("--stiffness-scale", type=_positive_number, nargs="+", default=[1.0],
                   metavar="S", help="Drake replays at the matched contact stiffness times each S")
    mode = t.add_mutually_exclusive_group()
    mode.add_argument("--grid", action="store_true",
                      help="replay over stiffness 0.25x, 1x, 4x of the matched one, friction "
                           "the model's and 0.5, time step the model's and half of it")
    mode.add_argument("--robots", type=_positive_int, default=None, metavar="N",
                      help="replay on the robustness check's N robots in both engines and "
                           "compare the shares that walk (95 %% Wilson intervals)")
    t.add_argument("--seed", type=int, default=None,
                   help="with --robots: the check seed of their draw (default: the file's "
                        "check.seed, 12345)")
    t.add_argument("--json", action="store_true", help="print JSON instead of a table")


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
                    "each solver setting. (Same as experiments/bench/bench_throughput.py.)",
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
    add("--backend", choices=backends.names(), default=None,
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
             "native MuJoCo, or MJX with batched models; robust.risk picks mean, "
             "cvar, worst, or exact: the exact model's cost among gaits feasible on all K); "
             "0: the exact model (paper: 0)")
    add("--min-robustness", type=_open_share, default=None, metavar="R",
        help="hand over the cheapest gait the run can certify walks on at least a share R of "
             "perturbed robots (0 < R < 1, e.g. 0.95): a would-be best gait must walk the long "
             "replay and then reach a one-sided 95 %% lower confidence bound >= R on fresh "
             "robots of its own, tested sequentially (confirm.min_robustness; paper: off)")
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


def _check_options(g, default: str = "200") -> None:
    """The robustness check of the gait handed over (optimize, resume, sweep, evaluate);
    ``default`` says what applies without the option, as the help shows it."""
    g.add_argument("--check", type=_integer, default=None, metavar="N",
                   help="robustness check of the gait handed over: the share of N fresh "
                        "perturbed robots it walks 100 steps on (check.robots; "
                        f"default {default}; 0 = off)")
    g.add_argument("--no-check", action="store_const", const=0, dest="check",
                   help="no robustness check (the same as --check 0)")

# ----------------------------------------------------------------------------------------------
# Config from arguments.

FLAG_KEYS = {
    "generations": "eda.generations", "population": "eda.population", "selected": "eda.selected",
    "learning_rate": "eda.learning_rate", "sigma0": "eda.sigma0", "beta_f": "objective.beta_f",
    "seed": "eda.seed", "backend": "eda.backend", "strategy": "eda.strategy",
    "checkpoint_every": "eda.checkpoint_every", "precision": "eda.precision",
    "deterministic": "eda.deterministic", "robust": "robust.models",
    "check": "check.robots", "min_robustness": "confirm.min_robustness",
}
#: The option a user types for each config key that has one (``eda.population`` ->
#: ``--population``), so that errors name what was typed.
KEY_OPTIONS = {key: "--" + name.replace("_", "-") for name, key in FLAG_KEYS.items()}
