"""Video of a gait: its gait file played in plain MuJoCo and drawn by MuJoCo's own renderer.

:func:`render_video` plays a gait as its ``best_gait.json`` plays (initial state, then ``ctrl =
targets[k % num_targets]`` and ``mj_step`` at every control step, on the model the long replay
uses, :func:`edagait_jax.sim.replay.long_replay`), and renders it offscreen with
:class:`mujoco.Renderer` at ``fps`` frames per simulated second (real time): a camera that follows
the torso, a checkered floor, and on the floor the planned stable region (eq. 11, green), its
middle line (the desired ZMP) and the ZMP of eq. 9 (red inside the region, yellow outside), the
series Fig. 6 draws (:func:`edagait_jax.plots.zmp_series`). It is written as mp4 (imageio with its
ffmpeg plugin, which bundles an ffmpeg binary) or gif (Pillow), both of the ``viz`` extra, through
a temporary file in the same folder renamed at the end, so a crash leaves no half-written video
and the file that was there, if any, as it was; writing removes nothing but its own temporary
file. :func:`run_video` is the short clip of every run (``figures/gait.mp4``), which reports why
instead of raising when it cannot be made (and drops the run's own older clip that it does not
replace). :mod:`edagait_jax.runs.viewer` plays the same playback in the interactive viewer.

OpenGL: mujoco picks its backend from ``MUJOCO_GL`` when it is imported. Where the user set none,
:func:`select_gl_backend` sets ``MUJOCO_GL=egl`` (headless; Mesa provides EGL on a machine
without a GPU) and lets mujoco pick again, before any GL context exists; a value the user set is
left as it is, and an invalid one (``MUJOCO_GL=foo``, which mujoco refuses at its import) was
removed before mujoco was imported and makes rendering refuse in one line.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import math
import os
import secrets
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from edagait_jax.biped.model import build_mjcf, load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.config import RunConfig
from edagait_jax.runs.files import FIGURES_DIR, RunError, check_out_file
from edagait_jax.runs.gaitfile import one_cycle

__all__ = [
    "VIDEO_SUFFIXES", "DEFAULT_STEPS", "DEFAULT_FPS", "DEFAULT_SIZE", "RUN_VIDEO_FILE",
    "RUN_VIDEO_FALLBACK", "RUN_VIDEO_STEPS", "RUN_VIDEO_SIZE", "VideoError",
    "RenderUnavailable", "Playback", "select_gl_backend", "gl_unavailable_reason",
    "mp4_unavailable_reason", "check_video_path", "frame_count", "play_gait", "playback",
    "trajectory_at", "zmp_of", "draw_zmp", "scene_model", "follow_camera", "SceneRenderer",
    "gif_delays_ms", "write_video", "render_playback", "check_render", "render_video",
    "run_video",
]

VIDEO_SUFFIXES = (".mp4", ".gif")
DEFAULT_STEPS = 6  # gait steps in a rendered video (three two-step cycles)
DEFAULT_FPS = 30.0
DEFAULT_SIZE = (640, 480)  # width, height
RUN_VIDEO_FILE = "gait.mp4"  # RUN_DIR/figures/; the gif below where mp4 cannot be written
RUN_VIDEO_FALLBACK = "gait.gif"
RUN_VIDEO_STEPS = 4  # two cycles, 2 s at the default timing
RUN_VIDEO_SIZE = (480, 360)
MAX_SIZE = 4096
MIN_GIF_DELAY_MS = 20  # browsers play shorter GIF frame delays at 100 ms
MAX_GIF_BYTES = 2**31  # the RGB frames a gif holds before it is written
MP4_QUALITY = 6  # imageio's 0-10 scale (libx264 crf 20)

# Scene decorations, RGBA.
FLOOR_RGB = ((0.84, 0.84, 0.80), (0.72, 0.72, 0.68), (0.55, 0.55, 0.52))  # two squares, edges
SKY_RGB = ((0.62, 0.74, 0.86), (0.96, 0.96, 0.96))
REGION_RGBA = (0.15, 0.72, 0.30, 0.45)
DESIRED_RGBA = (0.05, 0.40, 0.12, 1.0)
ZMP_IN_RGBA = (0.85, 0.08, 0.08, 1.0)
ZMP_OUT_RGBA = (1.0, 0.82, 0.0, 1.0)
OVERLAY_GEOMS = 3  # region, desired ZMP, ZMP


class VideoError(RunError):
    """Bad input for a video (path, extension, size, frame rate); one line, exit status 2."""


class RenderUnavailable(VideoError):
    """What rendering needs is missing here: an OpenGL backend, the ffmpeg binary, a display."""


@contextlib.contextmanager
def _quiet_subprocess():
    """imageio-ffmpeg starts ffmpeg through subprocess (fork, then exec at once in C); JAX warns
    about any fork of its multithreaded process, which here is a false alarm."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                category=RuntimeWarning)
        yield


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


