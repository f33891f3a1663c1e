"""Tests of the gait video (edagait_jax.runs.video): the mp4 and gif writer, the playback and its
rendering through mujoco.Renderer, ``edagait render --video``, ``edagait view`` and the video of
every run.

Rendering needs an OpenGL backend (EGL from Mesa on a CPU machine); the tests that render are
skipped, with the reason, only where none can be created. Everything is small: a step or two,
thumbnails, a two-generation run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import matplotlib.pyplot as plt
import mujoco
import numpy as np
import pytest
from PIL import Image
from plain_replay import replay_qpos

from edagait_jax import plots
from edagait_jax.biped.gait import nominal_decision
from edagait_jax.biped.model import build_mjcf, load_model
from edagait_jax.cli import main
from edagait_jax.config import RunConfig
from edagait_jax.runs import video, viewer
from edagait_jax.runs.gaitfile import gait_document, one_cycle, write_gait

iio = pytest.importorskip("imageio.v3")
# Reading an mp4 back starts ffmpeg through subprocess (fork, then exec at once), which JAX
# warns about in any multithreaded process; the video module silences it the same way.
pytestmark = pytest.mark.filterwarnings(r"ignore:os\.fork\(\) was called:RuntimeWarning")


def _ramp(count: int, width: int, height: int) -> list[np.ndarray]:
    """Frames of rising grey levels with a moving bright square, each unlike the one before."""
    frames = []
    for i in range(count):
        f = np.full((height, width, 3), 20 + 12 * i, np.uint8)
        f[4:12, 4 + 2 * i:12 + 2 * i] = 255
        frames.append(f)
    return frames


# ----------------------------------------------------------------------------------------------
# The writer.


def test_mp4_reads_back_with_its_frames_size_and_rate(tmp_path):
    """write_video's mp4 holds every frame, in order, at the frames' size and the given rate,
    and leaves no temporary file beside it."""
    if why := video.mp4_unavailable_reason():
        pytest.skip(why)
    frames = _ramp(12, 64, 48)
    path = video.write_video(iter(frames), tmp_path / "clip.mp4", fps=12)
    back = iio.imread(path, plugin="FFMPEG")
    assert back.shape == (12, 48, 64, 3)
    levels = back[:, 30:, :, :].mean(axis=(1, 2, 3))  # below the square: the grey level
    np.testing.assert_allclose(levels, [20 + 12 * i for i in range(12)], atol=3)
    assert iio.immeta(path, plugin="FFMPEG")["fps"] == pytest.approx(12)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4"]


def test_gif_reads_back_with_its_frames_size_and_real_time_delays(tmp_path):
    """The gif holds every frame at the frames' size, close to their colours, and its frame
    delays add up to the clip's real duration (10 frames at 30 fps: 330 ms, the 10 ms grid)."""
    frames = _ramp(10, 40, 32)
    path = video.write_video(frames, tmp_path / "clip.gif", fps=30)
    back = iio.imread(path, index=None)
    assert back.shape[:3] == (10, 32, 40)
    np.testing.assert_allclose(back[..., :3].astype(float), np.stack(frames), atol=16)
    with Image.open(path) as im:
        delays = []
        for i in range(im.n_frames):
            im.seek(i)
            delays.append(im.info["duration"])
    assert sum(delays) == 330 and set(delays) <= {30, 40}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.gif"]


