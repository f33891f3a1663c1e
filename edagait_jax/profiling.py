"""Where an MJX evaluation spends its time: a ``jax.profiler`` trace attributed to source.

:func:`profile_evaluation` compiles the evaluation of a population (rollout, trajectory and
metrics in one program, as :class:`~edagait_jax.sim.mjx.MjxSimulator` runs it), traces calls
of it with ``jax.profiler``, and attributes every device kernel (on a GPU; the XLA ops of the
host threads on a CPU) to the HLO instruction it ran, hence to the Python source that produced
it: the instruction's ``source_file``/``source_line`` metadata, mapped to the enclosing
function by reading that file. Phases are named after MJX's modules (collision, constraint
assembly, the Newton solver and its line search, smooth dynamics, sensors, the integrator) and
our own (controls, trajectory and metrics).

What is measured, per call of the program:

* ``wall_s``: the Python wall time of the call (blocked until ready);
* ``busy_s``: the union of the intervals in which some device kernel ran;
* ``wall_s - busy_s``: the device idle inside the call: kernel launches, host round trips of
  ``while`` loops (XLA evaluates a GPU loop's condition on the host), transfers.

The trace files are kept in ``trace_dir`` (TensorBoard's profile plugin or Perfetto opens them).
"""

from __future__ import annotations

import ast
import functools
import glob
import os
import re
import time
from collections import defaultdict

import jax
import jax.numpy as jnp
import numpy as np

from edagait_jax.sim import precision as P

__all__ = ["PHASES", "phase_of", "profile_evaluation", "profile_table"]

# (phase, predicate on (source file, function)) in order; the first that matches names it.
PHASES = (
    ("collision", lambda f, fn: "/mjx/_src/collision" in f),
    ("constraint assembly", lambda f, fn: f.endswith("/mjx/_src/constraint.py")),
    ("solver: line search", lambda f, fn: f.endswith("/mjx/_src/solver.py") and (
        "linesearch" in fn.lower() or fn.startswith("_LSPoint"))),
    ("solver: Newton (gradient, Hessian, Cholesky)",
     lambda f, fn: f.endswith("/mjx/_src/solver.py")),
    ("smooth dynamics (kinematics, CRB, mass matrix, RNE, transmission)",
     lambda f, fn: f.endswith("/mjx/_src/smooth.py")),
    ("sensors", lambda f, fn: f.endswith("/mjx/_src/sensor.py")),
    ("passive forces", lambda f, fn: f.endswith("/mjx/_src/passive.py")),
    ("forward, actuation, integrator", lambda f, fn: f.endswith("/mjx/_src/forward.py")),
    ("MJX helpers (math, scan, support), no MJX caller", lambda f, fn: "/mjx/_src/" in f),
    ("ours: servo targets (controls)", lambda f, fn: f.endswith("edagait_jax/sim/controls.py")),
    ("ours: rollout recording", lambda f, fn: f.endswith("edagait_jax/sim/mjx.py")),
    ("ours: trajectory and metrics", lambda f, fn: "/edagait_jax/" in f),
)
UNATTRIBUTED = "unattributed (no source metadata)"

_FIELD = re.compile(r'(\w+)=("([^"]*)"|\d+)')
_OURS = ("/mjx/_src/", "/edagait_jax/")
# MJX's shared helpers: attributed to the MJX function that called them.
_HELPERS = ("/mjx/_src/math.py", "/mjx/_src/scan.py", "/mjx/_src/support.py",
            "/mjx/_src/dataclasses.py", "/mjx/_src/types.py")