# ----------------------------------------------------------------------------------------------
# What the machine offers.


def select_gl_backend() -> str:
    """The OpenGL backend ``mujoco.Renderer`` uses: ``MUJOCO_GL`` as the user set it, else egl.

    mujoco reads ``MUJOCO_GL`` once, when it is imported (here long before a video is asked
    for); with the variable unset it chose glfw, which needs a display. So where it is unset this
    sets it to ``egl`` and reloads mujoco's GL-context module, the one place that choice is
    made, before any context exists. Raises RenderUnavailable where the user's value was
    invalid (the package removed it before mujoco was imported: :mod:`edagait_jax._mujoco_gl`).
    """
    from edagait_jax import _mujoco_gl

    if _mujoco_gl.ignored is not None:  # removed at import: mujoco would have refused it
        raise RenderUnavailable(_mujoco_gl.invalid_message(_mujoco_gl.ignored))
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen
    os.environ["MUJOCO_GL"] = "egl"
    from mujoco.rendering.classic import gl_context

    importlib.reload(gl_context)
    return "egl"


def _tiny_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>')


@functools.cache
def gl_unavailable_reason() -> str | None:
    """None where an offscreen GL context can be created, else one line saying why not (asked
    once a process)."""
    try:
        with SceneRenderer(_tiny_model(), 16, 16):
            return None
    except RenderUnavailable as e:
        return str(e)


def mp4_unavailable_reason() -> str | None:
    """None where imageio can write mp4 (imageio-ffmpeg and its ffmpeg binary), else why not
    (without the viz extra: one line naming it)."""
    from edagait_jax._extras import missing

    if why := missing("videos", ("imageio", "imageio_ffmpeg")):
        return why
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg
    except ImportError as e:
        return f"mp4 needs imageio and imageio-ffmpeg ({_one_line(e)}); a .gif needs only Pillow"
    try:
        with _quiet_subprocess():
            imageio_ffmpeg.get_ffmpeg_exe()
    except (RuntimeError, OSError) as e:
        return f"imageio-ffmpeg finds no ffmpeg binary ({_one_line(e)}); a .gif needs only Pillow"
    return None


# ----------------------------------------------------------------------------------------------
# Checking the request.


