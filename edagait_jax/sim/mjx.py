"""MJX backend: a ``lax.scan`` rollout of one gait, vmapped over the population.

The scan is nested: the outer scan runs over the S sample poses and records one
:class:`~edagait_jax.sim.trajectory.Samples` row each; the inner scan advances the physics the
``stride`` control steps between two samples, keeping only the first step's record in its carry
(so ``mjx.step`` is traced once, which halves compile time against a separate first step).
Memory grows with S, not with the number of physics steps, which keeps large populations cheap.

Precision (:mod:`edagait_jax.sim.precision`): the rollout is traced under the matmul precision
of its ``precision`` option (``"highest"`` by default); ``"float64"`` puts the model and data in
double precision and must be called under ``jax.enable_x64(True)``. MuJoCo Warp
(``spec.mjx_impl = "warp"``) is float32, but its FFI needs 64-bit integers: its physics (the
scan of ``MjxParts.advance``) is traced with 64-bit types and the code around it with JAX's
default dtypes, inside a call that :class:`MjxSimulator` makes under ``jax.enable_x64(True)``
(:mod:`edagait_jax.sim.precision`); the rest of the program keeps JAX's default dtypes.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.robots import Robots, model_fields
from edagait_jax.sim import precision as P
from edagait_jax.sim.base import Simulator, pad_rows
from edagait_jax.sim.controls import control_times, make_controls_fn
from edagait_jax.sim.servo import servo_filter
from edagait_jax.sim.trajectory import Samples, make_trajectory_fn, with_push

__all__ = ["DEFAULT_WARP_WORLDS", "PUSH_FIELDS", "SERVO_FIELDS", "MjxParts",
           "MjxSimulator", "control_times", "make_controls_fn", "make_mjx_model_rollout",
           "make_mjx_parts", "make_mjx_rollout", "samples_from_records", "servo_filter",
           "warp_capacity", "with_fields"]

# Servo fields of a batched evaluation: per joint, the first-order lag's coefficient
# ``lag_a = dt / (tau + dt)`` (1: no lag) and the gear play's width (0: none), servo_filter.
SERVO_FIELDS = ("lag_a", "backlash")
# Push fields of a batched evaluation (edagait_jax.robots.push_schedule): a horizontal force
# ``push_force`` (N, world x) on the torso's centre of mass on the control steps whose start
# time t has ``push_start < t < push_stop`` (s); elsewhere, and with a zero force, none.
PUSH_FIELDS = ("push_start", "push_stop", "push_force")


def with_fields(m, fields: dict):
    """``m`` (an ``mjx.Model``) with its fields present in ``fields`` replaced (cast to the
    model's dtypes; ``"gravity"`` is ``opt.gravity``, the fields of the registered model
    perturbations, :func:`edagait_jax.robots.model_field_names`); the servo and push fields
    are not the model's and are left to :func:`servo_filter` and the step. Each is a traced
    array in ``mjx.Model``, so a rollout vmapped over them simulates a different robot in every
    lane."""
    kw = {k: jnp.asarray(v, getattr(m, k).dtype) for k, v in fields.items()
          if k != "gravity" and k not in SERVO_FIELDS + PUSH_FIELDS and hasattr(m, k)}
    if "gravity" in fields:
        kw["opt"] = m.opt.replace(gravity=jnp.asarray(fields["gravity"], m.opt.gravity.dtype))
    return m.replace(**kw)


class MjxParts(NamedTuple):
    """The pieces of an MJX rollout, shared by the lockstep and the segmented evaluation.

    Attributes:
      start: ``start(decision [D], fields=None) -> (data, ctrl [n_samples, stride, nu])``: the
        initial ``mjx.Data`` of the gait and its servo targets, one row of ``stride`` control
        steps per sample pose (through :func:`servo_filter` when ``fields`` has
        :data:`SERVO_FIELDS`).
      advance: ``advance(data, ctrl [k, stride, nu], model=None, push=None) -> (data, (time,
        qpos, qvel, qacc, sensordata))``: ``k`` sample intervals of physics on ``model`` (an
        ``mjx.Model``; ``None``: the spec's, a compile-time constant); the records have a
        leading ``[k]``. ``push``: optionally ``(start, stop, force)`` (scalars, the
        :data:`PUSH_FIELDS`): each step whose ``data.time`` lies strictly between start and
        stop has ``xfrc_applied`` the force along x on the torso (zeros elsewhere); ``None``
        leaves ``xfrc_applied`` alone (the program without pushes).
      model: the spec's ``mjx.Model``.
      n_samples, stride: sample poses per rollout, physics steps per sample interval.
      carried, rebuild: ``carried(data) -> state`` keeps the leaves of ``mjx.Data`` that the
        next step reads and a step changes (a tuple of arrays); ``rebuild(state) -> data`` puts
        back the others as the constants of the initial data. A program that holds a rollout
        between calls carries ``state``, so that XLA compiles its step as it does inside one
        whole rollout, where a scan's unchanged carry elements are sunk into the loop as
        constants and the elements nothing reads are dropped: carrying more (the whole
        ``mjx.Data``) changes how the step is fused and its float rounding. The split rollout
        is then bit-identical to the whole (``tests/test_segmented.py``).
    """

    start: Callable
    advance: Callable
    n_samples: int
    stride: int
    carried: Callable
    rebuild: Callable
    model: object


_SEGMENT_SUM = jax.ops.segment_sum


def static_segment_sum(data, segment_ids, num_segments=None, *args, **kwargs):
    """``jax.ops.segment_sum`` for concrete (numpy) ``segment_ids``: each segment the sum of its
    rows of ``data`` in index order, with static slices and adds instead of a scatter-add.

    A GPU scatter-add accumulates with floating-point atomics, in an order that varies from run
    to run; these sums have one order, so the result is the same bit for bit every time. Traced
    ids, or any further argument, go to JAX's own ``segment_sum``.
    """
    if (not isinstance(segment_ids, np.ndarray) or num_segments is None or args or kwargs
            or segment_ids.ndim != 1):
        return _SEGMENT_SUM(data, segment_ids, num_segments, *args, **kwargs)
    rows = []
    for j in range(int(num_segments)):
        acc = jnp.zeros(data.shape[1:], data.dtype)
        for i in np.flatnonzero(segment_ids == j):
            acc = acc + data[int(i)]
        rows.append(acc)
    return jnp.stack(rows)


@contextlib.contextmanager
def fixed_order_sums(enabled: bool = True):
    """While tracing inside this context, ``jax.ops.segment_sum`` is :func:`static_segment_sum`
    (MJX's ``scan.body_tree`` passes numpy ids for its child-to-parent sums). Only what is
    traced inside sees it; compiled programs keep what they were traced with."""
    if not enabled:
        yield
        return
    saved = jax.ops.segment_sum
    jax.ops.segment_sum = static_segment_sum
    try:
        yield
    finally:
        jax.ops.segment_sum = saved


# MuJoCo Warp's overflow warnings left on (BipedSpec.mjx_impl = "warp"): the capacity ones
# (contacts, constraint rows, ...), which mean lost physics. Off: the solver's and line search's
# iteration limits, reached on every step at the biped's 2 and 4 iterations as in native MuJoCo
# (which does not warn), and a non-finite acceleration, which the objective reports itself
# (Samples.unstable).
def _warp_warnings() -> int:
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as O
    return int(O.ALL & ~(O.ITERATIONS | O.LS_ITERATIONS | O.BADQACC))


# Contacts one geom pair can make at most, by MuJoCo's collision function of its types (sorted
# type ids; mjtGeom: plane 0, sphere 2, capsule 3, ellipsoid 4, cylinder 5, box 6); any other
# pair: mjMAXCONPAIR (50).
_PAIR_CONTACTS = {(0, 2): 1, (0, 3): 2, (0, 4): 1, (0, 5): 4, (0, 6): 4, (2, 2): 1, (2, 3): 1,
                  (2, 6): 1, (3, 3): 2, (3, 6): 2, (6, 6): 8}
DEFAULT_WARP_WORLDS = 32768  # rollouts in one batch the Warp buffers hold (chunk_size's default)


def warp_capacity(mjm) -> tuple[int, int]:
    """``(contacts, rows)``: the most contacts and constraint rows one rollout of ``mjm`` can
    have at once, the sizes of MuJoCo Warp's buffers per rollout (``naconmax`` is the first
    times the rollouts of a batch, ``njmax`` the second). An upper bound from the model: every
    geom pair of different bodies that the contype/conaffinity filter lets collide, at its
    types' most contacts; a contact's rows by its cone (pyramidal ``2 (condim - 1)``, elliptic
    ``condim``, ``1`` when frictionless); one row per limited joint or tendon, per DOF with
    friction loss, and an equality's rows."""
    import mujoco

    contacts = rows = 0
    elliptic = mjm.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    for i in range(mjm.ngeom):
        for j in range(i + 1, mjm.ngeom):
            if mjm.geom_bodyid[i] == mjm.geom_bodyid[j]:
                continue
            if not ((mjm.geom_contype[i] & mjm.geom_conaffinity[j])
                    or (mjm.geom_contype[j] & mjm.geom_conaffinity[i])):
                continue
            key = tuple(sorted((int(mjm.geom_type[i]), int(mjm.geom_type[j]))))
            n = _PAIR_CONTACTS.get(key, 50)
            condim = int(max(mjm.geom_condim[i], mjm.geom_condim[j]))
            per = 1 if condim == 1 else (condim if elliptic else 2 * (condim - 1))
            contacts += n
            rows += n * per
    rows += int(np.sum(mjm.jnt_limited)) + int(np.sum(mjm.tendon_limited))
    rows += int(np.sum(mjm.dof_frictionloss > 0))
    eq_rows = {int(mujoco.mjtEq.mjEQ_CONNECT): 3, int(mujoco.mjtEq.mjEQ_WELD): 6}
    rows += sum(eq_rows.get(int(t), 1) for t in mjm.eq_type)
    return max(contacts, 1), max(rows, 1)


# MuJoCo Warp's CUDA graph capture (``mjx.put_model(..., graph_mode=)``, a name of
# ``warp.JaxCallableGraphMode``: NONE, JAX, WARP, WARP_STAGED, WARP_STAGED_EX; None: mujoco-mjx's
# default, WARP). A benchmark knob (experiments/gpu/impl_table.py --graph-mode), read when a
# simulator is built.
WARP_GRAPH_MODE: str | None = None


def _put_warp(mjm, device, worlds: int):
    """The ``mjx.Model`` and initial ``mjx.Data`` of MuJoCo Warp for batches of at most
    ``worlds`` rollouts (:func:`warp_capacity`), with :func:`_warp_warnings`.

    Called with JAX's default dtypes (outside :func:`~edagait_jax.sim.precision.x64_scope`), so
    the arrays are float32 and int32 as MuJoCo Warp's kernels take them; only the tracing of
    Warp's physics needs 64-bit types (the int64 scalars of its FFI, which are not arrays of
    the model)."""
    from mujoco.mjx._src import io as mjx_io  # only to say why warp-lang is missing

    if not getattr(mjx_io.mjxw, "WARP_INSTALLED", False):
        raise ModuleNotFoundError(
            "spec.mjx_impl='warp' needs warp-lang (MuJoCo Warp's kernels): pip install "
            "'edagait_jax[warp]' (or mujoco-mjx[warp]); spec.mjx_impl='jax' needs nothing more")
    contacts, rows = warp_capacity(mjm)
    kw = {}
    if WARP_GRAPH_MODE is not None:
        kw["graph_mode"] = mjx_io.mjxw.types.GraphMode[WARP_GRAPH_MODE]
    m = mjx.put_model(mjm, device=device, impl="warp", **kw)
    m = m.replace(opt=m.opt.replace(_impl=m.opt._impl.replace(warn_overflow=_warp_warnings())))
    d0 = mjx.make_data(mjm, device=device, impl="warp", naconmax=worlds * contacts, njmax=rows)
    return m, d0


# How many control steps of one sample interval ``lax.scan`` unrolls (``unroll=``; 1: none, the
# shipped setting). A benchmark knob (experiments/gpu/impl_table.py --unroll), read when a
# rollout is traced: set it before the first evaluation of a simulator.
SCAN_UNROLL = 1


def make_mjx_parts(spec: BipedSpec, gait: GaitConfig, precision: str = "highest",
                   worlds: int | None = None) -> MjxParts:
    """The start and advance functions of an MJX rollout (see :func:`make_mjx_rollout`).

    ``worlds``: with ``spec.mjx_impl = "warp"``, the most rollouts one vmapped batch may hold
    (MuJoCo Warp's contact buffer is shared by a batch's rollouts and sized for this many;
    default :data:`DEFAULT_WARP_WORLDS`); ignored by the JAX implementation."""
    P.check_precision(precision)
    warp = spec.mjx_impl == "warp"
    if warp:
        P.resolve_precision(precision, "warp")  # float64 refused
    mjm = load_model(spec)
    device = jax.local_devices()[0]  # this process's device (multi-host: not jax.devices()[0])
    if warp:  # float32 arrays: put with JAX's default dtypes, outside the x64 scope
        m, d0 = _put_warp(mjm, device, worlds or DEFAULT_WARP_WORLDS)
    else:
        with P.x64_scope(precision):  # float64: model and data arrays in double precision
            m = mjx.put_model(mjm, device=device)
            d0 = mjx.make_data(m, device=device)
    dt = spec.timestep
    stride = gait.sample_stride(dt)
    controls = make_controls_fn(spec, gait)
    n_total = len(control_times(spec, gait))
    n_samples = n_total // stride

    fixed = spec.mjx_fixed_order_sums
    if fixed is None:  # default: on a GPU only (BipedSpec.mjx_fixed_order_sums)
        fixed = device.platform == "gpu" and not warp  # Warp: no JAX segment sums to fix

    torso = mjm.body("torso").id

    def step(d, ctrl, model=m, push=None):
        if push is not None:  # the torso's x force while start < time < stop, zeros elsewhere
            t0, t1, f = (jnp.asarray(v, d.time.dtype) for v in push)
            fx = jnp.where((d.time > t0) & (d.time < t1), f, jnp.zeros_like(f))
            xfrc = jnp.zeros_like(d.xfrc_applied).at[torso, 0].set(
                fx.astype(d.xfrc_applied.dtype))
            with fixed_order_sums(fixed):
                return mjx.step(model, d.replace(ctrl=ctrl, xfrc_applied=xfrc))
        with fixed_order_sums(fixed):  # traced once: only mjx.step sees it
            return mjx.step(model, d.replace(ctrl=ctrl))

    def start(decision, fields=None):
        ctrl, qpos, qvel = controls(decision)
        ctrl = ctrl.astype(d0.ctrl.dtype)
        if fields is not None and "lag_a" in fields:
            ctrl = servo_filter(ctrl, fields["lag_a"], fields["backlash"])
        d = d0.replace(qpos=qpos.astype(d0.qpos.dtype), qvel=qvel.astype(d0.qvel.dtype))
        return d, ctrl.reshape(n_samples, stride, ctrl.shape[-1])

    def interval(d, ctrl_k, model=m, push=None):
        # One scan over the stride's control steps; the first step's state, realized
        # acceleration and sensors are kept in the carry (mjx.step is traced only once).
        def body(carry, inp):
            d, rec = carry
            i, c = inp
            d1 = step(d, c, model, push)
            new = (d.time, d.qpos, d.qvel, (d1.qvel - d.qvel) / dt, d1.sensordata)
            rec = jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), new, rec)
            return (d1, rec), None

        blank = (d.time, d.qpos, d.qvel, d.qvel, d.sensordata)
        (d2, rec), _ = jax.lax.scan(body, (d, blank), (jnp.arange(stride), ctrl_k),
                                    unroll=SCAN_UNROLL)
        return d2, rec

    def scan(d, ctrl, model=None, push=None):
        if model is None and push is None:
            return jax.lax.scan(interval, d, ctrl)
        model = m if model is None else model
        return jax.lax.scan(lambda d, c: interval(d, c, model, push), d, ctrl)

    def advance(d, ctrl, model=None, push=None):
        # Warp: its FFI's int64 scalars need 64-bit types while the scan is traced and batched
        # (MuJoCo Warp's step is a custom_vmap rule, traced when the scan is vmapped), also
        # inside the default-dtypes scope of the code around it (precision.default_dtypes_scope)
        with P.x64_scope(precision, spec.mjx_impl) if warp else contextlib.nullcontext():
            return scan(d, ctrl, model, push)

    leaves0, treedef = jax.tree.flatten(d0)
    with P.x64_scope(precision, spec.mjx_impl):  # float64, or Warp's int64 FFI scalars
        varying = _carried_leaves(step, d0)

    def carried(d):
        leaves = jax.tree.leaves(d)
        return tuple(leaves[i] for i in varying)

    def rebuild(state):
        leaves = list(leaves0)
        for i, v in zip(varying, state, strict=True):
            leaves[i] = v
        return jax.tree.unflatten(treedef, leaves)

    return MjxParts(start=start, advance=advance, n_samples=n_samples, stride=stride,
                    carried=carried, rebuild=rebuild, model=m)


