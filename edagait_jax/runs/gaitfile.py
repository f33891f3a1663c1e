"""The gait file ``best_gait.json``: one cycle of servo targets, the key poses, the metrics and
the long replay of a gait; read back for ``evaluate``, ``render`` and plain-MuJoCo players."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

import edagait_jax
from edagait_jax.biped.gait import DECISION_NAMES, KEY_POSES, LEG_JOINTS, NUM_DIMS, ROLES
from edagait_jax.biped.spec import JOINT_NAMES
from edagait_jax.config import ConfigError, RunConfig
from edagait_jax.objective.bands import Band, classify
from edagait_jax.runs.files import GAIT_FORMAT, RunError, _read_json, _write_json

# ----------------------------------------------------------------------------------------------
# best_gait.json


def one_cycle(cfg: RunConfig, decision: np.ndarray) -> dict[str, np.ndarray]:
    """Servo targets over one full two-step cycle and the initial state of ``decision [D]``.

    :func:`edagait_jax.sim.controls.make_cycle_fn`, the function the long-replay confirmation
    plays, so a gait file replays bit for bit as it was confirmed (the simulators' own targets
    agree with it to about 1e-6 rad, see that function).
    """
    from edagait_jax.sim.controls import make_cycle_fn

    q, qpos, qvel = make_cycle_fn(cfg.spec, cfg.gait)(decision)
    return dict(targets=q, qpos=qpos, qvel=qvel)


def gait_document(cfg: RunConfig, decision: np.ndarray, *, metrics: dict | None = None,
                  nominal_metrics: dict | None = None, reference=None, source: str = "",
                  degrees: bool = False, robustness: dict | None = None,
                  certificate: dict | None = None, status: str = "complete",
                  note: str | None = None) -> dict[str, Any]:
    """The ``best_gait.json`` document of ``decision [D]``: the targets of one cycle, the key
    poses, the metrics, long replay and robustness check given, the certificate of a run with
    ``confirm.min_robustness`` (:meth:`edagait_jax.confirm.CertifiedReplay.certify`; the key
    is there only then), and the config.

    ``status`` is ``"complete"`` for the gait a run hands over at its end, ``"interrupted"``
    for the best gait so far of a run stopped early (:func:`edagait_jax.runs.driver.
    run_optimization` writes it with a ``note`` saying what its metrics are and how to finish).
    """
    decision = np.asarray(decision, np.float64)
    cyc = one_cycle(cfg, decision)
    spec, gait = cfg.spec, cfg.gait
    nested = decision.reshape(len(KEY_POSES), len(ROLES), len(LEG_JOINTS))
    doc = {
        "format": GAIT_FORMAT,
        "edagait_version": edagait_jax.__version__,
        "source": source,
        "status": status,
        **({"note": note} if note is not None else {}),
        "units": "radians, seconds, metres",
        "joint_names": list(JOINT_NAMES),
        "dt": spec.timestep,
        "step_time": gait.step_time,
        "cycle_time": 2 * gait.step_time,
        "num_targets": int(cyc["targets"].shape[0]),
        "key_poses": {
            "values": {n: float(v) for n, v in zip(DECISION_NAMES, decision, strict=True)},
            "nested": nested.tolist(),
            "nested_axes": ["key_pose", "role", "joint"],
            "key_pose_names": list(KEY_POSES),
            "key_pose_times": [0.0, gait.t_a, gait.t_a + gait.t_b],
            "roles": list(ROLES),
            "joints": list(LEG_JOINTS),
        },
        "decision": decision.tolist(),
        "initial_qpos": cyc["qpos"].tolist(),
        "initial_qvel": cyc["qvel"].tolist(),
        "qpos_names": ["root_x", "root_z", "root_pitch", *JOINT_NAMES],
        "targets": cyc["targets"].tolist(),
        "playback": "load model.xml; set qpos/qvel to initial_qpos/initial_qvel; at control "
                    "step k set ctrl = targets[k % num_targets]; mj_step",
        "metrics": metrics,
        "nominal_metrics": nominal_metrics,
        "long_replay": _long_replay_doc(cfg, metrics),
        "robustness": _robustness_doc(robustness),
        **({"certificate": {**certificate, "note": certificate_line(certificate)}}
           if certificate is not None else {}),
        "reference": list(reference) if reference is not None else None,
        "config": cfg.to_dict(),
    }
    if degrees:
        doc["targets_deg"] = np.degrees(cyc["targets"]).tolist()
    return doc


def _long_replay_doc(cfg: RunConfig, metrics: dict | None) -> dict[str, Any] | None:
    """The long plain-MuJoCo replay of the gait, as recorded in its gait file."""
    if not metrics or "replay_steps_walked" not in metrics:
        return None
    n = cfg.confirm.replay_steps
    walks = metrics["replay_walks"] >= 1.0
    feasible = classify(metrics.get("cost", 0.0)) == Band.FEASIBLE
    return {
        "steps": n,
        "steps_walked": int(metrics["replay_steps_walked"]),
        "distance_m": metrics["replay_distance"],
        "walks": bool(walks),
        "found": bool(walks and feasible),
        "note": (f"replayed {n} steps from this file in native MuJoCo: walks all of them"
                 if walks else
                 f"NO GAIT FOUND that walks {n} steps: this one falls at step "
                 f"{int(metrics['replay_steps_walked'])}"),
        "criterion": f"hip above {cfg.objective.fall_height_ratio:g} of its start height, "
                     f"|torso pitch| < {math.degrees(cfg.objective.fall_pitch):.0f} deg, "
                     f"finite state",
    }


def _robustness_doc(check: dict | None) -> dict[str, Any] | None:
    """The robustness check of the gait (:func:`edagait_jax.robust.check`), as its gait file
    records it, with a sentence saying what it is."""
    if not check:
        return None

    return {**check, "note": f"{check_line(check)}: replayed from this file in native MuJoCo "
                             f"on robots drawn with the default ranges of "
                             f"edagait_jax.robots.Perturbations (masses, torso CoM, friction, "
                             f"servo gain, lag and play, floor slope) that no run optimizes "
                             f"against"}


def write_gait(path: Path, doc: dict) -> None:
    _write_json(Path(path), doc)


def load_gait(path: Path) -> tuple[np.ndarray, RunConfig, tuple[float, float] | None, dict]:
    """Reads a gait file: ``(decision [D], config, reference or None, document)``.

    Accepts a ``best_gait.json`` (uses ``decision`` or ``key_poses.values``); a file without a
    ``config`` uses the default robot. A ``format`` other than :data:`GAIT_FORMAT` is refused (a
    file without one is read as this format). Raises RunError on anything malformed.
    """
    path = Path(path)
    doc = _read_json(path)
    if not isinstance(doc, dict):
        raise RunError(f"{path}: a gait file must be a JSON object")
    fmt = doc.get("format", GAIT_FORMAT)  # a hand-written file may leave it out
    if fmt != GAIT_FORMAT:
        raise RunError(f"{path}: unknown gait file format {fmt!r}; this edagait reads "
                       f"{GAIT_FORMAT!r}")
    values = doc.get("decision")
    if values is None:
        kp = doc.get("key_poses")
        if isinstance(kp, dict) and isinstance(kp.get("values"), dict):
            named = kp["values"]
            missing = [n for n in DECISION_NAMES if n not in named]
            if missing:
                raise RunError(f"{path}: key_poses.values lacks {', '.join(missing)}")
            values = [named[n] for n in DECISION_NAMES]
        elif isinstance(kp, dict) and all(n in kp for n in DECISION_NAMES):
            values = [kp[n] for n in DECISION_NAMES]
        else:
            raise RunError(f"{path}: no 'decision' list or 'key_poses' of the 18 key-pose angles")
    try:
        decision = np.asarray(values, np.float64)
    except (TypeError, ValueError):
        raise RunError(f"{path}: key poses must be numbers") from None
    if decision.shape != (NUM_DIMS,):
        raise RunError(f"{path}: expected {NUM_DIMS} key-pose angles, got shape "
                       f"{list(decision.shape)}")
    if not np.all(np.isfinite(decision)):
        raise RunError(f"{path}: key poses must be finite numbers")
    _check_playback(path, doc)
    try:
        cfg = RunConfig.from_dict(doc["config"]) if doc.get("config") is not None else RunConfig()
    except ConfigError as e:
        raise RunError(f"{path}: bad config: {e}") from None
    ref = doc.get("reference")
    if ref is not None:
        try:
            ref = (float(ref[0]), float(ref[1]))
        except (TypeError, ValueError, IndexError, KeyError):
            raise RunError(f"{path}: reference must be [f_ref, g_ref]") from None
        if not (ref[0] > 0 and ref[1] > 0):
            raise RunError(f"{path}: reference must be positive, got {list(ref)}")
    return decision, cfg, ref, doc


def _check_playback(path: Path, doc: dict[str, Any]) -> None:
    """Raises RunError unless what plain MuJoCo plays from the file is sound: ``targets`` a
    list of rows of one finite number per joint (as many rows as ``num_targets`` says, where it
    says), ``initial_qpos`` and ``initial_qvel`` one finite number per entry of ``qpos_names``.

    The commands simulate the key poses (``decision``), but the file's ``playback`` tells
    other players to play these fields, so a NaN or a short row there is refused on load
    rather than handed to them. A hand-written file may leave the fields out (absent or null).
    """
    widths = {"targets": len(JOINT_NAMES), "initial_qpos": 3 + len(JOINT_NAMES),
              "initial_qvel": 3 + len(JOINT_NAMES)}
    for name, width in widths.items():
        value = doc.get(name)
        if value is None:
            continue
        rows = name == "targets"
        what = (f"a list of rows of {width} numbers (one per joint)" if rows
                else f"a list of {width} numbers")
        try:
            a = np.asarray(value, np.float64)
        except (TypeError, ValueError):
            raise RunError(f"{path}: {name} must be {what}") from None
        expected = (a.shape[0] if a.ndim == 2 else -1, width) if rows else (width,)
        if a.shape != expected or a.size == 0:
            raise RunError(f"{path}: {name} must be {what}, got shape {list(a.shape)}")
        if not np.all(np.isfinite(a)):
            bad = int(np.sum(~np.isfinite(a)))
            raise RunError(f"{path}: {name} must be finite numbers ({bad} of its {a.size} "
                           f"are NaN or infinite)")
        if rows and "num_targets" in doc and doc["num_targets"] != a.shape[0]:
            raise RunError(f"{path}: targets has {a.shape[0]} rows but num_targets says "
                           f"{doc['num_targets']}")


def _deg_qpos(q: list[float]) -> list[float]:
    q = list(q)
    return q[:2] + [math.degrees(v) for v in q[2:]]


def degrees_document(doc: dict[str, Any]) -> dict[str, Any]:
    """``best_gait_degrees.json``: a gait document with its angles in degrees, for reading."""
    deg = dict(doc, units="degrees, seconds, metres",
               targets=np.degrees(np.asarray(doc["targets"])).tolist(),
               initial_qpos=_deg_qpos(doc["initial_qpos"]),
               initial_qvel=_deg_qpos(doc["initial_qvel"]),
               decision=np.degrees(np.asarray(doc["decision"], np.float64)).tolist())
    deg.pop("targets_deg", None)
    deg["key_poses"] = dict(doc["key_poses"],
                            values={k: math.degrees(v)
                                    for k, v in doc["key_poses"]["values"].items()},
                            nested=np.degrees(np.asarray(doc["key_poses"]["nested"])).tolist())
    deg["playback"] = ("degrees for reading; angles (not root x/z) converted; "
                       "MuJoCo's model.xml expects radians: play best_gait.json")
    return deg


def check_line(c: dict | None) -> str:
    """One phrase for a robustness check's result (:func:`edagait_jax.robust.check`): ``walks
    on 97.0 % (95 % CI 93.6-98.6 %) of 200 perturbed robots (check seed 12345; median 100 of
    100 steps)``."""
    if not c:
        return "robustness not checked"
    lo, hi = c["interval"]
    return (f"walks on {100 * c['share']:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %) of "
            f"{c['robots']} perturbed robot{'s' * (c['robots'] != 1)} (check seed {c['seed']}; "
            f"median {c['median_steps']:.0f} of {c['steps']} steps)")


def certificate_line(c: dict | None) -> str:
    """One phrase for a certificate (:meth:`edagait_jax.confirm.CertifiedReplay.certify`):
    ``certified to walk on >= 98 % of perturbed robots at 95 %: 170 of 170 fresh robots
    walked, lower bound 98.0 % (each look at 96.8 %)``; a gait not certified gets what to try.
    A certificate written before ``look_level`` existed reads its bound at ``level``."""
    if not c:
        return "not certified"
    r, level = 100 * c["min_robustness"], 100 * c["level"]
    look = 100 * c.get("look_level", c["level"])
    head = (f"certified to walk on >= {r:.4g} % of perturbed robots at {level:.4g} %"
            if c["certified"] else
            f"NOT certified to walk on >= {r:.4g} % of perturbed robots at {level:.4g} %")
    line = (f"{head}: {c['walks']} of {c['robots']} fresh robots walked, lower bound "
            f"{100 * c['lower_bound']:.1f} % (each look at {look:.3g} %)")
    if not c["certified"]:
        line += ("; to certify, ask for less (--min-robustness), or search over robots "
                 "(--preset robust) for 98 % and more")
    return line
