"""The interactive viewer: a gait file played in ``mujoco.viewer`` in real time, as it plays
in :mod:`edagait_jax.runs.video` (the same model, initial state and servo targets), with the
stable region, the desired ZMP and the ZMP drawn on the floor (``edagait view``).
"""

from __future__ import annotations

import os
import sys
import time
import warnings

import numpy as np

from edagait_jax.config import RunConfig
from edagait_jax.runs.gaitfile import one_cycle
from edagait_jax.runs.video import (
    RenderUnavailable,
    VideoError,
    draw_zmp,
    follow_camera,
    scene_model,
    trajectory_at,
    zmp_of,
)

__all__ = ["display_unavailable_reason", "view_gait"]


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def display_unavailable_reason() -> str | None:
    """None where ``mujoco.viewer`` can open a window, else one line saying why not.

    The viewer ends the whole process when GLFW cannot start (no exception to catch), so on
    Linux and the BSDs this looks for DISPLAY or WAYLAND_DISPLAY and asks GLFW to start first.
    """
    if sys.platform in ("darwin", "win32"):
        return None  # the viewer itself raises there (macOS: run under mjpython)
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "view needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set"
    try:
        import glfw
    except ImportError as e:
        return f"view needs the glfw package ({_one_line(e)})"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ok = glfw.init()
    if not ok:
        why = "; ".join(" ".join(str(w.message).split()) for w in caught) or "glfw.init() failed"
        return f"view cannot open a window on this display ({why})"
    glfw.terminate()
    return None


def view_gait(cfg: RunConfig, decision: np.ndarray, steps: int = 100, *,
              on_start=None) -> None:
    """Plays ``decision [D]`` in the interactive ``mujoco.viewer`` in real time, as its gait file
    plays, with the ZMP and the stable region drawn on the floor; after ``steps`` steps it starts
    again from the initial state, until the window is closed. ``on_start(viewer)`` is called
    once the window is open (the command line prints a line there; tests close the window).

    Raises RenderUnavailable (one line) where no window can be opened.
    """
    if not (isinstance(steps, int) and steps >= 1):
        raise VideoError(f"steps must be an integer >= 1, got {steps!r}")
    if why := display_unavailable_reason():
        raise RenderUnavailable(why)
    import mujoco.viewer

    model = scene_model(cfg.spec)  # the display model: the same physics (tests/test_video.py)
    data = mujoco.MjData(model)
    cyc = one_cycle(cfg, decision)
    targets, dt = cyc["targets"], cfg.spec.timestep
    n = steps * cfg.gait.control_steps_per_step(dt)
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    zeros = [np.zeros((1, m)) for m in (model.nq, model.nv, model.nv, model.nsensordata)]
    zmp_of(cfg, trajectory_at(cfg.spec, np.zeros(1), *zeros))  # compiled before the window opens

    def restart():
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:] = cyc["qpos"], cyc["qvel"]
        mujoco.mj_forward(model, data)

    restart()
    try:
        viewer = mujoco.viewer.launch_passive(model, data, show_left_ui=False,
                                              show_right_ui=False)
    except Exception as e:  # macOS outside mjpython, a display that refuses the window
        raise RenderUnavailable(f"view cannot open the MuJoCo viewer: {_one_line(e)}") from None
    with viewer:
        with viewer.lock():
            viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            viewer.cam.trackbodyid = torso
            free = follow_camera(cfg.spec)
            viewer.cam.azimuth, viewer.cam.elevation = free.azimuth, free.elevation
            viewer.cam.distance = free.distance
        if on_start is not None:
            on_start(viewer)
        k, wall0 = 0, time.perf_counter()
        while viewer.is_running():
            tick = time.perf_counter()
            due = min(n, int((tick - wall0) / dt))
            with viewer.lock():
                before = None
                while k < due:
                    before = (data.time, data.qpos.copy(), data.qvel.copy())
                    data.ctrl[:] = targets[k % len(targets)]
                    mujoco.mj_step(model, data)
                    k += 1
                if before is not None:
                    t, q, v = before
                    z = zmp_of(cfg, trajectory_at(cfg.spec, [t], q[None], v[None],
                                                 ((data.qvel - v) / dt)[None],
                                                 data.sensordata[None]))
                    viewer.user_scn.ngeom = 0
                    draw_zmp(viewer.user_scn, cfg.spec, float(z["zmp"][0]), float(z["lo"][0]),
                             float(z["hi"][0]), float(z["desired"][0]),
                             bool(z["supported"][0]))
                if k >= n:
                    restart()
                    k, wall0 = 0, time.perf_counter()
            viewer.sync()
            time.sleep(max(0.0, tick + 1 / 60 - time.perf_counter()))  # about 60 syncs a second
