"""Progress of the eager loop on a stream: a tqdm bar on a terminal (or in a notebook) where tqdm
is installed (the ``viz`` extra), a plain line every few seconds elsewhere (a file, a pipe, a CI
log, or a terminal without tqdm).

:class:`Progress` reports one generation at a time with the best cost, the mean sigma, the
recent evaluations per second, the time so far and an estimate of the time left;
:func:`edagait_jax.optimize.optimize` uses it (``progress=True``), and the sweep's
``SweepProgress`` (``runs/sweeps.py``) reports its programs with the same cadence and wording.
Re-exported by :mod:`edagait_jax.optimize`, where it used to live.
"""

from __future__ import annotations

import collections
import importlib.util
import math
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

__all__ = ["Progress"]


def _shows_bar(stream: TextIO) -> bool:
    """Whether ``stream`` shows a progress bar: a terminal, or a Jupyter kernel's stream (where
    tqdm draws a widget), and tqdm is installed; a file, a pipe or a CI log does not."""
    if importlib.util.find_spec("tqdm") is None:  # not a core dependency: plain lines then
        return False
    try:
        if stream.isatty():
            return True
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False
    return type(stream).__module__.startswith("ipykernel")


def _duration(seconds: float) -> str:
    """``"42 s"``, ``"3 min 05 s"``, ``"2 h 07 min"``."""
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _rate_text(rate: float) -> str:
    """``"455"``, ``"26900"``, ``"3.25"``: a rate without an exponent."""
    if not math.isfinite(rate):
        return "?"
    return f"{rate:.0f}" if rate >= 100 else f"{rate:.3g}"


class Progress:
    """Progress of the eager loop on a stream (stderr by default).

    On a terminal (or in a notebook) a tqdm bar where tqdm is installed; elsewhere (a file, a
    pipe, a CI log, ``nohup``, a terminal without tqdm) one plain line at most every
    ``interval_s`` seconds and every ``every`` generations, whichever is rarer, and one for the
    last generation::

        EDA: generation 37/200, best 0.4561, sigma 0.0185, 455 evals/s, 12 s, about 15 s left

    The rate shown is the recent one: over the last 10 generations on the bar, over the
    generations since the previous line in a log; the first generation of the call, whose time
    includes compilation, is left out as soon as a later one exists.

    Args:
      total: the planned number of generations.
      initial: generations already done (a resume).
      population_size: evaluations per generation.
      stream: where to write (default ``sys.stderr`` at construction).
      interval_s: least seconds between two plain lines.
      every: least generations between two plain lines (default ``ceil(total / 50)``).
      clock: seconds, monotonic (for tests).
      desc: the label of the bar and of each line.
    """

    WINDOW = 10  # generations over which the bar's rate is measured

    def __init__(self, total: int, initial: int, population_size: int, *,
                 stream: TextIO | None = None, interval_s: float = 5.0, every: int | None = None,
                 clock: Callable[[], float] = time.monotonic, desc: str = "EDA"):
        self.total, self.initial, self.population_size = total, initial, population_size
        self.stream = sys.stderr if stream is None else stream
        self.interval_s = interval_s
        self.every = max(1, math.ceil(total / 50)) if every is None else max(1, every)
        self.clock, self.desc = clock, desc
        self.lines = 0  # plain lines written
        start = (clock(), initial)  # (time, generations done)
        self._start = start
        self._recent: collections.deque = collections.deque(maxlen=self.WINDOW + 1)
        self._first: tuple[float, int] | None = None  # the end of the call's first generation
        self._line = start  # the mark of the previous plain line
        self._bar = None
        if _shows_bar(self.stream):
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=desc, unit="gen",
                             file=self.stream)

    def _rate(self, since: tuple[float, int], now: tuple[float, int]) -> float:
        """Generations per second between two marks, leaving out the call's first generation
        once a later one exists."""
        if self._first is not None and since[1] < self._first[1] < now[1]:
            since = self._first
        dt, dg = now[0] - since[0], now[1] - since[1]
        return dg / dt if dt > 0 and dg > 0 else float("nan")

    def summary(self, record: dict[str, Any]) -> tuple[dict[str, str], str]:
        """What the bar's postfix and a plain line say of ``record`` besides the generation,
        the rate and the time: ``({"best": ..., "sigma": ...}, "best 0.4561, sigma 0.0185")``.
        A subclass reporting other fields overrides this (the sweep's programs)."""
        best, sigma = record["best_so_far"], record["mean_sigma"]
        return ({"best": f"{best:.4g}", "sigma": f"{sigma:.3g}"},
                f"best {best:.4g}, sigma {sigma:.3g}")

    def update(self, record: dict[str, Any]) -> None:
        """Reports one finished generation (its metrics record: ``generation`` and what
        :meth:`summary` reads)."""
        now = (self.clock(), int(record["generation"]))
        if self._first is None:
            self._first = now
        self._recent.append(now)
        if self._bar is not None:
            rate = self._rate(self._recent[0] if len(self._recent) > 1 else self._start, now)
            self._bar.set_postfix(**self.summary(record)[0],
                                  evals_s=_rate_text(rate * self.population_size),
                                  refresh=False)
            self._bar.update(now[1] - self._bar.n)
            return
        last = now[1] >= self.total
        if not last and (now[0] - self._line[0] < self.interval_s
                         or now[1] - self._line[1] < self.every):
            return
        rate = self._rate(self._line, now)
        left = (self.total - now[1]) / rate if rate > 0 else float("nan")
        eta = "" if last else f", about {_duration(left)} left"
        self.stream.write(f"{self.desc}: generation {now[1]}/{self.total}, "
                          f"{self.summary(record)[1]}, "
                          f"{_rate_text(rate * self.population_size)} evals/s, "
                          f"{_duration(now[0] - self._start[0])}{eta}\n")
        self.stream.flush()
        self._line = now
        self.lines += 1

    def close(self) -> None:
        """Closes the bar (its last state stays on screen, the cursor on a new line)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
