#!/usr/bin/env bash
# All GPU speed measurements of experiments/bench/gpu_speed.py in one call of at most ~9.5 minutes:
#
#     OUT=/path/to/results bash experiments/gpu/gpu_speed.sh      # SMALL=1: a CPU smoke test
#
# 1. one process, default XLA flags: profile, native MuJoCo, the variants, the segmented
#    evaluation of a real optimization, the repeat check;
# 2. one process each with --xla_gpu_deterministic_ops=true (and its profile) and with
#    --xla_gpu_exclude_nondeterministic_ops=true: throughput and the repeat check.
# Results: $OUT/speed.jsonl (one JSON line per measurement, as they come), $OUT/profile_*.md,
# $OUT/log.txt. Each block has a time budget (cut at TOTAL_BUDGET seconds in all, default 560).
set -u -o pipefail
EXTRA=()
[ "${SMALL:-0}" = 1 ] && EXTRA=(--small)
. "$(dirname "$0")/_blocks.sh"
call_start gpu_speed 560 - "${1:-}"
machine_header
block main 330 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" \
    --parts profile native variants segmented --generations 3 --sums scatter \
    --variants baseline "highest (float32)" "no joint-limit rows"
block deterministic_ops 100 env XLA_FLAGS=--xla_gpu_deterministic_ops=true $PY \
    experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" --parts determinism --sums scatter --tag deterministic_ops
# 3. First and second start of one optimize run with a fresh compilation cache directory.
CACHE_HOME=$(mktemp -d /tmp/xdg.XXXXXX)
P_CACHE=4096; [ "${SMALL:-0}" = 1 ] && P_CACHE=16
for i in 1 2; do
    block "start_$i" 60 env XLA_FLAGS= XDG_CACHE_HOME="$CACHE_HOME" /usr/bin/time -f "start_$i wall %e s" \
        $PY -m edagait_jax.cli optimize --backend mjx --population $P_CACHE --selected $((P_CACHE / 2)) \
        --generations 3 --no-figures --no-progress --out "$CACHE_HOME/run" --overwrite
done
grep -h "start_. wall" "$LOG" > "$OUT/cache_start.txt" 2>/dev/null
du -sh "$CACHE_HOME" >> "$OUT/cache_start.txt" 2>/dev/null
block exclude_nondeterministic 60 env XLA_FLAGS=--xla_gpu_exclude_nondeterministic_ops=true $PY \
    experiments/bench/gpu_speed.py --out "$OUT" "${EXTRA[@]}" --parts determinism --no-det-profile --sums scatter \
    --tag exclude_nondeterministic_ops
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
