#!/usr/bin/env bash
# MJX-JAX settings against MJX as shipped and native MuJoCo, and the robust preset on a
# card, at most ~9.5 minutes a call:
#
#     OUT=/path/to/results bash experiments/gpu/mjx_settings.sh table    # MJX tuned, one table
#     OUT=/path/to/results bash experiments/gpu/mjx_settings.sh robust   # the robust preset
#
# table:  experiments/gpu/impl_table.py, one process per setting, every row with its agreement
#         with native MuJoCo (400 gaits): MJX-JAX as shipped (with native MuJoCo on this host's
#         threads in the same process, P = 1,024 and 32,768 and robust P x K = 16), then the
#         settings of issue 30 item 3 at the same P: the XLA command-buffer set
#         (+WHILE,+CONDITIONAL, graph_min_graph_size=1, command_buffer_unroll_loops), one solver
#         iteration with 2 line-search steps, 2 line-search steps alone, lax.scan unrolled 4,
#         one solver iteration alone. `impl_summary.py OUT/impl_table.jsonl` makes the table.
# robust: `edagait optimize --preset robust` on MJX, seed 0 alone on the card (its wall time),
#         on native MuJoCo on this host's threads, seed 0 (the same machine's wall time), then
#         the same preset at GPU scale on MJX, P x K = 64 x 64 = 4,096 rollouts a generation
#         (seed 0). Every gait is checked on the 1,000 robots afterwards, on any CPU.
# SMALL=1: tiny sizes, a smoke test on a CPU.
set -u -o pipefail
. "$(dirname "$0")/_blocks.sh"
call_start mjx_settings 555 table "${1:-}"
machine_header
IT="$PY experiments/gpu/impl_table.py --out $OUT"
if [ "$SMALL" = 1 ]; then T="--small"; P="--populations 16,32"; else T=""; P="--populations 1024,32768"; fi
CMDBUF="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL --xla_gpu_graph_min_graph_size=1 --xla_gpu_command_buffer_unroll_loops=true"
if [ "$WHAT" = table ]; then
    block shipped 170 $IT --tag shipped --native $P --budget 140 $T
    block cmdbuf_set 85 env XLA_FLAGS="$CMDBUF" $IT --tag cmdbuf_set --robots 0 $P $T
    block iter1_ls2 75 $IT --tag iter1_ls2 --iterations 1 --ls-iterations 2 --robots 0 $P $T
    block ls2 75 $IT --tag ls2 --ls-iterations 2 --robots 0 $P $T
    block unroll4 75 $IT --tag unroll4 --unroll 4 --robots 0 $P $T
    block iter1 75 $IT --tag iter1 --iterations 1 --robots 0 $P $T
    $PY experiments/gpu/impl_summary.py "$OUT/impl_table.jsonl" > "$OUT/impl_table.md" 2>&1
fi
ED="$PY -m edagait_jax.cli"
R="$OUT/runs"
mkdir -p "$R"
if [ "$SMALL" = 1 ]; then
    G="--generations 2 --population 8 --set confirm.robots=2 --set robust.models=2"
else
    G=""
fi
export ED G R
. "$(dirname "$0")/_preset_runs.sh"  # opt, side_by_side
if [ "$WHAT" = robust ]; then
    block mjx_seed0 190 bash -c "opt mjx 0"
    block native_seed0 150 bash -c "opt mujoco 0"
    # GPU scale (issue 30 item 1): P x K = 64 x 64 = 4,096 rollouts a generation on the card
    block mjx_seed0_p64k64 200 bash -c "opt mjx 0 p64k64 --population 64 --robust 64"
    tar czf "$OUT/runs_robust.tgz" -C "$R" . 2>/dev/null
fi
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
