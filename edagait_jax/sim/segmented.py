"""Segmented MJX evaluation: no GPU time on gaits that already fell.

With a lockstep ``vmap`` every gait of a batch costs the same, whether it walks or lies on the
floor after its first step. :class:`SegmentedMjxSimulator` simulates the horizon in ``segments``
pieces (for example one per gait step). After each piece it asks ``fallen(qpos [k, 9], h0)``
of the gaits still simulated (the metrics' own fall test, :func:`edagait_jax.objective.metrics.
fallen`), and carries on only those still standing, gathered into the smallest of a fixed set of
batch sizes (``buckets``, so that a population compiles a handful of programs, not one per count).

What the results are:

* **A gait that never falls** is simulated step for step as in the lockstep rollout (the same
  ``mjx.step`` on the same state, only in a smaller batch; the rollout carries between programs
  only the state the next step reads, :attr:`~edagait_jax.sim.mjx.MjxParts.carried`, so that
  XLA compiles the step as in the whole rollout), and its metrics are the same function of the
  same samples: its simulated samples are bit-identical to the lockstep rollout's, and its cost
  and metrics equal the lockstep ones to float32 rounding (the metrics are compiled in a program
  of their own, and XLA may order their sums differently: relative differences of about 1e-7,
  ``tests/test_segmented.py``).
* **A gait dropped after segment j** keeps its samples up to the end of segment j; the samples
  after it hold its last recorded pose at rest (same ``qpos`` and sensors, zero ``qvel`` and
  ``qacc``). Its fall time, hence ``fall`` (the share of the horizon spent fallen) and
  ``steps_walked``, are exact: the fall test fired in a simulated sample, and a fallen gait is
  infeasible whatever follows. The terms measured after the fall (ZMP, speed and scuff
  violations, progress) are those of the robot lying still, not of its tumbling: its cost stays
  ``>= INFEASIBLE`` and its rank among infeasible gaits is still led by ``w_fall * fall``, but
  it is not the lockstep cost. Gaits that fall in the last segment are simulated to the end.

The lockstep :class:`~edagait_jax.sim.mjx.MjxSimulator` stays the default; this pays where many
gaits fall early (measured: ``experiments/bench/gpu_speed.py``, docs/benchmarks.md). One device, no
sharding; populations larger than ``chunk_size`` are simulated ``chunk_size`` at a time.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.model import load_model
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.sim import precision as P
from edagait_jax.sim.base import Simulator, pad_rows
from edagait_jax.sim.controls import sample_times
from edagait_jax.sim.mjx import make_mjx_parts, samples_from_records
from edagait_jax.sim.trajectory import make_trajectory_fn

__all__ = ["SegmentedMjxSimulator", "segment_bounds"]


def segment_bounds(n_samples: int, segments: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]``: ``segments`` contiguous runs of sample intervals, as equal as
    the count allows (the earlier ones one longer)."""
    if not (isinstance(segments, int) and 1 <= segments <= n_samples):
        raise ValueError(f"segments must be an int in [1, {n_samples}], got {segments!r}")
    base, extra = divmod(n_samples, segments)
    out, a = [], 0
    for j in range(segments):
        b = a + base + (1 if j < extra else 0)
        out.append((a, b))
        a = b
    return out


