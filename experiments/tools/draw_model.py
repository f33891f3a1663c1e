"""Draw the sagittal biped model with its dimensions, masses and angle conventions.

    python experiments/tools/draw_model.py [--out docs/figures/model.png]

The drawing is computed from the model itself (BipedSpec -> planar forward kinematics, the same
code the ZMP uses), in the nominal gait's first key pose.
"""

import argparse

import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig, make_initial_state, nominal_decision
from edagait_jax.biped.kinematics import make_forward_kinematics
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.stats import pyplot, save_figure

MAKES = "docs/figures/model.png, the drawing of docs/model.md"


def joints(spec, q):
    """Hip, knee, ankle positions of both legs for qpos q (x, z)."""
    def rot(t, p):
        return np.array([np.cos(t) * p[0] + np.sin(t) * p[1], -np.sin(t) * p[0] + np.cos(t) * p[1]])
    root, pitch = np.asarray(q[:2]), float(q[2])
    out = []
    for leg in (0, 1):
        hip, knee, _ = (float(v) for v in q[3 + 3 * leg: 6 + 3 * leg])
        tt = pitch - hip
        ts = tt + knee
        k = root + rot(tt, (0.0, -spec.thigh_length))
        a = k + rot(ts, (0.0, -spec.shank_length))
        out.append((root, k, a))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, epilog=f"Makes {MAKES}.",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/figures/model.png")
    a = ap.parse_args(argv)
    spec, gait = BipedSpec(), GaitConfig()
    x = nominal_decision(spec, gait)
    qpos, _ = make_initial_state(spec, gait)(jnp.asarray(x))
    qpos = np.asarray(qpos)
    kin = make_forward_kinematics(spec)(jnp.asarray(qpos))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 7))
    hip = qpos[:2]
    top = hip + np.array([np.sin(qpos[2]), np.cos(qpos[2])]) * spec.torso_length
    ax.plot(*np.c_[hip, top], color="0.3", lw=10, solid_capstyle="butt")
    colors = ("tab:blue", "tab:red")
    feet = np.asarray(kin.foot_points)
    for leg, (h, k, an) in enumerate(joints(spec, qpos)):
        c = colors[leg]
        ax.plot(*np.c_[h, k, an].reshape(2, 3), color=c, lw=4, marker="o", ms=7)
        heel, toe = feet[2 * leg], feet[2 * leg + 1]
        sole = np.array([[heel[0] - spec.contact_radius, 0.0], [toe[0] + spec.contact_radius, 0.0]])
        ax.plot(*np.c_[an, sole[0], sole[1], an], color=c, lw=2.5)
        for p in (heel, toe):
            ax.add_patch(plt.Circle(p, spec.contact_radius, color="k", zorder=5))
    com = np.asarray(kin.com)
    ax.scatter(com[:, 0], com[:, 1], marker="x", color="k", zorder=6, label="link centres of mass")
    ax.axhline(0, color="0.5", lw=1)
    ax.fill_between([-0.15, 0.15], -0.02, 0, color="0.9")
    txt = dict(fontsize=8.5)
    ax.annotate(f"torso L3 = {spec.torso_length * 100:.0f} cm, M3 = {spec.torso_mass} kg",
                top + [0.012, -0.08], **txt)
    h, k, an = joints(spec, qpos)[1]
    ax.annotate(f"thigh L1 = {spec.thigh_length * 100:.0f} cm, M1 = {spec.thigh_mass} kg",
                (h + k) / 2 + [0.02, 0], **txt)
    ax.annotate(f"shank L2 = {spec.shank_length * 100:.0f} cm, M2 = {spec.shank_mass} kg",
                (k + an) / 2 + [0.02, 0], **txt)
    ax.annotate(f"foot: ankle height L0 = {spec.ankle_height * 100:.0f} cm,\n"
                f"length {spec.foot_length * 100:.0f} cm, M0 = {spec.foot_mass} kg",
                (an[0] + 0.03, 0.012), **txt)
    ax.annotate("heel / toe contact spheres (the only contacts,\none contact sensor each)",
                (-0.16, -0.027), fontsize=7.5)
    ax.annotate("planar root: x, z, pitch at the hip axis\n(pitch > 0 leans forward)",
                (-0.165, 0.2), fontsize=8)
    ax.annotate("hip > 0: flexion (thigh forward)\nknee > 0: flexion\nankle > 0: dorsiflexion "
                "(toes up)\nservos: kp 20 N*m/rad, |tau| <= 2.94 N*m", (0.03, 0.36), fontsize=8,
                bbox=dict(fc="white", ec="0.7"))
    ax.set_aspect("equal")
    ax.set_xlim(-0.17, 0.22)
    ax.set_ylim(-0.035, 0.43)
    ax.set_xlabel("x (m), forward")
    ax.set_ylabel("z (m)")
    ax.set_title("Sagittal Robo-Erectus model (paper's section VI), first key pose\n"
                 "blue: left leg (swing), red: right leg (stance); "
                 "hip width Lh = 10 cm (out of plane)",
                 fontsize=9.5)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    print(f"wrote {save_figure(fig, a.out)}")


if __name__ == "__main__":
    main()