def check_video_path(path: Path) -> Path:
    """``path`` if a video may be written there (.mp4 or .gif, in an existing, writable folder,
    not a folder itself: :func:`edagait_jax.runs.files.check_out_file`); raises VideoError
    otherwise. Creates nothing."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise VideoError(f"{path}: unknown video extension {path.suffix or '(none)'!r}; use "
                         f"{' or '.join(VIDEO_SUFFIXES)}")
    return check_out_file(path, "", error=VideoError)


def _check_request(path: Path, fps: float, width: int, height: int, dt: float,
                   frames: int) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise VideoError(f"frame rate must be > 0, got {fps}")
    if fps > 1.0 / dt + 1e-9:
        raise VideoError(f"frame rate {fps:g} is above the simulation's {1 / dt:g} steps/s")
    if not (16 <= width <= MAX_SIZE and 16 <= height <= MAX_SIZE):
        raise VideoError(f"video size must be 16-{MAX_SIZE} pixels a side, got {width}x{height}")
    if path.suffix.lower() == ".mp4" and (width % 2 or height % 2):
        raise VideoError(f"{path}: mp4 (yuv420p) needs an even width and height, got "
                         f"{width}x{height}")
    if path.suffix.lower() == ".gif" and 1000.0 / fps < MIN_GIF_DELAY_MS:
        raise VideoError(f"{path}: a gif plays at most {1000 // MIN_GIF_DELAY_MS} frames/s "
                         f"(browsers slow shorter frame delays down), got {fps:g}; use an .mp4")
    if path.suffix.lower() == ".gif" and frames * width * height * 3 > MAX_GIF_BYTES:
        raise VideoError(f"{path}: {frames} frames of {width}x{height} are too many for a gif "
                         f"(its frames are held in memory until it is written); use an .mp4")


def frame_count(cfg: RunConfig, steps: int, fps: float) -> int:
    """Frames of a ``steps``-step video at ``fps`` (real time): one every ``1/fps`` s of the
    ``steps * step_time`` seconds from t = 0 (the end pose, the start of the next step, is not
    a frame of it)."""
    return _frames_in(steps * cfg.gait.step_time, fps)


def _frames_in(duration: float, fps: float) -> int:
    """Frames at t = f / fps < duration (at least one)."""
    return max(1, math.ceil(duration * fps - 1e-9))


# ----------------------------------------------------------------------------------------------
# The playback and its ZMP.


class Playback(NamedTuple):
    """A gait at the frames of its video ``[F]``, one every ``1/fps`` s of simulated time."""

    time: np.ndarray  # [F] s, the simulation time of each frame
    qpos: np.ndarray  # [F, 9] root x, z, pitch, then the joints
    zmp: np.ndarray  # [F] ZMP x (eq. 9), m
    lo: np.ndarray  # [F] planned stable region (eq. 11), lower x bound, m
    hi: np.ndarray  # [F] upper x bound, m
    desired: np.ndarray  # [F] desired ZMP, the middle of the region, m
    supported: np.ndarray  # [F] bool: the floor bears the robot (the ZMP is defined)


@functools.lru_cache(maxsize=4)
def _trajectory_fn(spec: BipedSpec):
    """The shared Samples -> Trajectory function (one rollout, no P axis), jitted."""
    import jax

    from edagait_jax.sim.trajectory import make_trajectory_fn

    return jax.jit(make_trajectory_fn(spec, load_model(spec)))


def trajectory_at(spec: BipedSpec, time_, qpos, qvel, qacc, sensordata):
    """A Trajectory ``[S]`` of raw MuJoCo samples, through the simulators' own function."""
    from edagait_jax.sim.trajectory import Samples

    f32 = lambda a: np.asarray(a, np.float32)  # what the simulators hand over
    samples = Samples(time=f32(time_), qpos=f32(qpos), qvel=f32(qvel), qacc=f32(qacc),
                      sensordata=f32(sensordata), unstable=np.asarray(False))
    return _trajectory_fn(spec)(samples)


def zmp_of(cfg: RunConfig, traj) -> dict[str, np.ndarray]:
    """The ZMP series of a Trajectory ``[S]`` (:func:`edagait_jax.plots.zmp_series`, what the
    metrics and Fig. 6 use), and where the floor bears the robot."""
    from edagait_jax import plots

    z = plots.zmp_series(cfg, traj)
    weight = float(np.sum(cfg.spec.link_masses)) * 9.81
    # The floor's normal force; where it is small the ZMP is undefined (flight), as in Fig. 6.
    z["supported"] = (np.asarray(z["fz"]) > 0.2 * weight) & np.isfinite(z["zmp"])
    return z