def test_gif_delays_stay_on_real_time():
    """Each running sum of the gif delays is within 5 ms of real time (30 fps: 30/40 ms)."""
    for count, fps in ((90, 30.0), (7, 24.0), (50, 50.0), (3, 1.0)):
        delays = video.gif_delays_ms(count, fps)
        assert len(delays) == count and all(d % 10 == 0 and d > 0 for d in delays)
        real = 1000.0 * np.arange(1, count + 1) / fps
        assert np.all(np.abs(np.cumsum(delays) - real) <= 5.0 + 1e-9), (count, fps)


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, suffix):
    """A writer that fails after some frames keeps the file that was there, byte for byte, and
    removes its own temporary file; nothing else in the folder is touched."""
    if suffix == ".mp4" and (why := video.mp4_unavailable_reason()):
        pytest.skip(why)
    target = tmp_path / f"keep{suffix}"
    target.write_bytes(b"the user's old video")
    (tmp_path / "other.txt").write_text("untouched")

    def frames():
        yield from _ramp(3, 32, 32)
        raise RuntimeError("renderer died")

    with pytest.raises(RuntimeError, match="renderer died"):
        video.write_video(frames(), target, fps=10)
    assert target.read_bytes() == b"the user's old video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep" + suffix, "other.txt"]
    assert (tmp_path / "other.txt").read_text() == "untouched"