def _carried_leaves(step, d0) -> tuple[int, ...]:
    """Indices of the leaves of ``mjx.Data`` that a rollout must carry from step to step: those
    the step reads (directly, or to compute what the records need) and changes.

    Found from the step's jaxpr: dead-code elimination from the recorded outputs (time, qpos,
    qvel, sensordata) to a fixed point gives the leaves read; a leaf whose output is the very
    input variable is passed through unchanged.
    """
    from jax._src.interpreters import partial_eval as pe  # dce_jaxpr: no public equivalent

    leaves0, treedef = jax.tree.flatten(d0)
    n = len(leaves0)
    jaxpr = jax.make_jaxpr(step)(d0, d0.ctrl).jaxpr
    # Leaf indices of the recorded fields.
    marks = jax.tree.unflatten(treedef, list(range(n)))
    recorded = {marks.time, marks.qpos, marks.qvel, marks.sensordata}
    needed = set(recorded)
    while True:
        _, used_in = pe.dce_jaxpr(jaxpr, [i in needed for i in range(n)])
        grown = needed | {i for i in range(n) if used_in[i]}
        if grown == needed:
            break
        needed = grown
    same = [a is b for a, b in zip(jaxpr.invars[:n], jaxpr.outvars, strict=True)]
    return tuple(i for i in range(n) if i in needed and not same[i])


