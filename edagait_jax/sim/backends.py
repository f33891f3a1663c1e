"""The simulator backends and what each says of itself: one registry of facts.

A :class:`Backend` names a simulator as ``config.json`` and ``--backend`` name it, builds its
:class:`~edagait_jax.sim.base.Simulator` from the robot, the gait and one
:class:`SimOptions`, and says what the rest of the package needs to know of it: whether its
evaluation is host code (numpy, not traced), whether MJX's numerics apply to it, whether it
honours the segmented evaluation, on which platforms ``auto`` picks it. Nothing outside
``sim/`` and this registry branches on a backend's name: a new simulator is one
:func:`register` call (``tests/test_backends.py`` adds native MuJoCo under another name and runs
``edagait optimize`` on it).

    resolve("auto").name      # "mujoco" on a CPU, "mjx" on an accelerator
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim.base import Simulator

__all__ = ["AUTO", "REGISTRY", "Backend", "SimOptions", "names", "register", "resolve",
           "unregister"]

AUTO = "auto"


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """A simulator's options, one value for every backend (each reads what applies to it).

    Attributes:
      precision: MJX numerics (:mod:`edagait_jax.sim.precision`), resolved.
      chunk_size: MJX evaluates at most this many gaits at once (``None``: one vmap).
      shard: with several devices, split the population over all of them.
      segments: the segmented evaluation's pieces (1: one lockstep rollout).
      fallen: ``fallen(qpos, h0) -> bool``, the fall test the segmented evaluation drops
        gaits by (from the problem's physics).
    """

    precision: str = "highest"
    chunk_size: int | None = 32768
    shard: bool = True
    segments: int = 1
    fallen: Callable | None = dataclasses.field(default=None, compare=False)


@dataclasses.dataclass(frozen=True)
class Backend:
    """One simulator backend.

    Attributes:
      name: its name in ``config.json`` (``eda.backend``) and on the command line.
      make: ``make(spec, gait, options: SimOptions) -> Simulator``.
      host: its evaluation runs on the host (numpy in and out; the loop calls it outside JAX's
        tracing) rather than traced.
      numerics: MJX's precision applies to it (reported beside its results).
      segments: it honours ``eda.segments > 1`` (then without perturbed robots).
      auto_on: the JAX platforms on which ``auto`` picks it.
      note: one line for ``config.json``'s numerics record, or ``""``.
    """

    name: str
    make: Callable[[BipedSpec, GaitConfig, SimOptions], Simulator]
    host: bool
    numerics: bool = False
    segments: bool = False
    auto_on: tuple[str, ...] = ()
    note: str = ""

    def supports_robots(self, segments: int) -> bool:
        """Whether its simulator takes perturbed robots at ``segments`` pieces (the segmented
        evaluation has no batched models)."""
        return not (self.segments and segments > 1)


REGISTRY: dict[str, Backend] = {}


def register(backend: Backend) -> Backend:
    """Adds ``backend`` to :data:`REGISTRY`; returns it."""
    if backend.name == AUTO or backend.name in REGISTRY:
        raise ValueError(f"a backend named {backend.name!r} is registered already")
    REGISTRY[backend.name] = backend
    return backend


def unregister(name: str) -> None:
    """Removes a backend registered with :func:`register` (e.g. a test's own)."""
    del REGISTRY[name]


def names() -> tuple[str, ...]:
    """Every name ``eda.backend`` accepts: ``"auto"`` and the registered backends."""
    return (AUTO, *REGISTRY)


def resolve(name: str) -> Backend:
    """The backend of a name; ``"auto"`` is the first whose ``auto_on`` holds JAX's default
    platform (native MuJoCo on a CPU, MJX on an accelerator)."""
    if name == AUTO:
        platform = jax.default_backend()
        for b in REGISTRY.values():
            if platform in b.auto_on or (platform != "cpu" and "accelerator" in b.auto_on):
                return b
        raise ValueError(f"no backend is registered for platform {platform!r}")
    if name not in REGISTRY:
        raise ValueError(f"backend must be one of {', '.join(names())}, got {name!r}")
    return REGISTRY[name]


def _make_mjx(spec: BipedSpec, gait: GaitConfig, o: SimOptions) -> Simulator:
    if o.segments > 1:
        from edagait_jax.sim.segmented import SegmentedMjxSimulator

        if o.shard and len(jax.devices()) > 1:
            raise ValueError("the segmented evaluation (segments > 1) runs on one device; "
                             "pass shard=False or segments=1")
        return SegmentedMjxSimulator(spec, gait, o.fallen, segments=o.segments,
                                     precision=o.precision, chunk_size=o.chunk_size)
    from edagait_jax.sim.mjx import MjxSimulator

    return MjxSimulator(spec, gait, precision=o.precision, chunk_size=o.chunk_size,
                        shard=o.shard)


def _make_native(spec: BipedSpec, gait: GaitConfig, o: SimOptions) -> Simulator:
    del o
    from edagait_jax.sim.native import NativeSimulator

    return NativeSimulator(spec, gait)


register(Backend(name="mjx", make=_make_mjx, host=False, numerics=True, segments=True,
                 auto_on=("accelerator",)))
register(Backend(name="mujoco", make=_make_native, host=True, auto_on=("cpu",),
                 note="native MuJoCo simulates in float64; precision applies to MJX only"))
