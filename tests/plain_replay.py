"""The tests' plain-MuJoCo player of a gait file: nothing but ``mujoco`` and the file's arrays.

A run directory's ``best_gait.json`` is played on its ``model.xml`` as docs/cli.md tells a user
to: set qpos/qvel to the initial state, then at control step k set ``ctrl = targets[k %
num_targets]`` and ``mj_step``. No edagait code is imported, so what the tests check is what any
player of the file gets.
"""

import json
import math
from pathlib import Path

import mujoco
import numpy as np


def replay_qpos(run_dir: Path, num_steps: int, gait_file: str = "best_gait.json") -> np.ndarray:
    """``qpos [num_steps * T / dt + 1, 9]``: the state before and after every control step."""
    gait = json.loads((Path(run_dir) / gait_file).read_text())
    model = mujoco.MjModel.from_xml_path(str(Path(run_dir) / "model.xml"))
    data = mujoco.MjData(model)
    data.qpos[:] = gait["initial_qpos"]
    data.qvel[:] = gait["initial_qvel"]
    targets = np.asarray(gait["targets"])
    qpos = [data.qpos.copy()]
    for k in range(round(num_steps * gait["step_time"] / gait["dt"])):
        data.ctrl[:] = targets[k % len(targets)]
        mujoco.mj_step(model, data)
        qpos.append(data.qpos.copy())
    return np.asarray(qpos)


def steps_walked(run_dir: Path, num_steps: int) -> tuple[int, float]:
    """``(whole steps walked before a fall, distance in m by then)`` of the replay: a fall is the
    hip below 70 % of its start height, |torso pitch| >= 45 degrees or a non-finite state."""
    gait = json.loads((Path(run_dir) / "best_gait.json").read_text())
    per_step = round(gait["step_time"] / gait["dt"])
    qpos = replay_qpos(run_dir, num_steps)
    z0, x0 = qpos[0, 1], qpos[0, 0]
    for k in range(1, len(qpos)):
        q = qpos[k]
        if not (np.all(np.isfinite(q)) and q[1] > 0.7 * z0 and abs(q[2]) < math.pi / 4):
            return (k - 1) // per_step, float(q[0] - x0)
    return num_steps, float(qpos[-1, 0] - x0)
