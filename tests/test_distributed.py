"""Several processes (hosts) on one machine: ``jax.distributed`` with CPU collectives (gloo).

Two subprocesses, each with 2 forced CPU devices, call
``jax.distributed.initialize("localhost:PORT", num_processes=2, process_id=i)`` after
``jax.config.update("jax_cpu_collectives_implementation", "gloo")``. The global mesh over
``jax.devices()`` then has 4 devices, 2 of them in the other process. Each process checks an
all-gather across processes, then runs 2 generations of PBILc whose population is evaluated on
that global mesh (``jax.device_put`` of the identical host population onto
``NamedSharding(mesh, P("pop"))``, a chunked ``lax.map`` of a vmapped objective, as
``MjxSimulator.evaluate`` does), and the same run on its first local device alone. The two
processes must agree with each other and with the one-device run. The objective is a cheap
function, not MJX, to keep the test at ~15 s; see docs/multi_device.md for the problem itself.
Skipped when the installed jax has no CPU collectives.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from xla_level import xla_flags

ROOT = Path(__file__).resolve().parents[1]
NPROC, LOCAL = 2, 2
P, D, GENERATIONS = 8, 3, 2


def _child(process_id: int, port: int) -> None:
    import jax

    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, ValueError, KeyError) as e:
        print("SKIP no CPU collectives in this jax: " + str(e).splitlines()[0], flush=True)
        return
    jax.distributed.initialize(f"localhost:{port}", num_processes=NPROC, process_id=process_id,
                               initialization_timeout=60)
    import jax.numpy as jnp
    from jax.experimental import multihost_utils
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as PS

    from edagait_jax import eda

    def desc(s) -> dict:
        return dict(ndev=len(s.device_set), replicated=bool(s.is_fully_replicated),
                    spec=str(getattr(s, "spec", "")))

    mesh = Mesh(np.asarray(jax.devices()), ("pop",))
    pop_sharding = NamedSharding(mesh, PS(None, "pop"))  # [chunks, chunk, D] as in sim/mjx.py

    def objective(x):  # x [chunk, D] -> [chunk]: a shifted, rotated ellipsoid
        z = x - 1.0
        return jnp.sum(jnp.arange(1.0, D + 1.0) * z**2, -1) + 0.5 * z[:, 0] * z[:, 1]

    batched = jax.jit(lambda xs: jax.lax.map(objective, xs))

    def evaluate_global(pop):
        xs = jax.device_put(np.asarray(pop).reshape(1, P, D), pop_sharding)
        return batched(xs).reshape(P)

    def evaluate_local(pop):
        xs = jax.device_put(np.asarray(pop).reshape(1, P, D), jax.local_devices()[0])
        return batched(xs).reshape(P)

    out: dict = dict(process_index=jax.process_index(), process_count=jax.process_count(),
                     device_count=jax.device_count(), local_device_count=jax.local_device_count())
    gathered = multihost_utils.process_allgather(jnp.asarray([10.0 * process_id + 1.0]))
    out["allgather"] = np.asarray(gathered).ravel().tolist()
    strategy = eda.pbilc(D, P, P // 2, learning_rate=0.3)
    for name, evaluate in (("global", evaluate_global), ("local", evaluate_local)):
        state = strategy.init(None, np.zeros(D, np.float32), 1.0)
        key = jax.random.key(7)
        for _ in range(GENERATIONS):
            key, k = jax.random.split(key)
            pop, state = strategy.ask(k, state)
            fitness = evaluate(pop)
            out[f"fitness_{name}"] = dict(desc(fitness.sharding),
                                          addressable=bool(fitness.is_fully_addressable))
            state = strategy.tell(state, pop, fitness)
        out[f"state_{name}"] = desc(state.mean.sharding)
        # A replicated global array has a full copy on every process: np.asarray works.
        out[name] = dict(mean=np.asarray(state.mean).tolist(), std=np.asarray(state.std).tolist(),
                         best=float(state.best_fitness), generation=int(state.generation))
    print("RESULT " + json.dumps(out), flush=True)
    jax.distributed.shutdown()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def results() -> list[dict]:
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT),
               XLA_FLAGS=xla_flags(f"--xla_force_host_platform_device_count={LOCAL}"))
    port = _free_port()
    procs = [subprocess.Popen([sys.executable, __file__, "--child", str(i), str(port)], env=env,
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(NPROC)]
    outs = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=180)
            outs.append((p.returncode, stdout, stderr))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    parsed = []
    for rc, stdout, stderr in outs:
        skip = [ln for ln in stdout.splitlines() if ln.startswith("SKIP ")]
        if skip:
            pytest.skip(skip[0][5:])
        lines = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")]
        assert rc == 0 and lines, stderr[-3000:]
        parsed.append(json.loads(lines[-1][len("RESULT "):]))
    return parsed


def test_global_device_view(results):
    assert sorted(r["process_index"] for r in results) == list(range(NPROC))
    for r in results:
        assert r["process_count"] == NPROC
        assert r["device_count"] == NPROC * LOCAL and r["local_device_count"] == LOCAL
        assert r["allgather"] == [1.0, 11.0]


def test_fitness_spans_both_processes_and_state_is_replicated(results):
    for r in results:
        f = r["fitness_global"]
        assert f["ndev"] == NPROC * LOCAL and not f["addressable"] and not f["replicated"], f
        s = r["state_global"]
        assert s["ndev"] == NPROC * LOCAL and s["replicated"], s
        assert r["fitness_local"]["ndev"] == 1 and r["state_local"]["ndev"] == 1


def test_processes_agree_with_each_other_and_with_one_device(results):
    a, b = results
    for k in ("mean", "std", "best", "generation"):
        assert a["global"][k] == b["global"][k], k  # replicated: bit-identical on both hosts
    for r in results:
        assert r["global"]["generation"] == GENERATIONS
        for k in ("mean", "std", "best"):
            np.testing.assert_allclose(r["global"][k], r["local"][k], rtol=1e-6, err_msg=k)


if __name__ == "__main__" and "--child" in sys.argv:
    i = sys.argv.index("--child")
    _child(int(sys.argv[i + 1]), int(sys.argv[i + 2]))