def play_gait(cfg: RunConfig, decision: np.ndarray, steps: int):
    """Plays ``decision [D]`` for ``steps`` steps as its gait file plays, in plain MuJoCo on the
    long replay's model; returns the Trajectory at every control step ``[steps * T / dt]``.

    The samples are what :class:`~edagait_jax.sim.native.NativeRollout` records: the state
    before each step, the sensors MuJoCo computes at it, and the acceleration realized over it.
    """
    if not (isinstance(steps, int | np.integer) and steps >= 1):
        raise VideoError(f"steps must be an integer >= 1, got {steps!r}")
    model = load_model(cfg.spec)
    data = mujoco.MjData(model)
    cyc = one_cycle(cfg, decision)
    targets = cyc["targets"]
    dt = cfg.spec.timestep
    n = steps * cfg.gait.control_steps_per_step(dt)
    qpos = np.empty((n + 1, model.nq))
    qvel = np.empty((n + 1, model.nv))
    sensors = np.empty((n, model.nsensordata))
    data.qpos[:], data.qvel[:] = cyc["qpos"], cyc["qvel"]
    qpos[0], qvel[0] = data.qpos, data.qvel
    for k in range(n):
        data.ctrl[:] = targets[k % len(targets)]
        mujoco.mj_step(model, data)  # computes the sensors at the state before the step
        qpos[k + 1], qvel[k + 1], sensors[k] = data.qpos, data.qvel, data.sensordata
    return trajectory_at(cfg.spec, np.arange(n) * dt, qpos[:-1], qvel[:-1],
                       np.diff(qvel, axis=0) / dt, sensors)


def playback(cfg: RunConfig, traj, fps: float) -> Playback:
    """The frames of a Trajectory recorded at every control step (:func:`play_gait`, or
    :func:`edagait_jax.plots.simulate_dense`): one every ``1/fps`` s from t = 0 while t is
    below its duration (:func:`frame_count`)."""
    time_ = np.asarray(traj.time, np.float64)
    dt = cfg.spec.timestep
    if time_.size > 1 and not np.allclose(np.diff(time_), dt, rtol=1e-3):
        raise ValueError("playback needs a trajectory recorded at every control step")
    frames = _frames_in(time_.size * dt, fps)
    idx = np.minimum(np.round(np.arange(frames) / (fps * dt)).astype(int), time_.size - 1)
    z = zmp_of(cfg, traj)
    f64 = lambda k: np.asarray(z[k], np.float64)[idx]
    return Playback(time=time_[idx], qpos=np.asarray(traj.qpos, np.float64)[idx],
                    zmp=f64("zmp"), lo=f64("lo"), hi=f64("hi"), desired=f64("desired"),
                    supported=np.asarray(z["supported"])[idx])


# ----------------------------------------------------------------------------------------------
# Rendering.


@functools.lru_cache(maxsize=4)
def _scene_mjcf(spec: BipedSpec) -> str:
    """The robot's MJCF for display: a checkered floor, a sky, a light that follows the robot.

    Only visual elements change (textures, a material, the light's mode); the physics is the
    model's own, and the video's physics runs on :func:`load_model`'s model anyway.
    """
    s = mujoco.MjSpec.from_string(build_mjcf(spec))
    rgb1, rgb2, mark = FLOOR_RGB
    s.add_texture(name="edagait_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                  builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=rgb1, rgb2=rgb2,
                  mark=mujoco.mjtMark.mjMARK_EDGE, markrgb=mark, width=256, height=256)
    s.add_texture(name="edagait_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                  builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=SKY_RGB[0],
                  rgb2=SKY_RGB[1], width=64, height=64)
    mat = s.add_material(name="edagait_grid")
    textures = list(mat.textures)
    textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "edagait_grid"
    mat.textures = textures
    mat.texrepeat = [10.0, 10.0]  # 0.1 m squares
    mat.texuniform = True
    floor = s.geom("floor")
    floor.material = "edagait_grid"
    floor.rgba = [1.0, 1.0, 1.0, 1.0]
    for light in s.lights:
        light.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    s.visual.headlight.ambient = [0.35, 0.35, 0.35]
    s.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    s.visual.quality.shadowsize = 2048
    return s.to_xml()


