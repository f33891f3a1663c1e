"""Progress on a stream: a tqdm bar on a terminal (or in a notebook) where tqdm is installed
(the ``viz`` extra), a plain line every few seconds elsewhere (a file, a pipe, a CI log, or a
terminal without tqdm).

Every long phase of a command reports through this module, with one cadence and one wording:

* :class:`Progress`, a loop counted in generations: the best cost, the mean sigma, the recent
  evaluations per second, the time so far and an estimate of the time left;
  :func:`edagait_jax.optimize.optimize` uses it (``progress=True``) and the sweep's programs
  report through a subclass of it (``SweepProgress``, :mod:`edagait_jax.runs.sweeps`);
* :class:`Phase`, any other long phase, a Progress counted in items (the replays of a
  robustness check: it is the ``on_progress(done, total)`` callback that the core's long
  functions take, :func:`edagait_jax.robust.check`, :func:`edagait_jax.robust.robustness`)
  or not counted at all (the figures, the video, building a problem), which says nothing for
  a phase shorter than its interval.

A report with a heartbeat (every Phase, the loop's and the sweep's in the command line) writes
a line at least every interval, also while the work itself reports nothing (a compilation).

The clock of every report is :func:`now` unless one is given.
"""

from __future__ import annotations

import collections
import contextlib
import importlib.util
import math
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

__all__ = ["Phase", "Progress", "now", "optional_phase"]


