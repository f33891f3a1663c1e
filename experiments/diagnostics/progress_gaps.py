"""The longest silence of a command's progress on a log: the command runs with stderr (and
stdout) to a pipe, as with ``2> file``, each line is timed as it arrives, and the largest gap
between two lines (the start and the end counting as lines) is printed with the lines around it.

    python experiments/diagnostics/progress_gaps.py -- edagait sweep --seeds 0,1 \\
        --generations 200 \\
        --out /tmp/sweep --overwrite

Prints the wall time, the number of lines, the largest gap and the five largest, and writes
the timed log to ``--log`` when given. docs/cli.md ("Progress") quotes its figure for a sweep.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time

MAKES = "the 'no gap over 10 s' figure of docs/cli.md (Progress) and CHANGELOG.md"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--log", default=None, help="write the timed lines here")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command")
    a = ap.parse_args()
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not cmd:
        ap.error("a command is needed after --")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            bufsize=1)
    timed: list[tuple[float, str, str]] = [(0.0, "start", " ".join(cmd))]
    lock = threading.Lock()

    def read(stream, name):
        for line in stream:
            with lock:
                timed.append((time.perf_counter() - t0, name, line.rstrip("\n")))

    readers = [threading.Thread(target=read, args=(proc.stdout, "out")),
               threading.Thread(target=read, args=(proc.stderr, "err"))]
    for r in readers:
        r.start()
    rc = proc.wait()
    for r in readers:
        r.join()
    end = time.perf_counter() - t0
    timed.append((end, "end", f"exit {rc}"))
    timed.sort(key=lambda x: x[0])
    gaps = sorted(((timed[i + 1][0] - timed[i][0], i) for i in range(len(timed) - 1)),
                  reverse=True)
    print(f"{' '.join(cmd)}\nexit {rc}, {end:.1f} s, {len(timed) - 2} lines")
    for gap, i in gaps[:5]:
        print(f"  gap {gap:5.1f} s at {timed[i][0]:6.1f} s, after [{timed[i][1]}] "
              f"{timed[i][2][:90]!r}")
    print(f"largest gap: {gaps[0][0]:.1f} s" if gaps else "no lines")
    if a.log:
        with open(a.log, "w") as f:
            for t, name, line in timed:
                f.write(f"{t:8.2f} {name} {line}\n")
    return rc


if __name__ == "__main__":
    sys.exit(main())
