"""The Drake contact matched to MuJoCo's, measured on the robot standing, and checked.

    python experiments/studies/contact_calibration.py --out docs/data/contact_calibration.json

1. The procedure of edagait_jax.sim.contact_match (the library's default contact of
   ``edagait transfer``): the robot in the nominal gait's initial state, its first servo targets
   held, settles for 1 s in MuJoCo; the stiffness is the least-squares fit of each foot
   sphere's normal force against its penetration, the Hunt-Crossley dissipation comes from
   MuJoCo's contact damping of a vertical motion (central difference of the total normal force
   in the vertical velocity). Repeated with other settling times and differences, to show the
   numbers do not hang on them.
2. Static check: Drake, with the matched values, stands in the same pose for the same time;
   each sphere's penetration (Drake's state put through MuJoCo's kinematics) against MuJoCo's.
3. Dynamic check: each engine's robot at rest (Drake's settled with the contact tried) is
   given a downward velocity of --drop m/s and both run 0.25 s with the targets held; the RMS
   difference of the hip height below each one's rest, over a grid of Drake stiffness (0.1x
   to 4x the matched one) and dissipation (the matched one, 0, 20 and 40 s/m), and the
   closest cell.

Needs the drake extra. Prints a summary and writes the JSON of --out.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from edagait_jax.biped.gait import GaitConfig, nominal_decision
from edagait_jax.biped.model import FOOT_POINTS, load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim.contact_match import matched_contact, standing_state, vertical_dof
from edagait_jax.sim.controls import make_cycle_fn

# The dynamic check's grid: stiffness multiples of the matched one, dissipations besides it.
DROP_SCALES = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
DROP_DISSIPATIONS = (0.0, 20.0, 40.0)
MAKES = "the contact calibration of docs/transfer.md (docs/data/contact_calibration.json)"


def _sphere_penetrations(model, qpos) -> np.ndarray:
    """Each foot sphere's penetration (m, positive in the floor) at ``qpos``, by MuJoCo's
    kinematics."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    return np.array([model.geom(p).size[0] - d.geom(p).xpos[2] for p in FOOT_POINTS])


def _drake_run(model, contact, qpos, qvel, ctrl, n: int) -> np.ndarray:
    """``[n, nq]``: Drake's qpos over ``n`` steps from ``(qpos, qvel)``, ``ctrl`` held."""
    from edagait_jax.sim.drake import build_plant

    plant = build_plant(model, contact)
    plant.set_state(qpos, qvel)
    out = np.empty((n, model.nq))
    for k in range(n):
        plant.step(ctrl, contact.substeps)
        out[k] = plant.state()[0]
    return out