def scene_model(spec: BipedSpec) -> mujoco.MjModel:
    """A fresh display model of the robot (:func:`_scene_mjcf`)."""
    return mujoco.MjModel.from_xml_string(_scene_mjcf(spec))


def _add_geom(scene: mujoco.MjvScene, kind, size, pos, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.asarray(size, np.float64),
                        np.asarray(pos, np.float64), np.eye(3).ravel(),
                        np.asarray(rgba, np.float32))
    scene.ngeom += 1


def draw_zmp(scene: mujoco.MjvScene, spec: BipedSpec, zmp: float, lo: float, hi: float,
             desired: float, supported: bool) -> None:
    """Adds the stable region, the desired ZMP and the ZMP of one frame to ``scene``.

    The model is planar (x along the walk, z up), so they lie on the floor in a lane just in
    front of the feet (on the camera's side, -y), where the feet do not hide them.
    """
    half_y = 0.03
    y = -(spec.hip_width / 2 + spec.foot_width / 2 + 0.01 + half_y)
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, [max((hi - lo) / 2, 1e-4), half_y, 0.0005],
              [(lo + hi) / 2, y, 0.0006], REGION_RGBA)
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, [0.0015, half_y, 0.0007],
              [desired, y, 0.0012], DESIRED_RGBA)
    if supported:
        r = 0.009
        x = float(np.clip(zmp, lo - 0.1, hi + 0.1))  # as Fig. 6 clips it
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [r, r, r], [x, y, r],
                  ZMP_IN_RGBA if lo <= zmp <= hi else ZMP_OUT_RGBA)


def follow_camera(spec: BipedSpec) -> mujoco.MjvCamera:
    """A free camera beside the robot (on -y, looking along +y: the walk goes left to right)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    height = spec.torso_length + spec.leg_length
    cam.azimuth, cam.elevation, cam.distance = 90.0, -12.0, 1.9 * height
    cam.lookat[:] = [0.0, -0.04, 0.44 * height]
    return cam


class SceneRenderer:
    """``mujoco.Renderer`` of a display model at ``width x height``; raises RenderUnavailable
    (one line) where no offscreen GL context can be created. Use as a context manager."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int):
        backend = select_gl_backend()
        self.model = model
        self.data = mujoco.MjData(model)
        g = model.vis.global_
        g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
        self.renderer = None
        with warnings.catch_warnings(record=True) as caught:  # GLFW reports through warnings
            warnings.simplefilter("always")
            try:
                self.renderer = mujoco.Renderer(model, height=height, width=width,
                                                max_geom=10000)
            except Exception as e:  # ImportError, RuntimeError, mujoco.FatalError, EGL errors
                error = e
        if self.renderer is None:
            said = "".join(f"{m}; " for m in dict.fromkeys(" ".join(str(w.message).split())
                                                          for w in caught))
            raise RenderUnavailable(
                f"no OpenGL backend for offscreen rendering (MUJOCO_GL={backend}): {said}"
                f"{_one_line(error)}; try MUJOCO_GL=egl, osmesa or glfw")
        for w in caught:  # anything else, as it came
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)

    def frame(self, qpos: np.ndarray, camera: mujoco.MjvCamera, decorate=None) -> np.ndarray:
        """The image ``[H, W, 3] uint8`` of configuration ``qpos``; ``decorate(scene)`` adds
        geoms after the model's own."""
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera)
        if decorate is not None:
            decorate(self.renderer.scene)
        return self.renderer.render()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _frames(renderer: SceneRenderer, spec: BipedSpec, play: Playback) -> Iterator[np.ndarray]:
    cam = follow_camera(spec)
    for f in range(len(play.time)):
        cam.lookat[0] = play.qpos[f, 0]  # follow the torso along the walk
        yield renderer.frame(play.qpos[f], cam, functools.partial(
            draw_zmp, spec=spec, zmp=play.zmp[f], lo=play.lo[f], hi=play.hi[f],
            desired=play.desired[f], supported=bool(play.supported[f])))