def samples_from_records(records) -> Samples:
    """``(time, qpos, qvel, qacc, sensordata)`` of :attr:`MjxParts.advance` -> :class:`Samples`
    (``unstable`` where any state or acceleration is not finite)."""
    time, qp, qv, qa, sd = records
    finite = jnp.all(jnp.isfinite(qp)) & jnp.all(jnp.isfinite(qv)) & jnp.all(jnp.isfinite(qa))
    return Samples(time=time, qpos=qp, qvel=qv, qacc=qa, sensordata=sd, unstable=~finite)


def make_mjx_rollout(spec: BipedSpec, gait: GaitConfig, precision: str = "highest",
                     worlds: int | None = None):
    """Return ``rollout(decision [D]) -> Samples`` (jit/vmap-able) simulated by MJX.

    The decision is clipped into the joint limits and drives the servos as
    :func:`~edagait_jax.sim.controls.make_controls_fn` says.

    Args:
      spec, gait: the robot and the gait timing.
      precision: one of :data:`~edagait_jax.sim.precision.PRECISIONS`. The rollout's ops are
        traced under its matmul precision; with ``"float64"`` the model and data are float64 and
        the rollout must be traced and called under ``jax.enable_x64(True)``. A MuJoCo Warp
        rollout (float32) enables 64-bit types around its physics itself.
      worlds: with ``spec.mjx_impl = "warp"``, the most rollouts of one vmapped batch
        (:func:`make_mjx_parts`).
    """
    parts = make_mjx_parts(spec, gait, precision, worlds)

    def rollout(decision) -> Samples:
        P.require_x64(precision)
        # Warp: float32 around its physics (parts.advance re-enables 64-bit types for its FFI)
        with P.matmul_scope(precision), P.default_dtypes_scope(spec.mjx_impl):
            d, ctrl = parts.start(decision)
            _, records = parts.advance(d, ctrl)
            return samples_from_records(records)

    return rollout


