"""The config of a command line: the preset, then the named options (:data:`FLAG_KEYS`),
then ``--set``; errors name the options typed, not their config keys. Also what a command sets
up before its first JAX computation (the compilation cache, deterministic kernels) and the
perturbation ranges of ``robustness --set``.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path
from typing import Any

from edagait_jax.cli.parser import CACHED_COMMANDS, FLAG_KEYS, KEY_OPTIONS, PROG, UsageError
from edagait_jax.config import ConfigError, RunConfig, preset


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
    ``check.robots``'s default, 200."""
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
    if "check.robots" not in flags and "EDAGAIT_CHECK_ROBOTS" in os.environ:
        flags["check.robots"] = default_check_robots()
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

def perturbation_ranges(items: list[str]):
    """The :class:`~edagait_jax.robots.Perturbations` of ``robustness --set KEY=VALUE`` items
    (defaults for the rest); a usage error names the item and the close field names."""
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