# ----------------------------------------------------------------------------------------------
# Writing.


def _write_mp4(frames: Iterable[np.ndarray], path: Path, fps: float) -> int:
    import imageio.v2 as iio

    writer = iio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                            pixelformat="yuv420p", quality=MP4_QUALITY, macro_block_size=2,
                            ffmpeg_log_level="error")
    count = 0
    with _quiet_subprocess():
        try:
            for frame in frames:
                writer.append_data(np.ascontiguousarray(frame))
                count += 1
        finally:
            writer.close()
    return count


def gif_delays_ms(count: int, fps: float) -> list[int]:
    """Per-frame GIF delays (ms, multiples of the format's 10 ms) whose running sums stay
    within 5 ms of real time (30 fps: 30, 40, 30, 30, 40, ...)."""
    ticks = np.round(np.arange(count + 1) * 100.0 / fps).astype(int)  # centiseconds
    return [int(d) * 10 for d in np.diff(ticks)]


def _write_gif(frames: Iterable[np.ndarray], path: Path, fps: float) -> int:
    from PIL import Image

    rgb = [np.ascontiguousarray(f) for f in frames]  # a gif is written at the end, all at once
    if not rgb:
        return 0
    # One palette for the whole clip: colours of up to eight frames across it, and the overlay's.
    fixed = [REGION_RGBA, DESIRED_RGBA, ZMP_IN_RGBA, ZMP_OUT_RGBA]
    picks = np.unique(np.linspace(0, len(rgb) - 1, min(8, len(rgb))).round().astype(int))
    mosaic = Image.fromarray(np.concatenate([rgb[i] for i in picks], axis=0))
    base = mosaic.quantize(colors=256 - len(fixed), dither=Image.Dither.NONE)
    colors = base.getpalette()[: 3 * (256 - len(fixed))]
    colors += [round(255 * c) for rgba in fixed for c in rgba[:3]]
    palette = Image.new("P", (1, 1))
    palette.putpalette(colors)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in rgb]
    # Pillow merges a frame identical to the one before into it (adding the delays).
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], loop=0,
                   duration=gif_delays_ms(len(images), fps), optimize=False)
    return len(images)


def write_video(frames: Iterable[np.ndarray], path: Path, fps: float) -> Path:
    """Writes ``frames`` (``[H, W, 3] uint8`` each) to ``path`` (.mp4 or .gif) at ``fps``.

    Written to a temporary file in the same folder and renamed over ``path`` once complete: an
    error or an interrupt removes the temporary file and leaves ``path`` as it was.
    """
    path = check_video_path(path)
    mp4 = path.suffix.lower() == ".mp4"
    _check_encoder(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.partial"
                         f"{path.suffix.lower()}")
    try:
        count = (_write_mp4 if mp4 else _write_gif)(frames, tmp, fps)
        if count == 0:
            raise VideoError(f"{path}: no frames to write")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # ours, and only there when something failed
    return path


def _check_writable(cfg: RunConfig, path: Path, fps: float, size: tuple[int, int],
                    frames: int) -> Path:
    path = check_video_path(path)
    _check_request(path, fps, *size, cfg.spec.timestep, frames)
    _check_encoder(path)
    return path


def _check_encoder(path: Path) -> None:
    """Raises RenderUnavailable where ``path``'s format cannot be written here: mp4 without
    imageio-ffmpeg (or its binary), gif without Pillow (both: the viz extra)."""
    from edagait_jax._extras import missing

    mp4 = path.suffix.lower() == ".mp4"
    if why := (mp4_unavailable_reason() if mp4 else missing("videos", ("PIL",))):
        raise RenderUnavailable(f"{path}: {why}")