def _frames(hlo_text: str) -> dict[int, list[tuple[str, str, int]]]:
    """Stack frame id -> ``[(file, function, line), ...]`` innermost first, from the
    ``FileNames``/``FunctionNames``/``FileLocations``/``StackFrames`` tables of HLO text."""
    tables: dict[str, dict[int, str]] = defaultdict(dict)
    section = None
    for line in hlo_text.splitlines():
        head = line.strip()
        if head in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = head
            continue
        if not head or head.startswith("%") or head.startswith("ENTRY") or head.startswith(
                "HloModule") or head.startswith("ROOT"):
            if head.startswith("%") or head.startswith("ENTRY"):
                section = None
            continue
        m = re.match(r"^(\d+)\s+(.*)$", head)
        if section and m:
            tables[section][int(m.group(1))] = m.group(2)
    files = {k: v.strip('"') for k, v in tables["FileNames"].items()}
    funcs = {k: v.strip('"') for k, v in tables["FunctionNames"].items()}
    locs = {}
    for k, v in tables["FileLocations"].items():
        f = dict(_FIELD.findall(v) and [(a, b) for a, b, _ in _FIELD.findall(v)])
        locs[k] = (files.get(int(f.get("file_name_id", 0)), ""),
                   funcs.get(int(f.get("function_name_id", 0)), ""), int(f.get("line", 0)))
    parents = {}
    for k, v in tables["StackFrames"].items():
        f = {a: int(b) for a, b, _ in _FIELD.findall(v)}
        parents[k] = (f.get("file_location_id", 0), f.get("parent_frame_id", 0))
    out = {}
    for k in parents:
        chain, seen, cur = [], set(), k
        while cur in parents and cur not in seen:
            seen.add(cur)
            loc, parent = parents[cur]
            if loc in locs:
                chain.append(locs[loc])
            cur = parent
        out[k] = chain
    return out


def _source(meta_text: str, frames) -> dict:
    """``{op_name, source_file, function, source_line}`` of one instruction's metadata: the
    innermost frame in MJX or in this package (else the innermost frame)."""
    fields = {a: (c if b.startswith('"') else int(b)) for a, b, c in _FIELD.findall(meta_text)}
    out = {"op_name": fields.get("op_name", "")}
    if "source_file" in fields:
        out.update(source_file=fields["source_file"], source_line=fields.get("source_line", 0),
                   function="")
    elif "stack_frame_id" in fields:
        chain = frames.get(fields["stack_frame_id"], [])
        mjx_frames = [c for c in chain if "/mjx/_src/" in c[0]]
        callers = [c for c in mjx_frames if not any(c[0].endswith(h) for h in _HELPERS)]
        ours = [c for c in chain if "/edagait_jax/" in c[0]]
        pick = (callers or mjx_frames or ours or chain or [None])[0]
        if pick:
            out.update(source_file=pick[0], function=pick[1], source_line=pick[2])
    return out


def _hlo_metadata(hlo_text: str) -> dict[str, dict]:
    """Instruction name -> :func:`_source` of its metadata, from compiled HLO text; the name
    also under XLA's kernel spelling (dots as underscores). A fusion (or call) without source
    metadata of its own takes that of its called computation's root, else of the first of its
    instructions that has some."""
    frames = _frames(hlo_text)
    out: dict[str, dict] = {}
    comp_first: dict[str, dict] = {}
    comp_root: dict[str, dict] = {}
    current = None
    pending: dict[str, str] = {}
    for line in hlo_text.splitlines():
        m = re.match(r"^\s*(?:ENTRY\s+)?%([\w.\-]+)\s*\(.*\{\s*$", line)
        if m:
            current = m.group(1)
            continue
        name_m = re.match(r"^\s*(ROOT\s+)?%([\w.\-]+)\s*=", line)
        if not name_m:
            continue
        name = name_m.group(2)
        meta_m = re.search(r"metadata=\{([^}]*)\}", line)
        meta = _source(meta_m.group(1), frames) if meta_m else {}
        if meta.get("source_file") and current:
            comp_first.setdefault(current, meta)
            if name_m.group(1):
                comp_root[current] = meta
        calls = re.search(r"calls=%([\w.\-]+)", line)
        if calls and not meta.get("source_file"):
            pending[name] = calls.group(1)
        out[name] = meta
    for name, comp in pending.items():
        if comp in comp_root or comp in comp_first:
            out[name] = comp_root.get(comp) or comp_first[comp]
    for name in list(out):
        out.setdefault(name.replace(".", "_").replace("-", "_"), out[name])
    return out


@functools.lru_cache(maxsize=256)
def _functions(path: str) -> list[tuple[int, int, str]]:
    """``(first line, last line, qualified name)`` of every function in a Python file."""
    try:
        tree = ast.parse(open(path, encoding="utf-8").read())
    except (OSError, SyntaxError, ValueError):
        return []
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    out.append((child.lineno, child.end_lineno or child.lineno, name))
                visit(child, name + ".")

    visit(tree, "")
    return out


