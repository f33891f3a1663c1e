"""edagait_jax: biped gait optimization with an Estimation of Distribution Algorithm, in JAX.

After L. Hu, C. Zhou, Z. Sun, "Biped Gait Optimization Using Estimation of Distribution
Algorithm": PBILc (eqs. 13-14) over the joint angles at the key poses of a 7-link planar biped
(Robo-Erectus), whose gaits are simulated in parallel with MJX (``vmap`` over ``lax.scan``) or
native MuJoCo (``mujoco.rollout`` threads) and scored by eq. 12 under the constraints of
eqs. 4-11.

Public API::

    from edagait_jax import BipedProblem, pbilc, optimize
    problem = BipedProblem()                       # backend "auto": native on CPU, MJX on GPU
    eda = pbilc(num_dims=18, population_size=40, num_selected=20, learning_rate=0.01,
                lower=problem.lower, upper=problem.upper)
"""

__version__ = "0.2.0"

import contextlib as _contextlib
import io as _io

import _edagait_guard  # standard library only: the Ctrl-C guard of the imports below

with _edagait_guard.package_imports():  # acts only in `python -m edagait_jax.cli`
    from edagait_jax import _mujoco_gl

    with _contextlib.redirect_stdout(_io.StringIO()):  # mujoco.mjx prints "Failed to import
        _mujoco_gl.drop_invalid()  # warp"; first: a MUJOCO_GL that mujoco refuses stops it
        import mujoco.mjx as _mjx  # noqa: F401

    from edagait_jax.biped.gait import DECISION_NAMES, GaitConfig, nominal_decision
    from edagait_jax.biped.model import build_mjcf, load_model
    from edagait_jax.biped.spec import BipedSpec
    from edagait_jax.eda import STRATEGIES, emna, make_strategy, pbilc, umda
    from edagait_jax.loop import make_step, run_scan
    from edagait_jax.objective.cost import ObjectiveConfig
    from edagait_jax.optimize import OptimizeResult, optimize, resume
    from edagait_jax.problem import BipedProblem
    from edagait_jax.search import search_objective
    from edagait_jax.sections import CheckConfig, ConfirmConfig, RobustConfig
    from edagait_jax.sim.trajectory import Samples, Trajectory

__all__ = [
    "DECISION_NAMES",
    "STRATEGIES",
    "BipedProblem",
    "BipedSpec",
    "CheckConfig",
    "ConfirmConfig",
    "GaitConfig",
    "ObjectiveConfig",
    "OptimizeResult",
    "RobustConfig",
    "Samples",
    "Trajectory",
    "__version__",
    "build_mjcf",
    "emna",
    "load_model",
    "make_step",
    "make_strategy",
    "nominal_decision",
    "optimize",
    "pbilc",
    "resume",
    "run_scan",
    "search_objective",
    "umda",
]
