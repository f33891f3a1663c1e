"""What the sweep's progress costs: the same ``edagait sweep`` with progress on and off.

Each repetition runs the sweep twice in fresh processes (``python -m edagait_jax.cli sweep``,
this checkout first on ``PYTHONPATH``), once with progress and once with ``--no-progress``, the
order alternating between repetitions so that a drift of the machine falls on both alike. A
first, uncounted run fills JAX's persistent compilation cache (the CLI's default; with
``EDAGAIT_COMPILE_CACHE=0`` every run compiles afresh, which only adds the same time to both).

With progress, stderr is a pipe (``--mode lines``: plain lines, as in a log or under
``nohup``) or a pseudo-terminal of 24 x 120 (``--mode bar``: the tqdm bar); without it, a pipe
that stays empty. Every line on stderr is timestamped as it arrives (a redraw of the bar counts
as a line), for the longest silence between two progress lines (the acceptance: a line at least
every 10 s).

Per run: the process's wall time, and the sum of its programs' wall times from sweep.csv
(``program_wall_s`` / ``runs_in_program`` summed over the rows: the vmapped loops, where the
progress is reported, without start-up and final scoring). Printed: every run, then the medians
with progress and without and their ratio; written to ``OUT/sweep_progress_overhead.csv``.

Usage::

    python experiments/bench/sweep_progress_overhead.py --quick --out /tmp/spo     # a smoke test
    python experiments/bench/sweep_progress_overhead.py --repeats 5                # ~2-min sweeps
    python experiments/bench/sweep_progress_overhead.py --mode bar --repeats 5     # the tqdm bar
"""

from __future__ import annotations

import argparse
import csv
import fcntl
import math
import os
import statistics
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

COLUMNS = ("repeat", "progress", "mode", "process_wall_s", "program_wall_s", "stderr_lines",
           "progress_lines", "longest_gap_s", "first_line_s")
PROGRESS_PREFIX = "sweep P="


def _sweep_argv(args, out: Path, progress: bool) -> list[str]:
    argv = [sys.executable, "-m", "edagait_jax.cli", "sweep", "--populations", args.populations,
            "--seeds", args.seeds, "--learning-rates", args.learning_rates, "--generations",
            str(args.generations), "--backend", args.backend, "--check", str(args.check),
            "--out", str(out), "--overwrite"]
    return argv if progress else [*argv, "--no-progress"]


def _read_lines(stream, lines: list[tuple[float, str]]) -> None:
    """Appends (arrival time, line) for each line of ``stream`` (bytes) until its end; a bar's
    carriage returns count as line ends."""
    buf = b""
    while True:
        try:
            chunk = os.read(stream, 4096) if isinstance(stream, int) else stream.read1(4096)
        except OSError:  # a pseudo-terminal whose other end closed
            chunk = b""
        if not chunk:
            break
        buf += chunk.replace(b"\r", b"\n")
        *done, buf = buf.split(b"\n")
        now = time.perf_counter()
        lines.extend((now, d.decode(errors="replace")) for d in done if d.strip())
    if buf.strip():
        lines.append((time.perf_counter(), buf.decode(errors="replace")))


def one_run(args, out: Path, progress: bool) -> dict:
    """One sweep in a fresh process; its times and what its stderr said when."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    lines: list[tuple[float, str]] = []
    tty = progress and args.mode == "bar"
    t0 = time.perf_counter()
    if tty:
        master, slave = os.openpty()
        # A terminal of 24 x 120: tqdm draws nothing on one of size 0 x 0 (a bare pty's).
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
        proc = subprocess.Popen(_sweep_argv(args, out, progress), cwd=ROOT, env=env,
                                stdout=subprocess.DEVNULL, stderr=slave)
        os.close(slave)
        reader = threading.Thread(target=_read_lines, args=(master, lines))
    else:
        proc = subprocess.Popen(_sweep_argv(args, out, progress), cwd=ROOT, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        reader = threading.Thread(target=_read_lines, args=(proc.stderr, lines))
    reader.start()
    rc = proc.wait()
    wall = time.perf_counter() - t0
    reader.join()
    if tty:
        os.close(master)
    if rc != 0:
        text = "\n".join(line for _, line in lines[-20:])
        raise SystemExit(f"sweep_progress_overhead: the sweep exited with {rc}:\n{text}")
    with (out / "sweep.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    program = sum(float(r["program_wall_s"]) / int(r["runs_in_program"]) for r in rows)
    marks = [t for t, line in lines if line.lstrip().startswith(PROGRESS_PREFIX)]
    gaps = [b - a for a, b in zip(marks, marks[1:], strict=False)]
    return {"progress": "on" if progress else "off", "mode": args.mode if progress else "-",
            "process_wall_s": round(wall, 3), "program_wall_s": round(program, 3),
            "stderr_lines": len(lines), "progress_lines": len(marks),
            "longest_gap_s": round(max(gaps), 2) if gaps else float("nan"),
            "first_line_s": round(marks[0] - t0, 2) if marks else float("nan")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Makes the progress-overhead figures of docs/cli.md (edagait sweep); data: "
               "docs/data/sweep_progress_overhead.csv.")
    ap.add_argument("--repeats", type=int, default=5, help="runs with progress and without")
    ap.add_argument("--mode", choices=("lines", "bar"), default="lines",
                    help="stderr of the runs with progress: a pipe (plain lines) or a "
                         "pseudo-terminal (the tqdm bar)")
    ap.add_argument("--populations", default="40")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--learning-rates", default="0.01,0.05")
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--backend", default="mujoco")
    ap.add_argument("--check", type=int, default=0, help="robots of the robustness check")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke test: 1 repeat of 3 generations of P=8, 2 seeds, 2 rates")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "sweep_progress_overhead")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, args.populations, args.seeds = 1, "8", "0,1"
        args.learning_rates, args.generations, args.check = "0.01,0.1", 3, 0
    args.out.mkdir(parents=True, exist_ok=True)
    sweep_dir = args.out / "sweep"
    print(f"warm-up (uncounted): {' '.join(_sweep_argv(args, sweep_dir, True)[3:])}",
          flush=True)
    one_run(args, sweep_dir, True)
    results = []
    for i in range(args.repeats):
        order = (True, False) if i % 2 == 0 else (False, True)
        for progress in order:
            r = {"repeat": i, **one_run(args, sweep_dir, progress)}
            results.append(r)
            print("  ".join(f"{k}={r[k]}" for k in COLUMNS), flush=True)
    with (args.out / "sweep_progress_overhead.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(results)
    print()
    for key in ("process_wall_s", "program_wall_s"):
        on = statistics.median(r[key] for r in results if r["progress"] == "on")
        off = statistics.median(r[key] for r in results if r["progress"] == "off")
        print(f"{key}: median {on:.3f} s with progress ({args.mode}), {off:.3f} s without, "
              f"ratio {on / off:.4f} ({100 * (on / off - 1):+.2f} %) over {args.repeats} "
              f"repeats")
    gaps = [r["longest_gap_s"] for r in results if r["progress"] == "on"]
    gaps = [g for g in gaps if math.isfinite(g)]
    rule = ("a line at most every 5 s plus one generation" if args.mode == "lines"
            else "a redraw of the bar")
    print(f"longest silence between two progress lines: "
          f"{f'{max(gaps)} s' if gaps else 'none (fewer than two lines a run)'} ({rule})")
    print(f"wrote {args.out / 'sweep_progress_overhead.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
