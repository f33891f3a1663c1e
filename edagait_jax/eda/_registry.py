"""The strategy registry: each strategy's factory and the facts callers need about it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from edagait_jax.eda._base import Strategy
from edagait_jax.eda._emna import emna
from edagait_jax.eda._evosax import _cma_es, _ga
from edagait_jax.eda._pbilc import pbilc
from edagait_jax.eda._umda import umda

__all__ = ["STRATEGIES", "STRATEGY_INFO", "StrategyInfo", "make_strategy"]


class StrategyInfo(NamedTuple):
    """What a caller may rely on for one registered strategy.

    Attributes:
      factory: ``factory(num_dims, population_size, **kwargs) -> Strategy``.
      kwargs: the keyword arguments the factory accepts besides ``num_dims`` and
        ``population_size``.
      traced_alpha: the learning rate alpha is a traced value in the state, set by
        ``init(..., learning_rate=alpha)``, so runs vmap over learning rates without a recompile.
      vmappable: runs vmap (``jax.vmap`` over keys of ask/tell or of a whole ``run_scan``), so
        many seeds share one loop and one batched evaluation.
      description: one line for help texts.
    """

    factory: Callable[..., Strategy]
    kwargs: tuple[str, ...]
    traced_alpha: bool
    vmappable: bool
    description: str


_GAUSSIAN_KWARGS = ("num_selected", "learning_rate", "lower", "upper", "min_std")

STRATEGY_INFO: dict[str, StrategyInfo] = {
    "pbilc": StrategyInfo(
        pbilc, (*_GAUSSIAN_KWARGS, "mean_optimizer", "rel_min_std"), True, True,
        "PBILc, eqs. 13-14 of the paper (alpha traced unless it is a schedule)"),
    "umda": StrategyInfo(
        umda, (*_GAUSSIAN_KWARGS, "rel_min_std"), True, True,
        "UMDA-c: mean and std of the Q best, smoothed by alpha"),
    "emna": StrategyInfo(
        emna, (*_GAUSSIAN_KWARGS, "jitter"), True, True,
        "EMNA-global: mean and full covariance of the Q best, smoothed by alpha"),
    "cma_es": StrategyInfo(
        _cma_es, ("lower", "upper"), False, True,
        "evosax CMA-ES (other keywords go to evosax's constructor; no alpha)"),
    "ga": StrategyInfo(
        _ga, ("lower", "upper"), False, True,
        "evosax SimpleGA (other keywords go to evosax's constructor; no alpha)"),
}

STRATEGIES: dict[str, Callable[..., Strategy]] = {
    name: info.factory for name, info in STRATEGY_INFO.items()
}
"""Name -> factory (``pbilc``, ``umda``, ``emna``, ``cma_es``, ``ga``), for callers that only
build strategies; derived from :data:`STRATEGY_INFO`."""

# The keywords a run configuration passes to whichever strategy it names; make_strategy drops
# those a strategy does not accept (any other keyword goes through, and a wrong one raises).
_SHARED_KWARGS = frozenset(_GAUSSIAN_KWARGS) | {"rel_min_std"}


def make_strategy(name: str, **kwargs: Any) -> Strategy:
    """Builds a registered strategy by name.

    Args:
      name: a key of :data:`STRATEGIES` (``pbilc``, ``umda``, ``emna``, ``cma_es``, ``ga``).
      **kwargs: passed to the factory (``num_dims``, ``population_size``, ...). The shared
        configuration keywords (``num_selected``, ``learning_rate``, ``lower``, ``upper``,
        ``min_std``, ``rel_min_std``) that the strategy does not accept
        (:attr:`StrategyInfo.kwargs`) are dropped; any other keyword is passed on.

    Returns:
      The :class:`Strategy`.
    """
    if name not in STRATEGY_INFO:
        raise ValueError(f"name must be one of {sorted(STRATEGY_INFO)}, got {name!r}")
    info = STRATEGY_INFO[name]
    kwargs = {k: v for k, v in kwargs.items() if k in info.kwargs or k not in _SHARED_KWARGS}
    return info.factory(**kwargs)
