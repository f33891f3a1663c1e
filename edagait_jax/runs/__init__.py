"""Run directories: writing and reading what one optimization run leaves behind.

Layout of ``RUN_DIR`` (see docs/cli.md)::

    config.json          every setting, package version, backend, device, normalization reference
    metrics.csv          one row per generation
    distribution.csv     mean and std of every decision dimension before each generation
    checkpoints/<gen>/   orbax checkpoints of the complete EDA state (edagait_jax.checkpoint)
    model.xml            the exact MJCF the gaits were simulated on
    best_gait.json       the best gait: key poses, one cycle of servo targets, initial state
    figures/*.png        fig4 (q1 distribution), fig5 (torque), fig6 (ZMP), sticks, convergence
    figures/gait.mp4     the gait rendered by MuJoCo (gait.gif where mp4 cannot be written)

The application layer: ``files`` (names, the output folder, config.json, the CSVs), ``build``
(problem, strategy and host objective from a config), ``gaitfile`` (best_gait.json),
``driver`` (one run, start to finish), ``sweeps`` (many runs and their table), ``compare``
(several runs side by side) and ``video`` (MuJoCo-rendered videos, the interactive viewer).
The numerical core (problem, eda, optimize) never imports this package; the CLI and the
experiments do.
"""


from edagait_jax.runs.build import (  # noqa: F401
    check_gaits,
    check_robust,
    evaluate_gaits,
    host_objective,
    long_replay,
    make_problem,
    strategy_from_config,
)
from edagait_jax.runs.driver import RunSummary, run_optimization  # noqa: F401
from edagait_jax.runs.files import *  # noqa: F401,F403
from edagait_jax.runs.files import _read_json, _write_json  # noqa: F401
from edagait_jax.runs.gaitfile import gait_document, load_gait, one_cycle, write_gait  # noqa: F401
