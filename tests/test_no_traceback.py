"""No traceback from any command for anything the user can cause (docs/cli.md, "Errors").

Every subcommand (optimize, resume, evaluate, sweep, compare, render, view, robustness,
benchmark) is driven

* with an output that cannot be written, where it has one (evaluate and view write nothing): a
  path under a regular file, for every user, and a read-only folder (chmod 555; as root, whom
  the permission bits do not stop, an immutable folder where ``chattr +i`` works): one line
  ``edagait: error: ...`` on stderr, status 2, nothing printed or written, before any work;
* with stdout a pipe whose reader has left: quietly (no line, no traceback), status 141; and
  with stdout closed from the start: one line, status 2;
* with SIGINT during the imports (a subprocess through the console script's ``edagait.main``)
  and during the work (a SIGINT sent from inside the command's work, in-process; one real one
  through ``edagait.main``): one line ``edagait: interrupted ...``, status 130, the results
  already computed printed first;
* with an invalid ``MUJOCO_GL``, which mujoco refuses at its import: the package imports with
  one warning line, what renders nothing works, and what renders refuses in one line.

Tiny runs only: one generation of 8 gaits of one step, no figures, no robustness check.
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from interrupt import interrupted
from xla_level import xla_flags

from edagait_jax.cli import main

REPO = Path(__file__).resolve().parents[1]
TINY = ["--population", "8", "--selected", "4", "--checkpoint-every", "1", "--backend",
        "mujoco", "--no-progress", "--no-figures", "--no-video", "--check", "0", "--set",
        "gait.num_steps=1"]
COMMANDS = ("optimize", "resume", "evaluate", "sweep", "compare", "render", "view",
            "robustness", "benchmark")


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu", EDAGAIT_COMPILE_CACHE="0")
    env["XLA_FLAGS"] = xla_flags()  # the session's level only
    return env


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def run1(tmp_path_factory) -> Path:
    """A run of one generation (its best_gait.json and a checkpoint to resume from)."""
    out = tmp_path_factory.mktemp("no_traceback") / "run"
    assert main(["optimize", *TINY, "--generations", "1", "--out", str(out)]) == 0
    return out


def _read_only(folder: Path) -> bool:
    """Makes ``folder`` unwritable; False where this user cannot (root without chattr +i)."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
    elif shutil.which("chattr") is None or subprocess.run(
            ["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        return False
    return not os.access(folder, os.W_OK)


def _writable_again(folder: Path) -> None:
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    folder.chmod(0o755)


@pytest.fixture(scope="module")
def places(tmp_path_factory, run1):
    """The folders that cannot be written into: ``{"under a file": ..., "read-only": ...}``
    (the second where this user can make one) and ``resume``, a copy of run1 that cannot be
    written."""
    base = tmp_path_factory.mktemp("places")
    (base / "afile.txt").write_text("a file, not a folder\n")
    found = {"under a file": base / "afile.txt"}
    made = []
    for name, folder in (("read-only", base / "ro"), ("resume", base / "ro_run")):
        if name == "resume":
            shutil.copytree(run1, folder)
        else:
            folder.mkdir()
        if _read_only(folder):
            found[name] = folder
        made.append(folder)
    yield found
    for folder in made:
        _writable_again(folder)


def _unwritable_cases(folder: Path, run: Path) -> dict[str, tuple[list[str], Path]]:
    """Per command with an output: its command line writing into ``folder``, and the output."""
    gait = run / "best_gait.json"
    out = {"optimize": folder / "run", "sweep": folder / "sweep", "compare": folder / "c.png",
           "render --out": folder / "s.png", "render --video": folder / "v.gif",
           "robustness": folder / "r.png", "benchmark": folder / "bench"}
    return {
        "optimize": ["optimize", *TINY, "--generations", "1", "--out", str(out["optimize"])],
        "sweep": ["sweep", "--seeds", "0", "--learning-rates", "0.01", "--populations", "8",
                  "--generations", "1", "--check", "0", "--set", "gait.num_steps=1", "--out",
                  str(out["sweep"])],
        "compare": ["compare", str(run), "--out", str(out["compare"])],
        "render --out": ["render", str(gait), "--out", str(out["render --out"])],
        "render --video": ["render", str(gait), "--video", str(out["render --video"])],
        "robustness": ["robustness", str(gait), "--num", "2", "--steps", "2", "--out",
                       str(out["robustness"])],
        "benchmark": ["benchmark", "--populations", "8", "--backends", "mujoco",
                      "--no-physics-check", "--reps", "1", "--out", str(out["benchmark"])],
    }, out


@pytest.mark.parametrize("where", ["under a file", "read-only"])
def test_an_output_that_cannot_be_written_is_one_line_before_any_work(where, places, run1,
                                                                       capsys):
    """Each command's output into a folder that cannot be written: status 2, one line naming
    the output, nothing on stdout (no work done: robustness prints its results before its
    figure, benchmark its rows as they come), nothing written."""
    if where not in places:
        pytest.skip("no read-only folder for this user (root, and chattr +i unavailable)")
    cases, outputs = _unwritable_cases(places[where], run1)
    for name, argv in cases.items():
        rc, out, err = _run(capsys, argv)
        lines = _lines(err)
        assert rc == 2, (name, rc, err)
        assert len(lines) == 1 and lines[0].startswith("edagait: error: "), (name, err)
        assert str(outputs[name]) in lines[0] and "Traceback" not in err, (name, err)
        assert out == "" and not outputs[name].exists(), (name, out)


def test_resume_into_a_run_that_cannot_be_written_is_one_line(places, capsys):
    if "resume" not in places:
        pytest.skip("no read-only folder for this user (root, and chattr +i unavailable)")
    run = places["resume"]
    before = (run / "metrics.csv").read_text()
    rc, out, err = _run(capsys, ["resume", str(run), "--generations", "2", "--no-progress",
                                 "--no-figures"])
    lines = _lines(err)
    assert rc == 2 and out == "" and len(lines) == 1, (rc, out, err)
    assert lines[0] == f"edagait: error: cannot resume {run}: directory {run} is not writable"
    assert (run / "metrics.csv").read_text() == before


# ----------------------------------------------------------------------------------------------
# stdout closed.


class _LeftPipe(io.TextIOBase):
    """A stdout whose reader has left: every write raises BrokenPipeError, as a pipe's does."""

    def write(self, text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")

    def fileno(self) -> int:
        raise io.UnsupportedOperation("fileno")


def _command_lines(run: Path, tmp: Path) -> dict[str, list[str]]:
    """A quick command line per subcommand (writing into ``tmp``)."""
    gait = str(run / "best_gait.json")
    resumable = tmp / "resume"
    if not resumable.exists():
        shutil.copytree(run, resumable)
    return {
        "optimize": ["optimize", *TINY, "--generations", "1", "--out", str(tmp / "run")],
        "resume": ["resume", str(resumable), "--generations", "2", "--no-progress",
                   "--no-figures"],
        "evaluate": ["evaluate", gait, "--no-check"],
        "sweep": ["sweep", "--seeds", "0", "--learning-rates", "0.01", "--populations", "8",
                  "--generations", "1", "--check", "0", "--set", "gait.num_steps=1", "--out",
                  str(tmp / "sweep"), "--no-progress"],
        "compare": ["compare", str(run), "--out", str(tmp / "c.png")],
        "render": ["render", gait, "--out", str(tmp / "s.png"), "--frames", "2"],
        "view": ["view", gait],
        "robustness": ["robustness", gait, "--num", "2", "--steps", "2", "--out",
                       str(tmp / "r.png")],
        "benchmark": ["benchmark", "--populations", "8", "--backends", "mujoco",
                      "--no-physics-check", "--reps", "1", "--out", str(tmp / "bench")],
    }


def _viewer_that_opens(cfg, decision, steps=100, *, on_start=None):
    """viewer.view_gait as on a display: the window opens (the command prints its line)."""
    on_start(None)


@pytest.mark.parametrize("command", COMMANDS)
def test_a_reader_that_left_ends_quietly(command, run1, tmp_path, capsys, monkeypatch):
    """stdout a pipe whose reader has left (``edagait ... | head``): status 141, nothing on
    stderr, no traceback; a command that prints before its work (optimize, sweep, benchmark)
    stops there."""
    from edagait_jax.runs import viewer

    monkeypatch.setattr(viewer, "view_gait", _viewer_that_opens)
    argv = _command_lines(run1, tmp_path)[command]
    capsys.readouterr()
    monkeypatch.setattr(sys, "stdout", _LeftPipe())
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 141 and err == "", (rc, err)
    if command == "benchmark":
        assert not (tmp_path / "bench" / "bench_throughput.csv").exists()


def test_a_pipe_closed_by_its_reader_in_a_real_process():
    """``edagait optimize --help`` into a pipe whose read end is closed at once, stdout
    buffered as in any pipeline (PYTHONUNBUFFERED unset): status 141, nothing on stderr (the
    help still buffered is flushed inside main, not by Python's exit, which would print
    "Exception ignored" and exit 120)."""
    env = _env()
    env.pop("PYTHONUNBUFFERED", None)
    proc = subprocess.Popen([sys.executable, "-m", "edagait", "optimize", "--help"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=REPO)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == ""


def test_stdout_closed_from_the_start_is_one_line(capsys, monkeypatch):
    """Started with stdout closed (``edagait ... >&-``; Python's sys.stdout is None): one line,
    status 2, before any work. --help still prints (argparse writes it to stderr then)."""
    monkeypatch.setattr(sys, "stdout", None)
    assert main(["evaluate", "--nominal", "--no-check"]) == 2
    lines = _lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith("edagait: error: stdout is closed")
    assert main(["evaluate", "--help"]) == 0
    assert "usage: edagait evaluate" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# SIGINT.

STARTED = "test: started"
#: The console script's entry, with a line on stderr once Python runs it (before the imports).
ENTRY = (f"import sys; sys.stderr.write({STARTED!r} + '\\n'); sys.stderr.flush(); "
         "import edagait; sys.exit(edagait.main())")


def _interrupted_after_start(cmd: list[str], delay_s: float, env: dict, cwd: Path):
    """Runs ``cmd``, waits for its :data:`STARTED` line on stderr, sends SIGINT ``delay_s``
    later; ``(status, stdout, the rest of stderr)``."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=cwd)

    def started() -> bool:
        assert proc.stderr.readline().strip() == STARTED
        time.sleep(delay_s)
        return True

    out, err = interrupted(proc, started)
    return proc.returncode, out, err


@pytest.mark.parametrize("command", COMMANDS)
def test_ctrl_c_during_the_imports_is_one_line(command, run1, tmp_path):
    """SIGINT 0.1 s after the console script's entry started, while it imports JAX and MuJoCo:
    status 130 and one line after the start, no traceback, nothing done (the subcommand does
    not matter yet; each is tried, as a user would)."""
    argv = _command_lines(run1, tmp_path)[command]
    rc, out, err = _interrupted_after_start([sys.executable, "-c", ENTRY, *argv], 0.1, _env(),
                                            tmp_path)
    assert rc == 130, err
    assert _lines(err) == ["edagait: interrupted while starting (nothing was done)"], err
    assert out == "" and [p.name for p in tmp_path.iterdir()] == ["resume"]  # ours only


#: An import that waits on a probe of its own, as pyGLFW's does (``python -c``, its answer read
#: from a pipe): the child answers a moment later, into a pipe whose reader may be gone.
PROBING_IMPORT = f"""
import subprocess, sys, _edagait_guard as guard
noted = []
with guard.starting(noted):
    probe = subprocess.Popen([sys.executable, "-c",
                              "import sys, time; time.sleep(1.0); print('answer' * 100000)"],
                             stdout=subprocess.PIPE, text=True)
    sys.stderr.write({STARTED!r} + " " + str(probe.pid) + "\\n"); sys.stderr.flush()
    probe.communicate()
sys.exit(guard.INTERRUPTED if noted else 0)
"""


def test_ctrl_c_while_an_import_waits_on_a_probe_ends_the_probe_too(tmp_path):
    """A Ctrl-C during the imports while an import waits on a child (the viewer's GL backend,
    pyGLFW, probes each libglfw so): one line and status 130, and the child ends with the
    process. Left running, it would write its answer into a pipe nobody reads and print a
    BrokenPipeError traceback on the terminal after the line (seen for `edagait view`)."""
    proc = subprocess.Popen([sys.executable, "-c", PROBING_IMPORT], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env(), cwd=tmp_path)
    pid = []

    def started() -> bool:
        line = proc.stderr.readline().split()
        assert line[:2] == STARTED.split(), line
        pid.append(int(line[2]))
        return True

    out, err = interrupted(proc, started)
    assert proc.returncode == 130, err
    assert _lines(err) == ["edagait: interrupted while starting (nothing was done)"], err
    for _ in range(100):  # the child is gone (or a zombie of its new parent), not answering
        try:
            state = Path(f"/proc/{pid[0]}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            break
        if state == "Z":
            break
        time.sleep(0.02)
    else:
        pytest.fail(f"the probe {pid[0]} still runs after the process ended")


@pytest.mark.parametrize("delay_s", [0.1, 0.6])
def test_ctrl_c_during_the_imports_of_python_m_edagait_jax_cli(delay_s, tmp_path):
    """The same for ``python -m edagait_jax.cli``, where Python imports the package (JAX,
    MuJoCo) before any module of the command line runs: SIGINT ``delay_s`` after the
    interpreter started (a ``sitecustomize`` says when, before the package's imports) is one
    line and status 130, no traceback, nothing done."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        f"import sys; sys.stderr.write({STARTED!r} + '\\n'); sys.stderr.flush()\n")
    env = dict(_env(), PYTHONPATH=f"{site}{os.pathsep}{REPO}")
    env.pop("MUJOCO_GL", None)  # the default backend
    work = tmp_path / "work"
    work.mkdir()
    rc, out, err = _interrupted_after_start(
        [sys.executable, "-m", "edagait_jax.cli", "evaluate", "--nominal", "--no-check"],
        delay_s, env, work)
    assert rc == 130, err
    # the sitecustomize speaks in every Python process: no child process runs in the imports
    # (mujoco's default glfw backend started a probe whose traceback followed the one line)
    assert _lines(err) in (["edagait: interrupted while starting (nothing was done)"],
                           ["edagait: interrupted"]), err  # in the imports, or just after them
    assert "Traceback" not in err and list(work.iterdir()) == []


def _sigint(*args, **kwargs):
    """Sends this process a SIGINT, as a Ctrl-C during the work would (the default handler
    raises KeyboardInterrupt at once)."""
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(5)
    raise AssertionError("no KeyboardInterrupt within 5 s of SIGINT")


def _interrupting_objective(prob, cfg=None):
    """runs.driver.host_objective whose objective is interrupted at its first call."""
    return _sigint


@pytest.mark.parametrize("command", COMMANDS)
def test_ctrl_c_during_the_work_is_one_line_after_the_results(command, run1, tmp_path, capsys,
                                                              monkeypatch):
    """A SIGINT from inside each command's work (the objective of optimize and resume, the
    evaluation, the sweep's program, the figure of compare and robustness, the stick strip,
    the viewer, the native benchmark): status 130, one last line ``edagait: interrupted...``,
    no traceback; what was computed before (compare's tables, robustness's results,
    benchmark's device line) is printed first."""
    from edagait_jax import benchmark, plots, runs, sweep
    from edagait_jax.runs import compare, driver, viewer

    where = {"optimize": (driver, "host_objective", _interrupting_objective),
             "resume": (driver, "host_objective", _interrupting_objective),
             "evaluate": (runs, "evaluate_gaits", _sigint),
             "sweep": (sweep, "vmapped_runs", _sigint),
             "compare": (compare, "fig_compare", _sigint),
             "render": (plots, "fig_sticks", _sigint),
             "view": (viewer, "view_gait", _sigint),
             "robustness": (plots, "fig_robustness", _sigint),
             "benchmark": (benchmark, "bench_native", _sigint)}
    module, name, replacement = where[command]
    monkeypatch.setattr(module, name, replacement)
    rc, out, err = _run(capsys, _command_lines(run1, tmp_path)[command])
    lines = _lines(err)
    assert rc == 130, (rc, err)
    assert lines and lines[-1].startswith("edagait: interrupted") and "Traceback" not in err
    assert len(lines) == 1, err
    printed_first = {"compare": "best_cost", "robustness": "perturbed robots (seed 12345)",
                     "benchmark": "device: ", "optimize": "edagait: optimizing into",
                     "resume": "edagait: resuming"}
    if command in printed_first:
        assert printed_first[command] in out, out
    if command == "resume":
        assert lines[0] == (f"edagait: interrupted at generation 1 of 2; the best gait so far "
                            f"is in {tmp_path / 'resume' / 'best_gait.json'}; continue with: "
                            f"edagait resume {tmp_path / 'resume'}")


#: As ENTRY, with the line once the command line is imported (the command's work follows).
ENTRY_IMPORTED = ("import sys, edagait_jax.cli; sys.stderr.write('test: imported\\n'); "
                  "sys.stderr.flush(); import edagait; sys.exit(edagait.main())")


def test_ctrl_c_during_the_work_of_the_console_script(tmp_path):
    """A real SIGINT 2 s into the work of the console script's ``edagait optimize`` (its
    compilation or its first generations): status 130 and one line, no traceback, and no
    crash in Python's shutdown (jax 0.10 can segfault there after an interrupted XLA
    compilation; the process ends at once instead)."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", ENTRY_IMPORTED, "optimize", *TINY,
                             "--generations", "1000", "--out", str(run)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(), cwd=REPO)

    def working() -> bool:
        assert proc.stderr.readline().strip() == "test: imported"
        time.sleep(2.0)
        return True

    out, err = interrupted(proc, working)
    assert proc.returncode == 130, err
    lines = _lines(err)
    assert len(lines) == 1 and lines[0].startswith("edagait: interrupted"), err
    assert out == "" or out.startswith(f"edagait: optimizing into {run} "), out  # by then


# ----------------------------------------------------------------------------------------------
# An invalid MUJOCO_GL.


def test_an_invalid_mujoco_gl_is_dropped_before_mujoco_is_imported(capsys, monkeypatch):
    """A value mujoco refuses at its import is removed, with one warning line naming the valid
    values, and noted; values mujoco takes (any case, padded, or unset) are left as they are."""
    from edagait_jax import _mujoco_gl

    monkeypatch.setattr(_mujoco_gl, "ignored", None)
    for value in ("egl", " OSMesa ", "glfw", "disable", ""):
        env = {"MUJOCO_GL": value}
        assert _mujoco_gl.drop_invalid(env) is None and env == {"MUJOCO_GL": value}
    assert _mujoco_gl.drop_invalid({}) is None and _mujoco_gl.ignored is None
    assert capsys.readouterr().err == ""
    env = {"MUJOCO_GL": "foo", "OTHER": "1"}
    assert _mujoco_gl.drop_invalid(env) == "foo" and env == {"OTHER": "1"}
    assert _mujoco_gl.ignored == "foo"
    lines = _lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith("edagait: warning: MUJOCO_GL='foo' ignored")
    assert all(name in lines[0] for name in _mujoco_gl.BACKENDS)


def test_with_an_invalid_mujoco_gl_the_package_imports_and_only_rendering_refuses(run1,
                                                                                 tmp_path):
    """MUJOCO_GL=foo (mujoco alone raises RuntimeError at its import): the package imports with
    one warning, a command that renders nothing works (compare: its tables and figure), and
    render --video says in one line that MUJOCO_GL is invalid, status 2, writing nothing."""
    gait, figure, clip = run1 / "best_gait.json", tmp_path / "c.png", tmp_path / "v.gif"
    code = ("import sys; from edagait_jax.cli import main; "
            f"a = main(['compare', {str(run1)!r}, '--out', {str(figure)!r}]); "
            f"b = main(['render', {str(gait)!r}, '--video', {str(clip)!r}]); print(a, b)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(_env(), MUJOCO_GL="foo"), cwd=tmp_path, timeout=120)
    assert proc.returncode == 0 and proc.stdout.split()[-2:] == ["0", "2"], proc.stderr
    warning, error = _lines(proc.stderr)
    assert warning.startswith("edagait: warning: MUJOCO_GL='foo' ignored"), warning
    assert error.startswith("edagait: error: MUJOCO_GL='foo' is invalid"), error
    assert figure.is_file() and not clip.exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="egl is Linux's")
def test_the_command_line_imports_mujoco_with_egl_unless_told(monkeypatch):
    """The command line sets ``MUJOCO_GL=egl`` before mujoco is imported where the user set
    none (mujoco's default, glfw, starts a probe process in its import), keeps the user's
    value, and leaves the variable alone for ``edagait view`` (GLFW's window) and in a process
    that imported mujoco already (its GL backend is chosen: this test's own, where the command
    line runs in-process)."""
    import mujoco  # noqa: F401

    import _edagait_guard as guard

    # setenv first: it records the variable as it was, for the end of the test (a delenv of an
    # unset variable records nothing, and headless_gl sets it behind monkeypatch's back)
    monkeypatch.setenv("MUJOCO_GL", "")
    monkeypatch.delenv("MUJOCO_GL")
    guard.headless_gl(["optimize"])
    assert "MUJOCO_GL" not in os.environ  # mujoco is imported here
    monkeypatch.delitem(sys.modules, "mujoco")  # as in a fresh process
    for argv, before, after in ((["optimize", "--quick"], None, "egl"),
                                (["--no-progress", "sweep"], "", "egl"),
                                (["optimize"], "osmesa", "osmesa"),
                                (["view", "g.json"], None, None)):
        if before is None:
            monkeypatch.delenv("MUJOCO_GL", raising=False)
        else:
            monkeypatch.setenv("MUJOCO_GL", before)
        guard.headless_gl(argv)
        assert os.environ.get("MUJOCO_GL") == after, argv
