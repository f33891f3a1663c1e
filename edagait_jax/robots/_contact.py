"""The contact as a perturbation: how stiff the floor is under the feet.

Registered after the built-in eight (:mod:`edagait_jax.robots._builtin`), so it draws from a
stream of its own, tagged by its name: adding it moved no robot of theirs, and a seed draws the
same robots whatever its range.

* ``contact``: the stiffness of the foot/floor contacts scaled by a factor drawn log-uniform in
  ``(low, high)`` (as likely 2x stiffer as 2x softer), one factor per robot; the default
  ``(1, 1)`` is the plain model (no draw). MuJoCo's soft contact at rest sinks ``r = a_u (1 -
  d(r)) timeconst^2 dampratio^2`` deep (its documentation of ``solref``; ``a_u`` the
  unconstrained acceleration, ``d(r)`` the ``solimp`` impedance, rising from ``solimp[0]`` to
  ``solimp[1]`` across the ``solimp[2]`` width). A factor f therefore divides the ``solref``
  time constant of every geom that can collide (the floor, the heel and toe spheres) by
  ``sqrt(f)`` and their ``solimp`` width by ``f``: the impedance at the scaled depth is the
  model's, so the same load sinks the feet ``1 / f`` as deep (to 0.2 % on the standing robot),
  a contact ``f`` times as stiff at every depth. The damping ratio stays (1: critical), so the
  damping grows as ``sqrt(f)``, a mass-spring's at a stiffness ``f`` times the model's.

  Range: factors in ``[0.25, 4]``. 4 is the stiffest MuJoCo resolves at the model's 5 ms
  timestep: it halves the default time constant of 0.02 s to 0.01 s, two timesteps, below which
  MuJoCo would clamp it (its ``refsafe`` rule: ``max(timeconst, 2 timestep)``), so a larger
  factor would not be the stiffness it says; a time constant below two timesteps (another
  ``spec.timestep``) is refused. At 0.25 the standing robot's heels sink 1.48 mm (0.37 mm in
  the model), and a heel carrying the whole robot about twice that, over half the 5 mm
  contact sphere: the softest floor on which a sphere stands for a sole.

Both backends: native MuJoCo through each robot's ``MjModel``; MJX through the batched
``geom_solref`` and ``geom_solimp`` fields (its collision mixes the pair's values from them),
which robots all at 1x leave out (:func:`edagait_jax.robots.model_field_names`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from edagait_jax.robots._registry import Perturbation, register

__all__ = ["MAX_STIFFNESS", "MIN_STIFFNESS"]

MIN_STIFFNESS, MAX_STIFFNESS = 0.25, 4.0  # the factors Perturbations.contact may span


def _validate(s):
    lo, hi = s["contact"]
    if not (math.isfinite(lo) and math.isfinite(hi)
            and MIN_STIFFNESS <= lo <= hi <= MAX_STIFFNESS):
        raise ValueError(f"Perturbations.contact must be (low, high) contact stiffness factors "
                         f"with {MIN_STIFFNESS:g} <= low <= high <= {MAX_STIFFNESS:g} (1: the "
                         f"model's), got {(lo, hi)!r}")


def _draw(rng, s, n, spec):
    del spec
    lo, hi = s["contact"]
    u = rng.uniform(0.0, 1.0, n) if hi > lo else np.zeros(n)  # lo ** (1 - u) * hi ** u
    return dict(contact_stiffness=np.clip(lo * (hi / lo) ** u, lo, hi))


def _colliding(m) -> np.ndarray:
    """The geoms that can make a contact (contype or conaffinity set): the floor and the heel
    and toe spheres."""
    return np.flatnonzero((m.geom_contype != 0) | (m.geom_conaffinity != 0))


def _apply(m, v):
    f = float(v["contact_stiffness"])
    if f == 1.0:
        return
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"contact stiffness factor must be a number > 0, got {f!r}")
    g = _colliding(m)
    timeconst = m.geom_solref[g, 0] / math.sqrt(f)
    floor = 2 * m.opt.timestep
    if not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_REFSAFE and np.any(timeconst < floor):
        raise ValueError(f"contact stiffness x{f:g} needs a solref time constant of "
                         f"{timeconst.min():g} s, below two timesteps ({floor:g} s), where "
                         "MuJoCo clamps it")
    m.geom_solref[g, 0] = timeconst
    m.geom_solimp[g, 2] /= f


register(Perturbation(
    name="contact", settings={"contact": (1.0, 1.0)}, fields={"contact_stiffness": ()},
    draw=_draw, identity=lambda n: dict(contact_stiffness=np.ones(n)),
    apply=_apply, mjx_fields=("geom_solref", "geom_solimp"), validate=_validate))
