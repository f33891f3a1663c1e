"""Progress of the long phases (edagait_jax.progress), with a fake clock and a captured
stream (no timed test): a counted :class:`~edagait_jax.progress.Phase` writes a line at most
every interval and one at its end, a short phase says nothing, the heartbeat speaks for a phase
whose work reports nothing (a compilation, a figure).
"""

from __future__ import annotations

import io

import pytest

from edagait_jax import progress
from edagait_jax.progress import Phase, Progress


class _Clock:
    """A clock that moves only when told, or by ``step`` at every reading."""

    def __init__(self, step: float = 0.0):
        self.t, self.step = 0.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def test_a_counted_phase_says_where_it_is_at_most_every_interval():
    """800 replays in chunks of 64, one chunk every 4.7 s: a line each time 5 s have passed
    (every second chunk), the count, the rate, the time and what is left, and one at the end;
    the line for 0 done never comes."""
    clock, out = _Clock(), io.StringIO()
    with Phase("robustness check", "replays", stream=out, clock=clock, heartbeat=False) as ph:
        ph(0, 800)
        for k in range(1, 14):
            clock.t += 4.7
            ph(min(800, 64 * k), 800)
    lines = out.getvalue().splitlines()
    assert [line.split()[2] for line in lines] == [f"{n}/800" for n in (128, 256, 384, 512,
                                                                         640, 768, 800)]
    assert lines[0] == "robustness check: 128/800 replays, 13.6 replays/s, 9 s, about 49 s left"
    assert lines[-1].startswith("robustness check: 800/800 replays, ") and "left" not in lines[-1]
    assert ph.lines == 7


def test_a_short_phase_says_nothing():
    """A phase done within its interval writes no line, counted or not."""
    clock, out = _Clock(), io.StringIO()
    with Phase("quick", "replays", stream=out, clock=clock, heartbeat=False) as ph:
        ph(0, 8)
        clock.t += 4.9
        ph(8, 8)
        ph.beat()
    assert out.getvalue() == ""


def test_the_heartbeat_speaks_for_a_phase_whose_work_reports_nothing():
    """A phase without a count (the figures): a heartbeat writes its time once an interval has
    passed without a line; a counted phase's heartbeat says the count; the loop's heartbeat
    names the generation under way (a first generation that compiles)."""
    clock, out = _Clock(), io.StringIO()
    ph = Phase("figures", stream=out, clock=clock, heartbeat=False)
    for dt in (3.0, 3.0, 3.0, 6.0):
        clock.t += dt
        ph.beat()
    ph.close()
    assert out.getvalue().splitlines() == ["figures: 6 s", "figures: 15 s"]

    clock, out = _Clock(), io.StringIO()
    ph = Phase("robustness check", "replays", stream=out, clock=clock, heartbeat=False)
    ph(0, 200)
    clock.t += 4.0
    ph(64, 200)
    clock.t += 6.0
    ph.beat()
    ph.close()
    assert out.getvalue().splitlines() == ["robustness check: 64/200 replays, 10 s"]

    clock, out = _Clock(), io.StringIO()
    bar = Progress(200, 0, 40, stream=out, clock=clock)
    clock.t += 12.0
    bar.beat()
    bar.close()
    assert out.getvalue() == "EDA: generation 1/200 under way, 12 s\n"


def test_the_heartbeat_leaves_the_lines_to_work_that_reports():
    """Generations every 0.5 s and a heartbeat between them: the lines are the loop's own
    (best cost, rate), one every 5 s, and the heartbeat writes none; where the lines wait for
    a count of generations (one every 20 here, each taking 0.5 s), the heartbeat speaks after
    1.5 intervals without a line."""
    clock, out = _Clock(), io.StringIO()
    bar = Progress(200, 0, 40, stream=out, clock=clock, every=1)
    for g in range(1, 41):
        clock.t += 0.5
        bar.update({"generation": g, "best_so_far": 0.5, "mean_sigma": 0.02})
        if g % 2 == 0:  # the heartbeat wakes between the reports
            bar.beat()
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 4 and all("best 0.5" in ln for ln in lines), lines  # at 5, ..., 20 s

    clock, out = _Clock(), io.StringIO()
    bar = Progress(200, 0, 40, stream=out, clock=clock, every=20)
    for g in range(1, 17):  # 8 s, no count of 20 reached
        clock.t += 0.5
        bar.update({"generation": g, "best_so_far": 0.5, "mean_sigma": 0.02})
        bar.beat()
    bar.close()
    assert out.getvalue().splitlines() == ["EDA: generation 16/200 under way, 8 s"]  # at 7.5 s


# ----------------------------------------------------------------------------------------------
# Every long phase of the commands reports through Phase.

SMALL = ["--backend", "mujoco", "--generations", "2", "--population", "8", "--check", "3",
         "--set", "gait.num_steps=1"]


@pytest.fixture
def phases(monkeypatch):
    """Every :class:`Phase` a command opens, recorded with the counts its work reported (no
    heartbeat, so what is recorded is what the work itself said)."""
    seen: list = []

    class Recording(Phase):
        def __init__(self, desc, unit="items", **kw):
            super().__init__(desc, unit, **{**kw, "heartbeat": False})
            self.calls: list[tuple[int, int]] = []
            seen.append(self)

        def __call__(self, done: int, total: int) -> None:
            self.calls.append((done, total))
            super().__call__(done, total)

    monkeypatch.setattr(progress, "Phase", Recording)
    return seen


def _counted(phase) -> bool:
    """Reported from 0 to its total, in order."""
    done = [d for d, _ in phase.calls]
    return (bool(phase.calls) and done[0] == 0 and done == sorted(done)
            and phase.calls[-1][0] == phase.calls[-1][1] > 0)


def test_the_long_phases_of_optimize_sweep_and_robustness_report_through_phase(phases,
                                                                               tmp_path,
                                                                               capsys):
    """optimize's steps after the loop (long replay, robustness check, figures), a sweep's
    long replays and robustness check, and the robustness
    command's replays each open a Phase (the code that writes a line at least every 5 s, or a
    bar on a terminal), and the counted ones are fed their count from 0 to the end by the
    replays themselves."""
    from edagait_jax.cli import main

    run = tmp_path / "run"
    assert main(["optimize", *SMALL, "--selected", "4", "--no-video", "--out", str(run)]) == 0
    assert [p.desc for p in phases] == ["long replay", "robustness check", "figures"]
    assert _counted(phases[1]) and phases[1].calls[-1][1] == 3  # 3 robots, one gait
    phases.clear()
    assert main(["sweep", *SMALL, "--seeds", "0,1", "--learning-rates", "0.05",
                 "--out", str(tmp_path / "sweep")]) == 0
    assert [p.desc for p in phases] == ["long replays", "robustness check"]
    assert _counted(phases[1]) and phases[1].calls[-1][1] == 6  # 3 robots, two gaits
    phases.clear()
    gait = str(run / "best_gait.json")
    assert main(["robustness", gait, gait, "--num", "5", "--steps", "3"]) == 0
    assert [p.desc for p in phases] == ["robustness"]
    assert _counted(phases[0]) and phases[0].calls[-1][1] == 10
    capsys.readouterr()