def function_at(path: str, line: int) -> str:
    """The innermost function of ``path`` that holds ``line`` (``"<module>"`` if none)."""
    best = None
    for a, b, name in _functions(path):
        if a <= line <= b and (best is None or a >= best[0]):
            best = (a, name)
    return best[1] if best else "<module>"


def phase_of(source_file: str, function: str) -> str:
    f = source_file.replace(os.sep, "/")
    for name, pred in PHASES:
        if pred(f, function):
            return name
    return f"other: {os.path.basename(f)}" if f else UNATTRIBUTED


def _busy(intervals: list[tuple[int, int]]) -> int:
    """Length of the union of ``[start, end)`` intervals (ns)."""
    total, end = 0, None
    for a, b in sorted(intervals):
        if end is None or a > end:
            total += b - a
            end = b
        elif b > end:
            total += b - end
            end = b
    return total


def _events(trace_dir: str):
    """``(plane name, line name, event name, hlo_op or None, start_ns, duration_ns)`` of the
    newest trace in ``trace_dir``, device kernels only where the trace has a device plane."""
    files = sorted(glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True),
                   key=os.path.getmtime)
    if not files:
        raise FileNotFoundError(f"no .xplane.pb trace under {trace_dir}")
    data = jax.profiler.ProfileData.from_file(files[-1])
    planes = list(data.planes)
    gpu = [p for p in planes if p.name.startswith("/device:GPU")]
    out = []
    for plane in gpu or [p for p in planes if p.name.startswith("/host:CPU")]:
        lines = list(plane.lines)
        streams = [ln for ln in lines if ln.name.startswith("Stream")] if gpu else lines
        for ln in streams or lines:
            for ev in ln.events:
                stats = {}
                try:
                    stats = {k: v for k, v in ev.stats}
                except Exception:  # stats of unknown types: attribute by the event name
                    pass
                op = stats.get("hlo_op")
                out.append((plane.name, ln.name, ev.name, op, int(ev.start_ns),
                            int(ev.duration_ns)))
    return out, bool(gpu)


def _lookup(meta: dict[str, dict], op: str | None, name: str) -> dict | None:
    """The metadata of a traced kernel: by its ``hlo_op`` stat, else by the kernel's own name
    (a kernel launched from a command buffer or a CUDA graph carries the op of the enclosing
    thunk, which is not an HLO instruction, or none), each as written and with XLA's kernel
    spelling (dots and dashes as underscores)."""
    for key in (op, name):
        if not key:
            continue
        m = meta.get(key) or meta.get(key.replace(".", "_").replace("-", "_"))
        if m is not None:
            return m
    return None