def _mujoco_run(model, d0, n: int) -> np.ndarray:
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:], d.ctrl[:] = d0.qpos, d0.qvel, d0.ctrl
    out = np.empty((n, model.nq))
    for k in range(n):
        mujoco.mj_step(model, d)
        out[k] = d.qpos
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("--settle", type=float, default=1.0, help="settling time of step 1 (s)")
    ap.add_argument("--drop", type=float, default=0.05, help="downward speed of step 3 (m/s)")
    ap.add_argument("--out", default=None, help="JSON file to write (default: none)")
    args = ap.parse_args(argv)
    from edagait_jax.sim.drake import DrakeContact, require_drake

    require_drake()
    spec, gait = BipedSpec(), GaitConfig()
    model = load_model(spec)
    targets, qpos0, _ = make_cycle_fn(spec, gait)(nominal_decision(spec, gait))
    ctrl = targets[0]
    t0 = time.perf_counter()
    match = matched_contact(model, qpos0, ctrl, args.settle)
    k, dis = match.stiffness, match.dissipation
    robustness = [dict(settle_s=s, dv=dv, **dict(zip(("stiffness", "dissipation"),
                                                     matched_contact(model, qpos0, ctrl, s,
                                                                     dv)[:2], strict=True)))
                  for s, dv in ((0.5, 1e-3), (2.0, 1e-3), (4.0, 1e-3), (1.0, 1e-4),
                                (1.0, 1e-2))]
    # 2. Static: Drake standing with the matched contact.
    n_settle = round(args.settle / model.opt.timestep)
    d_mj = standing_state(model, qpos0, ctrl, args.settle)
    pen_mj = _sphere_penetrations(model, d_mj.qpos)
    q_dk = _drake_run(model, DrakeContact(k, dis), qpos0, np.zeros(model.nv), ctrl, n_settle)
    pen_dk = _sphere_penetrations(model, q_dk[-1])
    # 3. Dynamic: a small drop, each engine from its own rest state, the hip height measured
    # from that rest.
    dof = vertical_dof(model)
    n = round(0.25 / model.opt.timestep)
    d_drop = mujoco.MjData(model)
    d_drop.qpos[:], d_drop.qvel[:], d_drop.ctrl[:] = d_mj.qpos, 0.0, ctrl
    d_drop.qvel[dof] = -args.drop
    z_mj = _mujoco_run(model, d_drop, n)[:, 1] - d_mj.qpos[1]
    drop = []
    for scale in DROP_SCALES:
        rest = _drake_run(model, DrakeContact(scale * k, dis), d_mj.qpos, np.zeros(model.nv),
                          ctrl, n_settle)[-1]
        v0 = np.zeros(model.nv)
        v0[dof] = -args.drop
        for dd in (dis, *DROP_DISSIPATIONS):
            z_dk = _drake_run(model, DrakeContact(scale * k, dd), rest, v0, ctrl, n)[:, 1] - rest[1]
            drop.append(dict(stiffness_scale=scale, stiffness=scale * k, dissipation=dd,
                             rms_difference_m=float(np.sqrt(np.mean((z_dk - z_mj) ** 2))),
                             lowest_m=float(z_dk.min()),
                             lowest_at_s=float((z_dk.argmin() + 1) * model.opt.timestep)))
    best = min(drop, key=lambda r: r["rms_difference_m"])
    result = dict(
        command=("python experiments/studies/contact_calibration.py "
                 + " ".join(argv or sys.argv[1:])),
        machine=f"{platform.processor() or platform.machine()}, {platform.platform()}",
        stiffness=k, dissipation=dis, mujoco_damping=match.damping,
        mujoco_penetration_m=match.penetration.tolist(), mujoco_force_n=match.force.tolist(),
        rest_speed=match.speed, settle_s=args.settle, robustness=robustness,
        static_check=dict(points=list(FOOT_POINTS), mujoco_penetration_m=pen_mj.tolist(),
                          drake_penetration_m=pen_dk.tolist()),
        drop_check=dict(drop_m_s=args.drop, duration_s=0.25, mujoco_lowest_m=float(z_mj.min()),
                        mujoco_lowest_at_s=float((z_mj.argmin() + 1) * model.opt.timestep),
                        cases=drop, best=best),
        wall_s=time.perf_counter() - t0)
    print(f"matched contact: stiffness {k:.4g} N/m, dissipation {dis:.4g} s/m (MuJoCo's contact "
          f"damping {match.damping:.4g} N*s/m over {match.force.sum():.3g} N of load)")
    for r in robustness:
        print(f"  settle {r['settle_s']:g} s, dv {r['dv']:g} m/s: {r['stiffness']:.4g} N/m, "
              f"{r['dissipation']:.4g} s/m")
    print("static penetration (mm), MuJoCo / Drake:")
    for p, a, b in zip(FOOT_POINTS, pen_mj, pen_dk, strict=True):
        print(f"  {p}: {1e3 * a:.4f} / {1e3 * b:.4f}")
    print(f"drop of {args.drop} m/s, 0.25 s, the hip height from each engine's rest: MuJoCo "
          f"sinks {-1e6 * z_mj.min():.0f} um at "
          f"{1e3 * result['drop_check']['mujoco_lowest_at_s']:.0f} ms; Drake:")
    for r in drop:
        print(f"  {r['stiffness_scale']:g} x k, d {r['dissipation']:.3g} s/m: sinks "
              f"{-1e6 * r['lowest_m']:.0f} um at {1e3 * r['lowest_at_s']:.0f} ms, RMS "
              f"difference {1e6 * r['rms_difference_m']:.1f} um")
    print(f"closest: {best['stiffness_scale']:g} x k, d {best['dissipation']:.3g} s/m")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