def render_playback(cfg: RunConfig, play: Playback, path: Path, *, fps: float = DEFAULT_FPS,
                    size: tuple[int, int] = DEFAULT_SIZE, draft: bool = False) -> Path:
    """Renders the frames of ``play`` at ``size = (width, height)`` into ``path`` (.mp4 or
    .gif) at ``fps``; ``draft``: no antialiasing and coarser shadows (about twice as fast).
    Raises VideoError or RenderUnavailable before anything is written."""
    path = _check_writable(cfg, path, fps, size, len(play.time))
    model = scene_model(cfg.spec)
    if draft:
        model.vis.quality.offsamples = 0
        model.vis.quality.shadowsize = 1024
    with SceneRenderer(model, *size) as renderer:
        return write_video(_frames(renderer, cfg.spec, play), path, fps)


def render_video(cfg: RunConfig, decision: np.ndarray, path: Path, *,
                 steps: int = DEFAULT_STEPS, fps: float = DEFAULT_FPS,
                 size: tuple[int, int] = DEFAULT_SIZE) -> Path:
    """The gait ``decision [D]`` of robot ``cfg`` played for ``steps`` steps as its gait file
    plays (:func:`play_gait`), rendered at ``size = (width, height)`` and ``fps`` frames per
    simulated second (real time) into ``path`` (.mp4 or .gif). Raises VideoError (a bad
    request) or RenderUnavailable before anything is written."""
    check_render(cfg, path, steps=steps, fps=fps, size=size)
    play = playback(cfg, play_gait(cfg, decision, steps), fps)
    return render_playback(cfg, play, path, fps=fps, size=size)


def check_render(cfg: RunConfig, path: Path, *, steps: int = DEFAULT_STEPS,
                 fps: float = DEFAULT_FPS, size: tuple[int, int] = DEFAULT_SIZE) -> Path:
    """Raises VideoError for a video :func:`render_video` could not write (a bad path, rate,
    size or step count), RenderUnavailable where this machine cannot render or encode it."""
    if not (isinstance(steps, int | np.integer) and steps >= 1):
        raise VideoError(f"steps must be an integer >= 1, got {steps!r}")
    path = _check_writable(cfg, path, fps, size, frame_count(cfg, steps, fps) if fps > 0 else 0)
    if gl := gl_unavailable_reason():
        raise RenderUnavailable(gl)
    return path


def run_video(run_dir: Path, cfg: RunConfig, decision: np.ndarray,
              traj=None) -> tuple[Path | None, str]:
    """A run's short video, ``RUN_DIR/figures/gait.mp4`` (``gait.gif`` where mp4 cannot be
    written): the first :data:`RUN_VIDEO_STEPS` steps of the rollout that Fig. 6 and the stick
    strip draw (``traj``, :func:`edagait_jax.plots.simulate_dense`, computed if not given), in
    draft quality at :data:`RUN_VIDEO_SIZE`. Returns ``(path, "")`` or ``(None, why not)``;
    never raises for a video that could not be made. A video of the run's from before (a
    resumed run) that this one does not replace is removed: it shows another gait.
    """
    from edagait_jax import plots

    out = Path(run_dir) / FIGURES_DIR
    name = RUN_VIDEO_FILE if mp4_unavailable_reason() is None else RUN_VIDEO_FALLBACK
    written, why = None, ""
    try:
        if gl := gl_unavailable_reason():
            raise RenderUnavailable(gl)
        traj = plots.simulate_dense(cfg, decision) if traj is None else traj
        play = playback(cfg, traj, DEFAULT_FPS)
        keep = frame_count(cfg, RUN_VIDEO_STEPS, DEFAULT_FPS)
        play = Playback(*(a[:keep] for a in play))
        out.mkdir(parents=True, exist_ok=True)
        written = render_playback(cfg, play, out / name, fps=DEFAULT_FPS, size=RUN_VIDEO_SIZE,
                                  draft=True)
    except Exception as e:  # a run never fails because its video could not be made
        text = str(e) if isinstance(e, VideoError) else _one_line(e)
        why = f"no {FIGURES_DIR}/{name}: {' '.join(text.split())}"
    for stale in (out / RUN_VIDEO_FILE, out / RUN_VIDEO_FALLBACK):
        if stale != written and stale.is_file():
            stale.unlink()
    return written, why