def make_mjx_model_rollout(spec: BipedSpec, gait: GaitConfig, precision: str = "highest",
                           worlds: int | None = None):
    """Return ``rollout(decision [D], fields) -> Samples`` (jit/vmap-able) on a robot of its
    own: ``fields`` a dict of model fields (replacing the spec's model's, see
    :func:`with_fields`), optionally :data:`SERVO_FIELDS` (:func:`servo_filter`) and
    optionally :data:`PUSH_FIELDS` (a push on the torso, :attr:`MjxParts.advance`). Vmapped
    over decisions and fields together, every lane simulates a different robot (a batched
    model). Otherwise as :func:`make_mjx_rollout`."""
    parts = make_mjx_parts(spec, gait, precision, worlds)

    def rollout(decision, fields) -> Samples:
        P.require_x64(precision)
        with P.matmul_scope(precision), P.default_dtypes_scope(spec.mjx_impl):
            d, ctrl = parts.start(decision, fields)
            push = (tuple(fields[k] for k in PUSH_FIELDS) if "push_force" in fields
                    else None)
            _, records = parts.advance(d, ctrl, with_fields(parts.model, fields), push)
            return samples_from_records(records)

    return rollout


class MjxSimulator(Simulator):
    """Batched MJX simulation: ``vmap`` of :func:`make_mjx_rollout` in ``lax.map`` chunks,
    sharded over devices, one jitted program per ``per_gait`` function.

    Attributes:
      rollout: ``rollout(decision [D]) -> Samples`` (traced; jit/vmap-able).
      trajectory: ``trajectory(decision [D]) -> Trajectory`` (traced; jit/vmap-able).
      chunk: the largest chunk compiled so far (0 before the first call).

    Args:
      spec, gait: the robot and the gait timing.
      precision: MJX numerics (:mod:`edagait_jax.sim.precision`; ``"auto"`` is resolved here).
      chunk_size: at most this many gaits at once; ``lax.map`` loops over the chunks, so memory
        stays bounded whatever P (about 40 kB of device memory per gait in a chunk). ``None``:
        the whole population in one vmap.
      shard: with several devices (all of every process under ``jax.distributed``), split each
        chunk over all of them (a 1-D ``Mesh`` named ``"pop"``; decisions and results sharded,
        the model replicated). Under several processes the results are gathered onto every host.

    MuJoCo Warp (``spec.mjx_impl = "warp"``): its buffers are sized for ``chunk_size`` rollouts
    a batch (which must therefore be an int) and it runs on one device (``shard`` is ignored).
    Its programs are called under ``jax.enable_x64(True)``, which MuJoCo Warp's FFI needs for
    its int64 scalars, scoped to the call as for float64, and traced in float32 but for Warp's
    physics (:mod:`edagait_jax.sim.precision`): no environment variable is needed,
    ``jax_enable_x64`` is as it was afterwards, and the evaluation holds no float64 value.

    Padding: P gaits are padded (copies of the last gait, results dropped) to a whole number of
    chunks, each chunk a multiple of the device count and at least as large as the largest chunk
    compiled so far (capped at ``chunk_size``): a smaller population reuses the compiled shape.
    """

    def __init__(self, spec: BipedSpec, gait: GaitConfig, *, precision: str = "highest",
                 chunk_size: int | None = 32768, shard: bool = True):
        if chunk_size is not None and not (isinstance(chunk_size, int) and chunk_size >= 1):
            raise ValueError(f"chunk_size must be None or an int >= 1, got {chunk_size!r}")
        self.spec, self.gait = spec, gait
        self.precision = P.resolve_precision(P.check_precision(precision), spec.mjx_impl)
        self.chunk_size = chunk_size
        self.worlds = None  # Warp: the most rollouts of one batch its buffers hold
        if spec.mjx_impl == "warp":
            if chunk_size is None:
                raise ValueError("spec.mjx_impl='warp' needs an int chunk_size (the most "
                                 "rollouts of one batch: it sizes MuJoCo Warp's contact "
                                 "buffer), got None")
            self.worlds, shard = chunk_size, False
        # All devices of all processes (jax.distributed): the same list as local_devices() on
        # one host.
        devices = jax.devices() if shard else jax.local_devices()
        self.devices = devices if (shard and len(devices) > 1) else devices[:1]
        # decision [D] -> Samples
        self.rollout = make_mjx_rollout(spec, gait, self.precision, self.worlds)
        self._to_traj = make_trajectory_fn(spec, load_model(spec))
        self.trajectory = self._glue(lambda d: self._to_traj(self.rollout(d)))  # [D] -> Trajectory
        self._model_rollout = None  # make_mjx_model_rollout, built on first use
        self._base_model = None  # the native model the robots' fields are read off
        self._robots = None  # (robots, fields, {P: tiled fields on device}) of the last set
        self.chunk = 0  # the largest chunk compiled so far
        # One jitted program over the chunks per function (the rollout, or a per_gait function).
        self._programs: dict[Callable, Callable] = {}

    def _glue(self, fn):
        """``fn`` traced with JAX's default dtypes around Warp's physics
        (:func:`~edagait_jax.sim.precision.default_dtypes_scope`); ``fn`` itself otherwise."""
        if self.spec.mjx_impl != "warp":
            return fn

        def glued(*args):
            with P.default_dtypes_scope("warp"):
                return fn(*args)

        return glued

    def traced_trajectory(self):
        return self.trajectory

    def reset(self) -> None:
        self.chunk = 0
        self._programs.clear()

    def simulate(self, decisions) -> Samples:
        return self._batched((decisions,), self.rollout, lambda: self.rollout)

    def evaluate(self, decisions, per_gait, robots: Robots | None = None):
        """Chunked (``lax.map``) and, with several devices, sharded MJX evaluation of
        ``decisions [P, D]``: rollout, trajectory and ``per_gait`` in one jitted program. With
        ``robots`` (M of them): every gait on every robot, ``[P, M]`` leaves, as one batch of
        P x M lanes (lane ``a * M + j`` gait a on robot j), each lane's model fields, servo
        fields and push its robot's (:func:`edagait_jax.robots.model_fields`; a batched
        model). The robots' fields are inputs of the program, so new robots of the same
        perturbations do not recompile."""
        if robots is None:
            return self._batched((decisions,), per_gait,
                                 lambda: lambda d: per_gait(d, self.trajectory(d)))
        x = np.asarray(decisions, np.float32)
        p, k = x.shape[0], robots.num
        out = self._evaluate_fields(np.repeat(x, k, 0), self._robot_fields(robots, p),
                                    per_gait)
        return jax.tree.map(lambda v: np.asarray(v).reshape((p, k) + v.shape[1:]), out)

    def _robot_fields(self, robots: Robots, p: int) -> dict:
        """The robots' fields tiled for ``p`` gaits (row ``a * M + j``: robot j), on the device;
        built once per set of robots and P."""
        cached = self._robots
        if cached is None or cached[0] is not robots:
            if self._base_model is None:
                self._base_model = load_model(self.spec)
            num_steps = len(control_times(self.spec, self.gait))  # the rollout's horizon
            fields = model_fields(self._base_model, robots, self.spec.timestep,
                                  num_steps=num_steps)
            cached = self._robots = (robots, fields, {})
        tiled = cached[2]
        if p not in tiled:
            # float64 MJX keeps the fields in double; Warp's (and float32 MJX's) are float32
            with P.x64_scope(self.precision):
                tiled.clear()
                tiled[p] = {n: jnp.asarray(np.tile(v, (p,) + (1,) * (v.ndim - 1)))
                            for n, v in cached[1].items()}
        return tiled[p]

    def _evaluate_fields(self, decisions, fields: dict, per_gait):
        """:meth:`evaluate` with a robot of its own per row: ``decisions [B, D]`` and ``fields``
        a dict of ``[B, ...]`` arrays (:func:`make_mjx_model_rollout`), chunked and sharded
        over B as :meth:`evaluate` does over P. A new set of field names compiles anew."""
        names = tuple(sorted(fields))
        if self._model_rollout is None:
            self._model_rollout = make_mjx_model_rollout(self.spec, self.gait, self.precision,
                                                         self.worlds)
        rollout = self._model_rollout

        def make():
            def one(d, *values):
                fields = dict(zip(names, values, strict=True))
                traj = self._to_traj(rollout(d, fields))
                if "push_force" in fields:  # the push enters eq. 9 (objective/zmp.py)
                    traj = with_push(traj, *(fields[k] for k in PUSH_FIELDS))
                return per_gait(d, traj)
            return one

        return self._batched((decisions, *(fields[k] for k in names)), (per_gait, names), make)

    def _program(self, key, make_per_decision):
        if key not in self._programs:
            batched = jax.vmap(self._glue(make_per_decision()))  # Warp: float32 per gait
            kwargs = {}
            if jax.process_count() > 1:  # gather the few kB of metrics onto every host
                mesh = jax.sharding.Mesh(np.asarray(self.devices), ("pop",))
                kwargs["out_shardings"] = jax.sharding.NamedSharding(
                    mesh, jax.sharding.PartitionSpec())
            self._programs[key] = jax.jit(lambda xs: jax.lax.map(lambda a: batched(*a), xs),
                                          **kwargs)
        return self._programs[key]

    def _batched(self, inputs, key, make_per_decision):
        """``inputs`` (decisions ``[P, D]``, then any ``[P, ...]`` arrays of the same rows)
        padded into chunks, mapped by the program of ``key``, unpadded."""
        # float64: padded, traced and run with 64-bit types (the fields stay double), then reset;
        # Warp: the same scope for its FFI's int64 scalars, the inputs float32 as they come
        with P.x64_scope(self.precision, self.spec.mjx_impl):
            xs = (jnp.asarray(inputs[0], jnp.float32), *(jnp.asarray(v) for v in inputs[1:]))
            p = xs[0].shape[0]
            for v in xs[1:]:
                if v.shape[:1] != (p,):
                    raise ValueError(f"every input needs {p} rows, got shape {v.shape}")
            ndev = len(self.devices)
            chunk = p if self.chunk_size is None else min(self.chunk_size, p)
            chunk = -(-chunk // ndev) * ndev  # a multiple of the device count
            # Reuse the compiled chunk shape for smaller populations (pad, not recompile).
            chunk = max(chunk, min(self.chunk, self.chunk_size or 1 << 62))
            self.chunk = chunk
            n = -(-p // chunk)
            xs = tuple(pad_rows(v, n * chunk).reshape((n, chunk) + v.shape[1:]) for v in xs)
            if ndev > 1:
                mesh = jax.sharding.Mesh(np.asarray(self.devices), ("pop",))
                xs = jax.device_put(xs, jax.sharding.NamedSharding(
                    mesh, jax.sharding.PartitionSpec(None, "pop")))
            out = self._program(key, make_per_decision)(xs)
        return jax.tree.map(lambda v: v.reshape((n * chunk,) + v.shape[2:])[:p], out)