def now() -> float:
    """Seconds, monotonic: the clock of the reports that are given none (a test replaces it)."""
    return time.monotonic()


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

    With ``heartbeat``, a line comes at least every ``interval_s`` seconds (at least 1 s) plus
    a quarter of it where the work reports nothing for longer (a first generation that
    compiles, a step slower than the interval), and at least every 1.75 intervals where the
    work reports but its lines wait for a count of generations: a thread writes the line of
    :meth:`beat_text` (``EDA: generation 1/200 under way, 12 s``); on a terminal it redraws
    the bar's time. Where the work reports often, its own lines (with the best cost and the
    rate) come every interval and the heartbeat says nothing. :meth:`close` ends it.

    Args:
      total: the planned number of generations.
      initial: generations already done (a resume).
      population_size: evaluations per generation.
      stream: where to write (default ``sys.stderr`` at construction).
      interval_s: least seconds between two plain lines.
      every: least generations between two plain lines (default ``ceil(total / 50)``).
      clock: seconds, monotonic (default :func:`now`; for tests).
      desc: the label of the bar and of each line.
      heartbeat: a line at least every ``interval_s`` seconds, as above.
    """

    WINDOW = 10  # generations over which the bar's rate is measured
    #: What the bar counts, and what the rate of a line counts (per second).
    BAR_UNIT, RATE_UNIT = "gen", "evals"

    def __init__(self, total: int, initial: int, population_size: int, *,
                 stream: TextIO | None = None, interval_s: float = 5.0, every: int | None = None,
                 clock: Callable[[], float] | None = None, desc: str = "EDA",
                 heartbeat: bool = False):
        self.total, self.initial, self.population_size = total, initial, population_size
        self.stream = sys.stderr if stream is None else stream
        self.interval_s = interval_s
        self.every = max(1, math.ceil(total / 50)) if every is None else max(1, every)
        self.clock = now if clock is None else clock
        self.desc = desc
        self.lines = 0  # plain lines written
        self._lock = threading.Lock()  # one writer at a time: the work or the heartbeat
        self._restart(initial)
        self._bar = self._open_bar() if _shows_bar(self.stream) else None
        self._stop: threading.Event | None = None
        if heartbeat:
            self._stop = threading.Event()
            threading.Thread(target=self._beat, args=(self._stop,), daemon=True,
                             name=f"progress: {desc}").start()

    def _restart(self, initial: int) -> None:
        """The marks of a report that starts now with ``initial`` done."""
        start = (self.clock(), initial)  # (time, generations done)
        self._start = start
        self._done = initial
        self._recent: collections.deque = collections.deque(maxlen=self.WINDOW + 1)
        self._first: tuple[float, int] | None = None  # the end of the call's first generation
        self._line = start  # the mark of the previous counted line: rates start there
        self._said = start[0]  # the time of the previous line of any kind: cadence
        self._heard = start[0]  # the time of the work's previous report

    def _open_bar(self):
        from tqdm.auto import tqdm

        return tqdm(total=self.total, initial=self.initial, desc=self.desc, unit=self.BAR_UNIT,
                    file=self.stream)

    def _rate(self, since: tuple[float, int], mark: tuple[float, int]) -> float:
        """Generations per second between two marks, leaving out the call's first generation
        once a later one exists."""
        if self._first is not None and since[1] < self._first[1] < mark[1]:
            since = self._first
        dt, dg = mark[0] - since[0], mark[1] - since[1]
        return dg / dt if dt > 0 and dg > 0 else float("nan")

    def summary(self, record: dict[str, Any]) -> tuple[dict[str, str], str]:
        """What the bar's postfix and a plain line say of ``record`` besides the generation,
        the rate and the time: ``({"best": ..., "sigma": ...}, "best 0.4561, sigma 0.0185")``.
        A subclass reporting other fields overrides this (the sweep's programs)."""
        best, sigma = record["best_so_far"], record["mean_sigma"]
        return ({"best": f"{best:.4g}", "sigma": f"{sigma:.3g}"},
                f"best {best:.4g}, sigma {sigma:.3g}")

    def count(self, done: int) -> str:
        """How a plain line says how far it is: ``generation 37/200``."""
        return f"generation {done}/{self.total}"

    def beat_text(self, done: int, elapsed: float) -> str:
        """The heartbeat's line, ``done`` done so far: ``generation 38/200 under way, 12 s``."""
        return f"generation {min(done + 1, self.total)}/{self.total} under way, " \
               f"{_duration(elapsed)}"

    def says_last(self, elapsed: float) -> bool:
        """Whether the last generation, ``elapsed`` seconds into the report, gets its line
        whatever the interval (here: always)."""
        return True

    def update(self, record: dict[str, Any]) -> None:
        """Reports one finished generation (its metrics record: ``generation`` and what
        :meth:`summary` reads)."""
        with self._lock:
            self._update(record)

    def _update(self, record: dict[str, Any]) -> None:
        mark = (self.clock(), int(record["generation"]))
        self._done = mark[1]
        self._heard = mark[0]
        if self._first is None:
            self._first = mark
        self._recent.append(mark)
        if self._bar is not None:
            rate = self._rate(self._recent[0] if len(self._recent) > 1 else self._start, mark)
            self._bar.set_postfix(**self.summary(record)[0],
                                  **{f"{self.RATE_UNIT}_s":
                                     _rate_text(rate * self.population_size)},
                                  refresh=False)
            self._bar.update(mark[1] - self._bar.n)
            return
        last = mark[1] >= self.total
        if last and not self.says_last(mark[0] - self._start[0]):
            return
        if not last and (mark[0] - self._said < self.interval_s
                         or mark[1] - self._line[1] < self.every):
            return
        rate = self._rate(self._line, mark)
        left = (self.total - mark[1]) / rate if rate > 0 else float("nan")
        parts = [self.count(mark[1]), self.summary(record)[1],
                 f"{_rate_text(rate * self.population_size)} {self.RATE_UNIT}/s",
                 _duration(mark[0] - self._start[0])]
        if not last:
            parts.append(f"about {_duration(left)} left")
        self._write(", ".join(p for p in parts if p), mark[0])
        self._line = mark

    def _write(self, text: str, t: float) -> None:
        """One plain line ``DESC: TEXT`` at time ``t``."""
        self.stream.write(f"{self.desc}: {text}\n")
        self.stream.flush()
        self._said = t
        self.lines += 1

    def _beat(self, stop: threading.Event) -> None:
        """The heartbeat thread: :meth:`beat` every quarter interval (of at least 1 s) until
        ``stop``."""
        while not stop.wait(max(self.interval_s, 1.0) / 4):
            with self._lock:
                if stop.is_set() or not self.beat():
                    return

    def beat(self) -> bool:
        """One heartbeat (the thread's, holding the lock): a line where none came for an
        interval (of at least 1 s) and the work has reported nothing for half of one, or
        where none came for one and a half (the work reports, but its lines wait for a count
        of generations); on a terminal the bar redrawn. False where the stream closed under
        it (nothing more to say)."""
        try:
            t = self.clock()
            interval = max(self.interval_s, 1.0)
            if self._bar is not None:
                if t - self._start[0] >= self.interval_s:  # a Phase's bar shows then
                    self._bar.refresh()
            elif (t - self._said >= interval and t - self._heard >= interval / 2
                  or t - self._said >= 1.5 * interval):
                self._write(self.beat_text(self._done, t - self._start[0]), t)
        except (OSError, ValueError):
            return False
        return True

    def close(self) -> None:
        """Ends the heartbeat and closes the bar (its last state stays on screen, the cursor
        on a new line)."""
        with self._lock:
            if self._stop is not None:
                self._stop.set()
                self._stop = None
            if self._bar is not None:
                self._bar.close()
                self._bar = None


class Phase(Progress):
    """A long phase other than the generations, counted in ``unit`` (``"replays"``) or not
    counted at all, with the stream, cadence and heartbeat of :class:`Progress`; a context
    manager (:meth:`close` at the end). Called as ``phase(done, total)``, it is the
    ``on_progress`` callback that the core's long functions take (they call it with 0 as they
    start and again as they go; a new ``total`` starts the count again)::

        with Phase("robustness check", "replays") as report:
            robust.check(spec, gait, decisions, on_progress=report)

    In a log: a line at least every ``interval_s`` seconds (plus a quarter of it where the
    work reports nothing meanwhile), from the callback or the heartbeat::

        robustness check: 320/800 replays, 13.1 replays/s, 25 s, about 37 s left
        figures: 12 s                                    (a phase without a count)

    and one when the last item is done where the phase has run ``interval_s`` seconds or
    written a line by then: a phase that ends within ``interval_s`` says nothing. On a terminal
    a tqdm bar that shows once the phase has run ``interval_s`` seconds (none for a short
    phase). ``heartbeat=False`` leaves the lines to the callback alone (for tests).
    """

    def __init__(self, desc: str, unit: str = "items", *, stream: TextIO | None = None,
                 interval_s: float = 5.0, clock: Callable[[], float] | None = None,
                 heartbeat: bool = True):
        self.BAR_UNIT = self.RATE_UNIT = unit
        self.counted = False  # whether the work has reported a count yet
        super().__init__(0, 0, 1, stream=stream, interval_s=interval_s, every=1, clock=clock,
                         desc=desc, heartbeat=heartbeat)

    def _open_bar(self):
        from tqdm.auto import tqdm

        return tqdm(total=None, desc=self.desc, unit=self.BAR_UNIT, file=self.stream,
                    delay=self.interval_s)

    def summary(self, record: dict[str, Any]) -> tuple[dict[str, str], str]:
        return {}, ""

    def count(self, done: int) -> str:
        return f"{done}/{self.total} {self.RATE_UNIT}"

    def beat_text(self, done: int, elapsed: float) -> str:
        if not self.counted:
            return _duration(elapsed)
        return f"{self.count(done)}, {_duration(elapsed)}"

    def says_last(self, elapsed: float) -> bool:
        return self.lines > 0 or elapsed >= self.interval_s

    def __call__(self, done: int, total: int) -> None:
        """Reports ``done`` of ``total`` items done."""
        with self._lock:
            if not self.counted or total != self.total:  # a count starts: the phase's time
                self.total, self.counted = total, True  # and its last line stand
                self._done, self._first = 0, None
                self._recent.clear()
                self._line = (self.clock(), 0)
                if self._bar is not None:
                    self._bar.reset(total=total)
            self._update({"generation": done})

    def __enter__(self) -> Phase:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def optional_phase(stream: TextIO | None, desc: str, unit: str = "items", *,
                   interval_s: float = 5.0):
    """A :class:`Phase` on ``stream``, or where ``stream`` is None a context that reports
    nothing (and gives None for the callback)."""
    if stream is None:
        return contextlib.nullcontext()
    return Phase(desc, unit, stream=stream, interval_s=interval_s)
