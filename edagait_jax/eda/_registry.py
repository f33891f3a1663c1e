"""The strategy registry: each strategy's factory and the facts callers need about it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from edagait_jax.eda._base import Strategy
from edagait_jax.eda._emna import emna
from edagait_jax.eda._evosax import _cma_es, _ga
from edagait_jax.eda._pbilc import pbilc
from edagait_jax.eda._umda import umda

__all__ = ["STRATEGIES", "STRATEGY_INFO", "StrategyInfo", "ignored_kwargs", "make_strategy"]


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

# The keywords some strategies take and others do not: make_strategy refuses one given to a
# strategy that does not take it (any other keyword goes to the factory, which refuses a wrong
# one with a TypeError, or for CMA-ES and the GA to evosax's constructor).
_SHARED_KWARGS = frozenset(_GAUSSIAN_KWARGS) | {"mean_optimizer", "rel_min_std", "jitter"}


def ignored_kwargs(name: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """The keywords of ``kwargs`` that strategy ``name`` has no parameter for: those of the
    shared set (``num_selected``, ``learning_rate``, ``lower``, ``upper``, ``min_std``,
    ``mean_optimizer``, ``rel_min_std``, ``jitter``) missing from its
    :attr:`StrategyInfo.kwargs`; a keyword given as None counts as not given."""
    takes = STRATEGY_INFO[name].kwargs
    return {k: v for k, v in kwargs.items()
            if k in _SHARED_KWARGS and k not in takes and v is not None}


def make_strategy(name: str, **kwargs: Any) -> Strategy:
    """Builds a registered strategy by name.

    Args:
      name: a key of :data:`STRATEGIES` (``pbilc``, ``umda``, ``emna``, ``cma_es``, ``ga``).
      **kwargs: passed to the factory (``num_dims``, ``population_size``, ...); a keyword of the
        shared set that the strategy does not take is left out when it is None.

    Returns:
      The :class:`Strategy`.

    Raises:
      ValueError: on an unknown name, and on a keyword of the shared set that the strategy does
        not take (:attr:`StrategyInfo.kwargs`: CMA-ES and the GA have no ``num_selected``,
        ``learning_rate`` or ``min_std``), in one line naming each, instead of dropping it.
    """
    if name not in STRATEGY_INFO:
        raise ValueError(f"name must be one of {sorted(STRATEGY_INFO)}, got {name!r}")
    ignored = ignored_kwargs(name, kwargs)
    if ignored:
        given = ", ".join(f"{k}={v!r}" for k, v in ignored.items())
        such = "such parameter" if len(ignored) == 1 else "such parameters"
        raise ValueError(f"{name} ignores {given} (it has no {such}); leave "
                         f"{'it' if len(ignored) == 1 else 'them'} out")
    takes = STRATEGY_INFO[name].kwargs
    kwargs = {k: v for k, v in kwargs.items() if k in takes or k not in _SHARED_KWARGS}
    return STRATEGY_INFO[name].factory(**kwargs)
