#!/usr/bin/env bash
# MuJoCo Warp (spec.mjx_impl=warp) on a card with no JAX_ENABLE_X64 in the environment: the
# evaluation enables JAX's 64-bit types only inside its call (edagait_jax/sim/precision.py).
# One card, at most ~9 minutes a part:
#
#     OUT=/path/to/results bash experiments/gpu/warp_without_x64.sh table
#     OUT=/path/to/results bash experiments/gpu/warp_without_x64.sh graph
#
# table: experiments/gpu/impl_table.py for MJX-Warp at --precision highest, with its agreement
#        row (400 gaits against native MuJoCo, evaluated twice), P = 1,024 and 32,768 and robust
#        P x K = 64 x 16 and 2,048 x 16; then MJX-JAX as shipped (float64) with native MuJoCo on
#        this host's threads in the same process, at the same P.
# graph: MJX-Warp's CUDA graph modes (impl_table.py --graph-mode NONE, JAX, WARP_STAGED,
#        WARP_STAGED_EX; WARP, mujoco-mjx's default, is the table's row) at P = 32,768 and
#        2,048 x 16, without the agreement row.
# `impl_summary.py OUT/impl_table.jsonl` makes the table. JAX_ENABLE_X64 is unset here; every
# record says what JAX's flag was (jax_enable_x64) and what the variable was (env_jax_enable_x64).
# SRC: the checkout to run (default: this one). SMALL=1: tiny sizes, a smoke test on a CPU.
set -u -o pipefail
unset JAX_ENABLE_X64
SRC=${SRC:-.}
. "$(dirname "$0")/_blocks.sh"
call_start warp_without_x64 530 table "${1:-}"
machine_header
IT="$PY $SRC/experiments/gpu/impl_table.py --out $OUT"
if [ "$SMALL" = 1 ]; then T="--small"; P="--populations 16,32"; else T=""; P="--populations 1024,32768"; fi
if [ "$WHAT" = table ]; then
    block warp 210 $IT --impl warp --precision highest --tag warp_no_env $P --budget 180 $T
    block shipped 290 $IT --impl jax --tag shipped --native $P --no-agreement --budget 250 $T
fi
if [ "$WHAT" = graph ]; then
    [ "$SMALL" = 1 ] && P="--populations 32" || P="--populations 32768"
    for g in NONE JAX WARP_STAGED WARP_STAGED_EX; do
        block "warp_graph_$g" 80 $IT --impl warp --precision highest --tag "warp_graph_$g" \
            --graph-mode "$g" $P --no-agreement --budget 60 $T
    done
fi
$PY "$SRC/experiments/gpu/impl_summary.py" "$OUT/impl_table.jsonl" > "$OUT/impl_table.md" 2>&1
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
