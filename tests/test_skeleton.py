"""The stick-figure skeleton (biped.kinematics.make_skeleton) against MuJoCo's own kinematics.

Law checked: the knee and ankle points of the planar chain are the shank and foot body origins
MuJoCo computes (mj_kinematics) for random configurations; the sole corners lie one sphere radius
outside the heel and toe contact spheres; and the figure module draws from the same function.
"""

import jax.numpy as jnp
import mujoco
import numpy as np

from edagait_jax import plots
from edagait_jax.biped.kinematics import SKELETON_POINTS, make_skeleton
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec


def test_skeleton_joints_are_mujocos_body_origins():
    spec = BipedSpec()
    model = load_model(spec)
    data = mujoco.MjData(model)
    skeleton = make_skeleton(spec)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.normal(0.0, 0.4, 9)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pts = skeleton(jnp.asarray(q, jnp.float32))
        assert set(pts) == set(SKELETON_POINTS)
        for body, point in (("shank_l", "knee_l"), ("foot_l", "ankle_l"), ("shank_r", "knee_r"),
                            ("foot_r", "ankle_r"), ("torso", "hip")):
            np.testing.assert_allclose(np.asarray(pts[point]), data.body(body).xpos[[0, 2]],
                                       atol=1e-6)
        for side in "lr":
            for corner, sphere in (("heel", "heel"), ("toe", "toe")):
                geom = data.geom(f"{sphere}_{side}").xpos[[0, 2]]
                gap = np.linalg.norm(np.asarray(pts[f"{corner}_{side}"]) - geom)
                np.testing.assert_allclose(gap, np.sqrt(2) * spec.contact_radius, rtol=1e-4)


def test_figures_draw_from_the_package_kinematics():
    q = np.random.default_rng(1).normal(0.0, 0.3, (3, 4, 9))
    pts = plots.joint_positions(BipedSpec(), q)
    one = make_skeleton(BipedSpec())(jnp.asarray(q[2, 1], jnp.float32))
    for k in SKELETON_POINTS:
        assert pts[k].shape == (3, 4, 2)
        np.testing.assert_allclose(pts[k][2, 1], np.asarray(one[k]), atol=1e-6)