class SegmentedMjxSimulator(Simulator):
    """MJX evaluation in segments, carrying on only the gaits still standing.

    Args:
      spec, gait: the robot and the gait timing.
      fallen: ``fallen(qpos [k, 9], h0 []) -> bool []``: has the gait fallen in these sample
        poses (``h0`` the first sample's torso height)? Traced.
      segments: pieces of the horizon (``gait.num_steps`` is natural: one per step).
      precision: MJX numerics (:mod:`edagait_jax.sim.precision`; ``"auto"`` is resolved here).
      buckets: batch sizes as shares of the population's padded size, largest first; the
        standing gaits of a segment are padded to the smallest bucket that holds them. Each
        bucket is one more compiled program; coarse buckets waste the gain (with (1, 0.5, 0.25)
        every segment in which more than half of the gaits still stand runs at full size).
      chunk_size: at most this many gaits in one program call (a population is split in chunks
        of this size, each run through all segments).

    Attributes:
      last_counts: after a call, the number of gaits simulated in each segment (summed over
        chunks), the first entry the population size.
    """

    def __init__(self, spec: BipedSpec, gait: GaitConfig, fallen: Callable, *,
                 segments: int | None = None, precision: str = "highest",
                 buckets: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25),
                 chunk_size: int | None = 32768):
        if not buckets or any(not 0.0 < b <= 1.0 for b in buckets) or buckets[0] != 1.0:
            raise ValueError(f"buckets must start with 1.0 and lie in (0, 1], got {buckets!r}")
        if chunk_size is not None and not (isinstance(chunk_size, int) and chunk_size >= 1):
            raise ValueError(f"chunk_size must be None or an int >= 1, got {chunk_size!r}")
        if spec.mjx_impl != "jax":
            raise ValueError(
                f"the segmented evaluation (segments > 1) runs on MJX's JAX implementation only, "
                f"got spec.mjx_impl={spec.mjx_impl!r}: use segments=1 with Warp (it carries "
                "the rollouts' state between programs, and Warp's contact buffers are shared "
                "by all rollouts of a batch)")
        self.spec, self.gait = spec, gait
        self.precision = P.resolve_precision(P.check_precision(precision), spec.mjx_impl)
        self.parts = make_mjx_parts(spec, gait, self.precision)
        self.bounds = segment_bounds(self.parts.n_samples, segments or gait.num_steps)
        self.buckets = tuple(sorted(set(buckets), reverse=True))
        self.chunk_size = chunk_size
        self.fallen = fallen
        self.to_traj = make_trajectory_fn(spec, load_model(spec))
        self.times = sample_times(spec, gait)[: self.parts.n_samples]
        self.last_counts: list[int] = []
        self._seg: dict[int, Callable] = {}
        self._start: Callable | None = None
        self._finish: dict[Callable, Callable] = {}

    def reset(self) -> None:
        self._seg.clear()
        self._finish.clear()
        self._start = None

    # Programs -------------------------------------------------------------------------------
    def _start_program(self):
        if self._start is None:
            parts, prec = self.parts, self.precision

            def start(xs):
                with P.matmul_scope(prec):
                    d, ctrl = jax.vmap(parts.start)(xs)
                    # Zero records of the whole horizon; their shapes are found at trace time,
                    # once per compile, not at every call.
                    shapes = jax.eval_shape(jax.vmap(parts.advance), d, ctrl)[1]
                    rec = jax.tree.map(lambda t: jnp.zeros(t.shape, t.dtype), shapes)
                    return jax.vmap(parts.carried)(d), ctrl, d.qpos[:, 1], rec

            self._start = jax.jit(start)
        return self._start

    def _segment_program(self, rows: int):
        """``(state [P], ctrl [P, S, stride, nu], rec [P, S, ...], h0 [P], idx [rows], a, b)``:
        advance rows ``idx`` through sample intervals ``a:b`` (static), write their records and
        state back; returns the new state, records and ``fallen [rows]``."""
        if rows not in self._seg:
            parts, prec, fallen = self.parts, self.precision, self.fallen

            def advance(state, c):
                d, rec = parts.advance(parts.rebuild(state), c)
                return parts.carried(d), rec

            def seg(s_all, ctrl_all, rec_all, h0, idx, a, b):
                with P.matmul_scope(prec):
                    # Barriers keep the gather and scatter out of the step's fusions, so that the
                    # step is compiled as in the whole rollout (bit-identical results).
                    state, c = jax.lax.optimization_barrier(
                        (jax.tree.map(lambda v: v[idx], s_all), ctrl_all[idx, a:b]))
                    s1, rec = jax.lax.optimization_barrier(jax.vmap(advance)(state, c))
                    rec_all = jax.tree.map(lambda full, r: full.at[idx, a:b].set(r), rec_all, rec)
                    s_all = jax.tree.map(lambda full, v: full.at[idx].set(v), s_all, s1)
                    down = jax.vmap(fallen)(rec_all[1][idx, :b], h0[idx])
                    return s_all, rec_all, down

            self._seg[rows] = jax.jit(seg, static_argnums=(5, 6), donate_argnums=(0, 2))
        return self._seg[rows]

    def _finish_program(self, per_gait):
        """``(xs [P, D], rec [P, S, ...], stop [P])`` -> ``per_gait`` of each gait (``None``:
        the Samples), its samples from sample ``stop`` on held at rest."""
        if per_gait not in self._finish:
            to_traj, n = self.to_traj, self.parts.n_samples
            times = jnp.asarray(self.times)

            def finish(xs, rec, stop):
                time, qp, qv, qa, sd = rec
                after = jnp.arange(n)[None, :] >= stop[:, None]  # [P, S]

                def hold(x, zero):
                    last = jnp.take_along_axis(x, (stop - 1)[:, None, None], axis=1)
                    return jnp.where(after[..., None], 0.0 if zero else last, x)

                time = jnp.where(after, times.astype(time.dtype)[None, :], time)
                rec = (time, hold(qp, False), hold(qv, True), hold(qa, True), hold(sd, False))
                samples = jax.vmap(samples_from_records)(rec)
                if per_gait is None:
                    return samples
                return jax.vmap(lambda d, smp: per_gait(d, to_traj(smp)))(xs, samples)

            self._finish[per_gait] = jax.jit(finish)
        return self._finish[per_gait]

    # Evaluation ------------------------------------------------------------------------------
    def _bucket(self, count: int, rows: int) -> int:
        for share in reversed(self.buckets):  # smallest first
            size = max(1, int(np.ceil(share * rows)))
            if size >= count:
                return size
        return rows

    def _chunk(self, x, per_gait):
        rows = x.shape[0]
        with P.x64_scope(self.precision):
            d, ctrl, h0, rec = self._start_program()(x)  # h0: sample 0's torso height
            n = self.parts.n_samples
            active = np.arange(rows)
            stop = np.full(rows, n, np.int32)
            counts = []
            last = len(self.bounds) - 1
            for j, (a, b) in enumerate(self.bounds):
                size = self._bucket(len(active), rows)
                idx = np.concatenate([active, np.full(size - len(active), active[-1])])
                counts.append(len(active))
                d, rec, down = self._segment_program(size)(d, ctrl, rec, h0, jnp.asarray(idx),
                                                           a, b)
                if j < last:
                    down = np.asarray(down)[:len(active)]
                    stop[active[down]] = b
                    active = active[~down]
                    if len(active) == 0:
                        counts.extend([0] * (last - j))
                        break
            out = self._finish_program(per_gait)(x, rec, jnp.asarray(stop))
        return out, counts

    supports_robots = False

    def evaluate(self, decisions, per_gait, robots=None):
        if robots is not None:
            raise ValueError("the segmented MJX evaluation (eda.segments > 1) has no batched "
                             "robots; evaluate on robots with segments = 1 or native MuJoCo")
        x = jnp.asarray(decisions, jnp.float32)
        p = x.shape[0]
        chunk = p if self.chunk_size is None else min(self.chunk_size, p)
        n = -(-p // chunk)
        xs = pad_rows(x, n * chunk)
        outs, total = [], None
        for i in range(n):
            out, counts = self._chunk(xs[i * chunk:(i + 1) * chunk], per_gait)
            outs.append(out)
            total = counts if total is None else [u + v for u, v in zip(total, counts, strict=True)]
        self.last_counts = total
        out = outs[0] if n == 1 else jax.tree.map(lambda *v: jnp.concatenate(v), *outs)
        return jax.tree.map(lambda v: v[:p], out)

    def simulate(self, decisions):
        """Samples ``[P]``; a dropped gait's samples after its drop are held at rest."""
        return self.evaluate(decisions, None)
