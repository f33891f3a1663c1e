#!/usr/bin/env bash
# The second GPU call of the speed and population studies, at most ~9 minutes:
#
#     OUT=/path/to/results bash experiments/gpu/gpu_followup.sh [speed|sweep|all]   # SMALL=1: CPU
#
# (``speed`` runs 1 and 2, ``sweep`` runs 3: two calls of about 6 and 4.5 minutes.)
# 1. profiles of the full evaluation at float64 (P = 32,768) with kernels attributed by name as
#    well as by their hlo_op stat: default flags, XLA command buffers off, and deterministic ops;
#    MJX's segment sums as fixed-order static sums (no scatter-add) with a 3-repeat check, and
#    the 3-repeat check at the default flags;
# 2. the variants float64 (baseline), highest, and highest without joint-limit rows, each with
#    its agreement with native MuJoCo;
# 3. experiments/studies/population_sweep.py on MJX (fixed generations and fixed budget) and on native
#    MuJoCo on the host's threads at the same budget.
# Environment: NO_CMDBUF=0 skips the profile without command buffers, HIGHEST=1 adds the
# highest-only variant, MJX_SWEEP_S / NATIVE_SWEEP_S set the sweep blocks' budgets.
# Results: $OUT/speed.jsonl, $OUT/profile_*.md, $OUT/population_sweep_{mjx,native}/, $OUT/log.txt.
set -u -o pipefail
EXTRA=()
[ "${SMALL:-0}" = 1 ] && EXTRA=(--small)
. "$(dirname "$0")/_blocks.sh"
call_start gpu_followup 540 all "${1:-}"
machine_header
if [ "$WHAT" != sweep ]; then
block profile 50 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" \
    --parts profile --sums scatter --tag default_flags
block default_flags_repeat 45 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" \
    "${EXTRA[@]}" --parts determinism --repeats 3 --no-det-profile --sums scatter --tag default_flags
block static_segment_sum 75 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" \
    "${EXTRA[@]}" --parts determinism --repeats 3 --sums fixed --tag static_segment_sum
[ "${NO_CMDBUF:-1}" = 1 ] && block profile_no_command_buffer 50 env XLA_FLAGS=--xla_gpu_enable_command_buffer= $PY \
    experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" --parts profile --sums scatter --tag no_command_buffer
block deterministic_ops 80 env XLA_FLAGS=--xla_gpu_deterministic_ops=true $PY \
    experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" --parts determinism --sums scatter --tag deterministic_ops
block variants 110 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" \
    --parts native variants --variants baseline ${HIGHEST:+"highest (float32)"} \
    "highest + no joint-limit rows"
fi
if [ "$WHAT" != speed ]; then
if [ "$SMALL" = 1 ]; then PS=(--quick); NPS=(--quick); else
    PS=(--populations 1024,8192,65536 --generations 10 --budget 65536 --learning-rate 0.5)
    NPS=(--populations 1024 --generations 10 --budget 65536 --learning-rate 0.5); fi
block population_sweep_mjx ${MJX_SWEEP_S:-180} env XLA_FLAGS= $PY experiments/studies/population_sweep.py --backend mjx \
    "${PS[@]}" --time-limit $(( ${MJX_SWEEP_S:-180} - 30 )) --out "$OUT/population_sweep_mjx"
block population_sweep_native ${NATIVE_SWEEP_S:-90} env XLA_FLAGS= $PY experiments/studies/population_sweep.py \
    --backend mujoco "${NPS[@]}" --time-limit $(( ${NATIVE_SWEEP_S:-90} - 40 )) --out "$OUT/population_sweep_native"
fi
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
