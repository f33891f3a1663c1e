"""Estimation of Distribution Algorithms: PBILc (eqs. 13-14) and relatives.

Every strategy here follows one surface, in the manner of optax and evosax: a factory closes over
the static sizes (``num_dims`` D, ``population_size`` P, ``num_selected`` Q) and returns a
:class:`Strategy` of pure functions::

    eda = pbilc(num_dims=D, population_size=40, num_selected=20, learning_rate=0.01)
    state = eda.init(key_init, mean, std)              # mean [D], std [D] or scalar
    population, state = eda.ask(key_ask, state)        # population [P, D]
    state = eda.tell(state, population, fitness)       # fitness [P], a cost to minimize

Typed as optax types its transformations: ``Strategy[S]`` holds an :class:`InitFn`, an
:class:`AskFn` and a :class:`TellFn` of one state type ``S``; every state is a
:class:`StrategyState` (``mean [D]``, ``std [D]``, ``generation``, ``best_solution [D]``,
``best_fitness``), which the loop, the sweeps and the run files rely on and nothing more.

Fitness is a cost: lower is better. A NaN or +-inf cost marks a failed individual: it ranks after
every finite one and never enters the update of the mean or the standard deviation. A generation
with no finite cost leaves the distribution unchanged; only ``generation`` advances.

PBILc (Sebag & Ducoulombier, 1998), as used by Hu, Zhou & Sun, "Biped Gait Optimization Using
Estimation of Distribution Algorithm":

* eq. 13: ``mu_i <- (1 - alpha) mu_i + alpha (x_best,i + x_2ndbest,i - x_worst,i)``
* eq. 14: ``sigma_i <- (1 - alpha) sigma_i + alpha sqrt((1/Q) sum_{j<=Q} (x^j_i - xbar_i)^2)``

Each equation is one function (:mod:`edagait_jax.eda._pbilc`): :func:`pbilc_target` and
:func:`pbilc_update_mean` (eq. 13), :func:`pbilc_update_std` (eq. 14); ``pbilc(...).tell``
composes them.

Relatives behind the same surface: :func:`umda` (UMDA-c), :func:`emna` (EMNA-global) and
:func:`evosax_strategy` (an adapter for evosax's CMA-ES and SimpleGA), listed in
:data:`STRATEGY_INFO` (each with its :class:`StrategyInfo`: accepted keywords, whether alpha is
traced, whether runs vmap) and built by name with :func:`make_strategy`.

Modules: ``_base`` (the shared surface and helpers), ``_pbilc``, ``_umda``, ``_emna``,
``_evosax``, ``_registry``. Import from :mod:`edagait_jax.eda` itself, not from them.

No I/O happens here; the loop lives in :mod:`edagait_jax.optimize`, its progress bars in
:mod:`edagait_jax.progress` and its checkpoints in :mod:`edagait_jax.checkpoint`.
"""

from edagait_jax.eda._base import (
    REL_MIN_STD,
    AskFn,
    EDAState,
    InitFn,
    Strategy,
    StrategyState,
    TellFn,
    rank,
)
from edagait_jax.eda._emna import EMNAState, emna
from edagait_jax.eda._evosax import EvosaxState, evosax_strategy
from edagait_jax.eda._pbilc import pbilc, pbilc_target, pbilc_update_mean, pbilc_update_std
from edagait_jax.eda._registry import (
    STRATEGIES,
    STRATEGY_INFO,
    StrategyInfo,
    ignored_kwargs,
    make_strategy,
)
from edagait_jax.eda._umda import umda

__all__ = [
    "REL_MIN_STD",
    "STRATEGIES",
    "STRATEGY_INFO",
    "AskFn",
    "EDAState",
    "EMNAState",
    "EvosaxState",
    "InitFn",
    "Strategy",
    "StrategyInfo",
    "StrategyState",
    "TellFn",
    "emna",
    "evosax_strategy",
    "ignored_kwargs",
    "make_strategy",
    "pbilc",
    "pbilc_target",
    "pbilc_update_mean",
    "pbilc_update_std",
    "rank",
    "umda",
]
