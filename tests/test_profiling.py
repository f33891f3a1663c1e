"""The profiler's attribution of device kernels to source, on a small jitted function.

The law checked: every kernel a trace shows maps back to the HLO instruction that launched it,
hence to the Python line that traced it, whether the trace names the instruction in its
``hlo_op`` stat or only in the kernel's name (as kernels launched from a GPU command buffer do).
"""

import jax
import jax.numpy as jnp

from edagait_jax import profiling


def _compiled_text():
    def f(x):
        y = jnp.sin(x) * 2.0  # a fusion of our own source
        return jnp.cumsum(y) + jnp.sum(y)

    return jax.jit(f).lower(jnp.ones(64)).compile().as_text()


def test_hlo_metadata_names_this_file_for_its_ops():
    meta = profiling._hlo_metadata(_compiled_text())
    files = {m.get("source_file", "") for m in meta.values()}
    assert any(f.endswith("test_profiling.py") for f in files)
    # every name also under XLA's kernel spelling (dots and dashes as underscores)
    for name in meta:
        assert name.replace(".", "_").replace("-", "_") in meta


def test_lookup_falls_back_from_an_unknown_hlo_op_to_the_kernel_name():
    meta = profiling._hlo_metadata(_compiled_text())
    name = next(n for n, m in meta.items() if m.get("source_file", "").endswith(
        "test_profiling.py") and "." in n)
    kernel = name.replace(".", "_")
    assert profiling._lookup(meta, name, "whatever") is meta[name]
    assert profiling._lookup(meta, "command_buffer_thunk_7", kernel) == meta[name]
    assert profiling._lookup(meta, None, kernel) == meta[name]
    assert profiling._lookup(meta, "nope", "also_nope") is None


def test_phase_of_names_mjx_modules_and_ours():
    assert profiling.phase_of("/x/mujoco/mjx/_src/solver.py", "_linesearch") == \
        "solver: line search"
    assert profiling.phase_of("/x/mujoco/mjx/_src/solver.py", "_update_gradient").startswith(
        "solver: Newton")
    assert profiling.phase_of("/x/mujoco/mjx/_src/collision_driver.py", "collision") == \
        "collision"
    assert profiling.phase_of("/r/edagait_jax/objective/zmp.py", "zmp") == \
        "ours: trajectory and metrics"
    assert profiling.phase_of("", "") == profiling.UNATTRIBUTED
    assert profiling._busy([(0, 10), (5, 20), (30, 40)]) == 30
