"""Tests of the gait video (edagait_jax.runs.video): the mp4 and gif writer, the playback and its
rendering through mujoco.Renderer, ``edagait render --video``, ``edagait view`` and the video of
every run.

Rendering needs an OpenGL backend (EGL from Mesa on a CPU machine); the tests that render are
skipped, with the reason, only where none can be created. Everything is small: a step or two,
thumbnails, a two-generation run.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from edagait_jax.cli import main
from edagait_jax.config import RunConfig
from edagait_jax.runs import video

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


@pytest.mark.parametrize("flag, expect", [("--no-figures", ()), ("--no-video", PNGS)])
def test_no_figures_and_no_video(tmp_path: Path, flag, expect):
    """--no-figures writes no figure and no video; --no-video writes the PNGs only."""
    out = tmp_path / "run"
    assert main(["optimize", *TINY, flag, "--out", str(out)]) == 0
    figures = out / "figures"
    found = sorted(p.name for p in figures.iterdir()) if figures.is_dir() else []
    assert found == sorted(expect)