def test_write_refuses_bad_paths_and_empty_clips(tmp_path):
    """Unknown extensions, missing folders and folders are refused in one line before anything
    is written; a clip without frames leaves nothing behind."""
    for path, needle in ((tmp_path / "clip.avi", "unknown video extension '.avi'"),
                         (tmp_path / "clip", "unknown video extension '(none)'"),
                         (tmp_path / "nowhere" / "clip.gif", "does not exist")):
        with pytest.raises(video.VideoError, match=re.escape(needle)) as e:
            video.write_video(_ramp(2, 16, 16), path, fps=10)
        assert "\n" not in str(e.value)
    (tmp_path / "dir.gif").mkdir()
    with pytest.raises(video.VideoError, match="is a directory"):
        video.write_video(_ramp(2, 16, 16), tmp_path / "dir.gif", fps=10)
    with pytest.raises(video.VideoError, match="no frames"):
        video.write_video([], tmp_path / "empty.gif", fps=10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.gif"]


# ----------------------------------------------------------------------------------------------
# The video of every run.

TINY = ["--population", "8", "--selected", "4", "--checkpoint-every", "1", "--backend",
        "mujoco", "--no-progress", "--sigma0", "0.02", "--generations", "2"]
PNGS = ("fig4_q1_distribution.png", "fig5_torque.png", "fig6_zmp.png", "sticks.png",
        "convergence.png")


@pytest.fixture(scope="module")
def gl():
    if why := video.gl_unavailable_reason():
        pytest.skip(f"no OpenGL backend for offscreen rendering on this machine: {why}")


@pytest.fixture(scope="module")
def run2(tmp_path_factory, gl) -> Path:
    out = tmp_path_factory.mktemp("runs") / "run2"
    assert main(["optimize", *TINY, "--out", str(out)]) == 0
    return out


def test_a_run_writes_its_video(run2: Path):
    """A run's figures/ holds its video beside the PNGs: RUN_VIDEO_STEPS steps of the gait at
    30 fps (real time) and 480x360, in which the robot moves."""
    name = video.RUN_VIDEO_FILE if video.mp4_unavailable_reason() is None else \
        video.RUN_VIDEO_FALLBACK
    clip = run2 / "figures" / name
    assert clip.is_file()
    for png in PNGS:
        assert (run2 / "figures" / png).is_file(), png
    frames = iio.imread(clip, plugin="FFMPEG") if name.endswith(".mp4") else \
        iio.imread(clip, index=None)[..., :3]
    cfg = RunConfig()
    w, h = video.RUN_VIDEO_SIZE
    assert frames.shape == (video.frame_count(cfg, video.RUN_VIDEO_STEPS, 30.0), h, w, 3)
    assert np.abs(frames[0].astype(float) - frames[len(frames) // 2]).mean() > 1.0


def test_a_run_without_gl_says_why_in_one_line(tmp_path: Path, monkeypatch, capsys):
    """Where no GL context can be made, the run still succeeds with every PNG figure, writes no
    video and says why in one line on stderr (no traceback)."""
    monkeypatch.setattr(video, "gl_unavailable_reason", lambda: "no EGL display (test)")
    out = tmp_path / "run"
    capsys.readouterr()
    assert main(["optimize", *TINY, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "gait." in ln]
    assert len(lines) == 1 and lines[0].startswith("edagait: no figures/gait."), err
    assert lines[0].endswith("no EGL display (test)") and "Traceback" not in err
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(PNGS)


def test_run_video_falls_back_to_gif_and_drops_a_stale_clip(gl, tmp_path: Path, monkeypatch):
    """Where mp4 cannot be written the run's video is figures/gait.gif, and a gait.mp4 left in
    figures/ by an earlier state of the run (it shows another gait) is removed."""
    monkeypatch.setattr(video, "mp4_unavailable_reason", lambda: "no ffmpeg (test)")
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "gait.mp4").write_bytes(b"an older best gait")
    cfg = RunConfig()
    path, why = video.run_video(tmp_path, cfg, nominal_decision(cfg.spec, cfg.gait))
    assert why == "" and path == tmp_path / "figures" / "gait.gif"
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == ["gait.gif"]
    w, h = video.RUN_VIDEO_SIZE
    assert iio.imread(path, index=None).shape[1:3] == (h, w)


@pytest.mark.parametrize("flag, expect", [("--no-figures", ()), ("--no-video", PNGS)])
def test_no_figures_and_no_video(tmp_path: Path, flag, expect):
    """--no-figures writes no figure and no video; --no-video writes the PNGs only."""
    out = tmp_path / "run"
    assert main(["optimize", *TINY, flag, "--out", str(out)]) == 0
    figures = out / "figures"
    found = sorted(p.name for p in figures.iterdir()) if figures.is_dir() else []
    assert found == sorted(expect)


# ----------------------------------------------------------------------------------------------
# The playback, its rendering, `render --video` and `view`.


@pytest.fixture(scope="module")
def gait_file(tmp_path_factory) -> Path:
    """The default robot's nominal gait as a gait file, with its model.xml (no run needed)."""
    cfg = RunConfig()
    folder = tmp_path_factory.mktemp("gait")
    write_gait(folder / "best_gait.json",
               gait_document(cfg, nominal_decision(cfg.spec, cfg.gait), source="test"))
    (folder / "model.xml").write_text(build_mjcf(cfg.spec))
    return folder / "best_gait.json"


def test_playback_is_the_gait_file_replay_and_the_simulators_samples(gait_file: Path):
    """play_gait's states are those of a plain-MuJoCo player of the gait file, and its samples
    (state before each step, the sensors at it, the acceleration over it) give the ZMP, CoP and
    stable region the native simulator's dense rollout gives (Fig. 6's data)."""
    cfg = RunConfig()
    decision = nominal_decision(cfg.spec, cfg.gait)
    traj = video.play_gait(cfg, decision, 2)
    per_step = cfg.gait.control_steps_per_step(cfg.spec.timestep)
    assert np.asarray(traj.time).shape == (2 * per_step,)
    plain = replay_qpos(gait_file.parent, 2)  # [2 * per_step + 1, 9]
    np.testing.assert_allclose(np.asarray(traj.qpos), plain[:-1], atol=1e-6)
    ours, sims = plots.zmp_series(cfg, traj), plots.zmp_series(cfg, plots.simulate_dense(
        cfg, decision))
    for key in ("zmp", "cop", "lo", "hi"):
        np.testing.assert_allclose(ours[key], sims[key][: 2 * per_step], atol=1e-5, err_msg=key)
    np.testing.assert_allclose(ours["fz"], sims["fz"][: 2 * per_step], atol=1e-3)


def test_playback_frames_are_real_time(gait_file: Path):
    """The frames of a playback are one every 1/fps s of simulated time from t = 0 while t is
    below the steps' duration, and the overlay is defined wherever a foot bears the robot."""
    cfg = RunConfig()
    traj = video.play_gait(cfg, nominal_decision(cfg.spec, cfg.gait), 2)
    play = video.playback(cfg, traj, 12.0)
    assert len(play.time) == video.frame_count(cfg, 2, 12.0) == 12  # 1 s: t = 0, 1/12, ..., 11/12
    np.testing.assert_allclose(play.time, np.arange(len(play.time)) / 12.0,
                               atol=cfg.spec.timestep / 2 + 1e-12)
    assert play.qpos.shape == (len(play.time), 9) and np.all(play.lo < play.hi)
    assert play.supported.all()  # a walking gait, never in flight


def test_overlay_adds_three_geoms_on_the_floor():
    """draw_zmp adds the stable region, the desired-ZMP line and the ZMP marker to a scene,
    on the floor (z >= 0), beside the feet; without floor support the marker is left out, and
    a full scene is never overrun."""
    cfg = RunConfig()
    model = video.scene_model(cfg.spec)
    scene = mujoco.MjvScene(model, maxgeom=10)
    video.draw_zmp(scene, cfg.spec, 0.05, -0.02, 0.10, 0.04, True)
    assert scene.ngeom == 3
    region, desired, marker = scene.geoms[0], scene.geoms[1], scene.geoms[2]
    assert region.pos[0] == pytest.approx(0.04) and region.size[0] == pytest.approx(0.06)
    assert desired.pos[0] == pytest.approx(0.04) and marker.pos[0] == pytest.approx(0.05)
    assert all(g.pos[2] - g.size[2] >= -1e-9 for g in (region, desired, marker))
    assert marker.rgba[0] > 0.5 and marker.rgba[1] < 0.3  # red: inside the region
    video.draw_zmp(scene, cfg.spec, 0.3, -0.02, 0.10, 0.04, True)
    assert scene.geoms[5].rgba[1] > 0.5  # yellow: outside
    video.draw_zmp(scene, cfg.spec, 0.05, -0.02, 0.10, 0.04, False)
    assert scene.ngeom == 8 and scene.geoms[7].type == mujoco.mjtGeom.mjGEOM_BOX
    video.draw_zmp(scene, cfg.spec, 0.05, -0.02, 0.10, 0.04, True)
    assert scene.ngeom == 10


def test_the_display_model_has_the_same_physics():
    """The display model (checkered floor, sky, light following the robot) steps bit for bit
    as the model the long replay uses, so the viewer plays the same gait."""
    cfg = RunConfig()
    cyc = one_cycle(cfg, nominal_decision(cfg.spec, cfg.gait))
    end = []
    for model in (load_model(cfg.spec), video.scene_model(cfg.spec)):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = cyc["qpos"], cyc["qvel"]
        for k in range(300):
            data.ctrl[:] = cyc["targets"][k % len(cyc["targets"])]
            mujoco.mj_step(model, data)
        end.append(data.qpos.copy())
    assert np.array_equal(end[0], end[1])


def test_render_video_gif_shows_the_robot_and_the_zmp(gl, gait_file: Path, tmp_path: Path):
    """render_video writes steps * T * fps frames at the asked size, in which the camera follows
    a walking robot and the ZMP marker (red) and the stable region (green) are drawn."""
    cfg = RunConfig()
    path = video.render_video(cfg, nominal_decision(cfg.spec, cfg.gait), tmp_path / "n.gif",
                              steps=1, fps=10, size=(160, 120))
    frames = iio.imread(path, index=None)[..., :3].astype(int)
    assert frames.shape == (5, 120, 160, 3)
    r, g, b = frames[..., 0], frames[..., 1], frames[..., 2]
    red = (r > 150) & (g < 60) & (b < 60)
    green = (g > r + 30) & (g > b + 30)
    assert red.any(axis=(1, 2)).all() and green.any(axis=(1, 2)).all()
    assert np.abs(frames[0] - frames[-1]).mean() > 1.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["n.gif"]


def test_cli_render_video_mp4(gl, gait_file: Path, tmp_path: Path, capsys):
    """`render --video x.mp4 --steps 1 --fps 10 --size 96x64` writes 5 frames of 96x64 and
    nothing else (no stick strip without --out), and says what it wrote."""
    if why := video.mp4_unavailable_reason():
        pytest.skip(why)
    out = tmp_path / "walk.mp4"
    before = sorted(p.name for p in gait_file.parent.iterdir())
    capsys.readouterr()
    assert main(["render", str(gait_file), "--video", str(out), "--steps", "1", "--fps", "10",
                 "--size", "96x64"]) == 0
    assert "5 frames at 10 fps, 96x64" in capsys.readouterr().out
    assert iio.imread(out, plugin="FFMPEG").shape == (5, 64, 96, 3)
    assert sorted(p.name for p in gait_file.parent.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"]


def test_cli_render_strip_and_video_together(gl, gait_file: Path, tmp_path: Path):
    """--out and --video together write both (0.5 s at 5 fps: frames at 0, 0.2 and 0.4 s); the
    stick strip keeps working."""
    png, gif = tmp_path / "s.png", tmp_path / "s.gif"
    assert main(["render", str(gait_file), "--out", str(png), "--frames", "12", "--video",
                 str(gif), "--steps", "1", "--fps", "5", "--size", "64x48"]) == 0
    assert png.stat().st_size > 5000 and iio.imread(gif, index=None).shape[:3] == (3, 48, 64)


def _bad_render_cases(tmp: Path, gait: Path) -> list[list[str]]:
    bad_json = tmp / "bad.json"
    bad_json.write_text("{not json")
    g = str(gait)
    return [
        ["render", g, "--video", str(tmp / "x.avi")],
        ["render", g, "--video", str(tmp / "x")],
        ["render", g, "--video", str(tmp / "nowhere" / "x.mp4")],
        ["render", g, "--video", str(tmp / "x.mp4"), "--steps", "0"],
        ["render", g, "--video", str(tmp / "x.mp4"), "--fps", "0"],
        ["render", g, "--video", str(tmp / "x.mp4"), "--fps", "nan"],
        ["render", g, "--video", str(tmp / "x.mp4"), "--fps", "400"],
        ["render", g, "--video", str(tmp / "x.gif"), "--fps", "60"],
        ["render", g, "--video", str(tmp / "x.mp4"), "--size", "97x64"],
        ["render", g, "--video", str(tmp / "x.mp4"), "--size", "8x8"],
        ["render", g, "--video", str(tmp / "x.mp4"), "--size", "wide"],
        ["render", g, "--video", str(tmp / "x.png"), "--out", str(tmp / "x.png")],
        ["render", g, "--out", str(tmp / "ok.png"), "--video", str(tmp / "x.webm")],
        ["render", str(tmp / "missing.json"), "--video", str(tmp / "x.mp4")],
        ["render", str(bad_json), "--video", str(tmp / "x.mp4")],
        ["view", str(tmp / "missing.json")],
        ["view", str(bad_json)],
        ["view", g, "--steps", "0"],
    ]


def test_bad_render_and_view_inputs(gait_file: Path, tmp_path: Path, capsys):
    """Bad input (unknown extension, missing folder, zero steps, bad rate or size, unreadable
    gait file) gets one line on stderr and exit status 2, and nothing is written, not even the
    stick strip asked for beside a bad video."""
    for argv in _bad_render_cases(tmp_path, gait_file):
        before = sorted(p.name for p in tmp_path.iterdir())
        capsys.readouterr()
        rc = main(argv)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2, (argv, rc, err)
        assert len(lines) == 1 and lines[0].startswith("edagait: error: "), (argv, err)
        assert sorted(p.name for p in tmp_path.iterdir()) == before, argv


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="GLFW needs X11 or Wayland "
                    "only on Linux")
def test_render_without_any_gl_backend_exits_2_in_one_line(gait_file: Path, tmp_path: Path):
    """With a GL backend that cannot start here (MUJOCO_GL=glfw and no display), `render
    --video` exits with status 2 and one line naming MUJOCO_GL, before writing anything (a
    fresh process: mujoco picks its backend when it is imported)."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"
    proc = subprocess.run([sys.executable, "-m", "edagait_jax.cli", "render", str(gait_file),
                           "--video", str(tmp_path / "x.mp4"), "--out", str(tmp_path / "s.png")],
                          env=env, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("edagait: error: no OpenGL backend"), lines
    assert "MUJOCO_GL=glfw" in lines[0] and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(sys.platform in ("darwin", "win32"), reason="DISPLAY is an X11/Wayland "
                    "variable; the viewer reports a missing display itself there")
def test_view_without_a_display_exits_2_in_one_line(gait_file: Path, monkeypatch, capsys):
    """`view` on a machine without a display (neither DISPLAY nor WAYLAND_DISPLAY) prints one
    line naming the problem and exits with status 2: no traceback, no window attempted."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    capsys.readouterr()
    assert main(["view", str(gait_file)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("edagait: error: view needs a display")
    assert "DISPLAY" in lines[0] and "render" in lines[0] and "Traceback" not in err


@pytest.mark.skipif(viewer.display_unavailable_reason() is not None,
                    reason=f"no display for the viewer: {viewer.display_unavailable_reason()}")
def test_view_plays_in_real_time(gait_file: Path):
    """On a display, view_gait opens the viewer, steps the gait in about real time and draws
    the ZMP overlay, until the window is closed."""
    cfg = RunConfig()
    seen = {}

    def close_soon(viewer):
        def later():
            time.sleep(1.5)
            with viewer.lock():
                seen["ngeom"] = viewer.user_scn.ngeom
                seen["time"] = viewer.d.time
            viewer.close()

        threading.Thread(target=later, daemon=True).start()

    viewer.view_gait(cfg, nominal_decision(cfg.spec, cfg.gait), steps=100, on_start=close_soon)
    assert seen["ngeom"] == video.OVERLAY_GEOMS
    assert 0.5 < seen["time"] < 2.0


@pytest.mark.parametrize("cmd", [["render"], ["view"]])
def test_help(cmd, capsys):
    """render and view explain themselves with an example."""
    assert main([*cmd, "--help"]) == 0
    out = capsys.readouterr().out
    assert "usage: edagait" in out and "example" in out


# ----------------------------------------------------------------------------------------------
# The stick strip.


@pytest.mark.parametrize("count, rows, cols", [(10, 2, 5), (8, 1, 8), (17, 3, 6), (3, 1, 3),
                                               (1, 1, 1)])
def test_stick_strip_rows_common_range_and_no_repeated_end(count, rows, cols):
    """The strip has ceil(count / 8) rows of at most 8 panels, every panel over the same x
    range, and instants k * 2T / count of the cycle (k < count): the cycle's end, the first
    pose again, is not drawn twice."""
    cfg = RunConfig()
    traj = plots.simulate_dense(cfg, nominal_decision(cfg.spec, cfg.gait))
    fig = plots.stick_figure(cfg, traj, count)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == count and len(fig.axes) == rows * cols
    assert {ax.get_subplotspec().rowspan.start for ax in shown} == set(range(rows))
    assert len({ax.get_xlim() for ax in shown}) == 1
    times = np.asarray(traj.time)
    picks, t0 = plots.stick_picks(cfg, times, count)
    cycle = 2 * cfg.gait.step_time
    np.testing.assert_allclose(times[picks] - t0, np.arange(count) * cycle / count,
                               atol=cfg.spec.timestep)
    assert times[picks[-1]] - t0 <= cycle - cycle / count + cfg.spec.timestep
    assert [ax.get_title() for ax in shown] == [f"t={t - t0:.2f} s" for t in times[picks]]
    plt.close(fig)