def profile_evaluation(problem, decisions, trace_dir: str, calls: int = 2) -> dict:
    """Trace ``calls`` evaluations of ``decisions [P, D]`` by an MJX ``problem``.

    Returns a dict: ``wall_s`` and ``busy_s`` per call (medians over the calls), ``device``,
    ``phases`` (list of dicts: phase, seconds per call, share of the busy time, kernels per
    call), ``functions`` (the 25 costliest source functions, same fields), ``kernels`` per call,
    ``compile_s``.
    """
    sim = problem.simulator
    if not hasattr(sim, "trajectory"):
        raise ValueError("profile_evaluation needs an MJX problem (backend='mjx')")
    prec = sim.precision
    per_gait = problem.gait_metrics
    fn = jax.jit(jax.vmap(lambda d: per_gait(d, sim.trajectory(d))))
    x = jnp.asarray(decisions, jnp.float32)
    with P.x64_scope(prec):
        t0 = time.perf_counter()
        compiled = fn.lower(x).compile()
        compile_s = time.perf_counter() - t0
        meta = _hlo_metadata(compiled.as_text())
        jax.block_until_ready(compiled(x))  # warm
        walls = []
        jax.profiler.start_trace(trace_dir)
        try:
            for _ in range(calls):
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(x))
                walls.append(time.perf_counter() - t0)
        finally:
            jax.profiler.stop_trace()
    events, on_gpu = _events(trace_dir)
    per_phase: dict[str, list[float]] = defaultdict(lambda: [0.0, 0])
    per_fn: dict[str, list] = defaultdict(lambda: [0.0, 0, ""])
    intervals = []
    unattributed: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0.0, 0])
    for _plane, _line, name, op, start, dur in events:
        m = _lookup(meta, op, name)
        if m is None and not on_gpu:
            continue  # host-side runtime events on a CPU trace, not XLA ops
        if m is None and not re.search(r"memcpy|memset", name, re.I):
            u = unattributed[(name[:80], str(op)[:80])]
            u[0] += dur * 1e-9
            u[1] += 1
        intervals.append((start, start + dur))
        src = (m or {}).get("source_file", "")
        line = (m or {}).get("source_line", 0)
        func = (m or {}).get("function") or (function_at(src, line) if src else "")
        phase = phase_of(src, func) if m is not None else (
            "memory copies and sets" if re.search(r"memcpy|memset", name, re.I) else
            UNATTRIBUTED)
        per_phase[phase][0] += dur * 1e-9
        per_phase[phase][1] += 1
        label = f"{os.path.basename(src)}:{func}" if src else phase
        per_fn[label][0] += dur * 1e-9
        per_fn[label][1] += 1
        per_fn[label][2] = phase
    busy = _busy(intervals) * 1e-9
    total = sum(v[0] for v in per_phase.values()) or 1.0

    def rows(d, limit=None):
        items = sorted(d.items(), key=lambda kv: -kv[1][0])[:limit]
        return [dict(name=k, seconds=v[0] / calls, share=v[0] / total, kernels=v[1] / calls,
                     **({"phase": v[2]} if len(v) > 2 else {})) for k, v in items]

    scatters = defaultdict(int)
    for name, m in meta.items():
        if re.match(r"^scatter[._\d]", name) and "." in name:
            scatters[f"{os.path.basename(m.get('source_file', '?'))}:{m.get('function', '?')}"] += 1
    top_unattributed = [dict(kernel=k[0], hlo_op=k[1], seconds=v[0] / calls,
                             kernels=v[1] / calls)
                        for k, v in sorted(unattributed.items(), key=lambda kv: -kv[1][0])[:12]]
    return dict(
        unattributed_kernels=top_unattributed,
        scatter_ops=dict(sorted(scatters.items(), key=lambda kv: -kv[1])),
        population=int(x.shape[0]), precision=prec, calls=calls, on_gpu=on_gpu,
        device=str(jax.local_devices()[0].device_kind), compile_s=compile_s,
        wall_s=float(np.median(walls)), busy_s=busy / calls,
        kernel_seconds=total / calls, kernels=sum(v[1] for v in per_phase.values()) / calls,
        phases=rows(per_phase), functions=rows(per_fn, 25),
    )


def profile_table(prof: dict) -> str:
    """Markdown tables of a :func:`profile_evaluation` result."""
    lines = [
        f"P = {prof['population']}, precision {prof['precision']}, {prof['device']}, "
        f"{prof['calls']} traced calls: wall {prof['wall_s']:.3f} s per call, device busy "
        f"{prof['busy_s']:.3f} s ({prof['busy_s'] / prof['wall_s']:.0%}), kernel time "
        f"{prof['kernel_seconds']:.3f} s in {prof['kernels']:.0f} kernels per call "
        f"(kernel time can exceed busy time where streams overlap); compile "
        f"{prof['compile_s']:.1f} s.",
        "",
        "| phase | s per call | share of kernel time | kernels per call |",
        "|---|---:|---:|---:|",
    ]
    for r in prof["phases"]:
        lines.append(f"| {r['name']} | {r['seconds']:.4f} | {r['share']:.1%} | "
                     f"{r['kernels']:.0f} |")
    lines += ["", "| source function | phase | s per call | share | kernels per call |",
              "|---|---|---:|---:|---:|"]
    for r in prof["functions"]:
        lines.append(f"| {r['name']} | {r['phase']} | {r['seconds']:.4f} | {r['share']:.1%} | "
                     f"{r['kernels']:.0f} |")
    if prof.get("unattributed_kernels"):
        lines += ["", "Costliest kernels without source metadata (kernel name, hlo_op stat):", "",
                  "| kernel | hlo_op | s per call | kernels per call |", "|---|---|---:|---:|"]
        for r in prof["unattributed_kernels"]:
            lines.append(f"| `{r['kernel']}` | `{r['hlo_op']}` | {r['seconds']:.4f} | "
                         f"{r['kernels']:.0f} |")
    return "\n".join(lines)
