#!/usr/bin/env bash
# GPU calls of the robust-gait and GPU-speed follow-ups, at most ~9.5 minutes each:
#
#     OUT=/path/to/results bash experiments/gpu/gpu_checks.sh robust   # issue 14
#     OUT=/path/to/results bash experiments/gpu/gpu_checks.sh speed    # issue 15
#     OUT=/path/to/results bash experiments/gpu/gpu_checks.sh all      # the first parts of both
#
# robust: `edagait optimize --preset best --robust 8` on MJX, timed, and `edagait robustness`
#         of its gait over the same 1,000 fresh robots as docs/results.md section 8 (seed
#         12345); experiments/gpu/robust_gpu.py (batched-model throughput at P x K = 32,768 against
#         the plain evaluation and native MuJoCo; agreement of the robust fitness with native);
#         the same run and check on native MuJoCo (this host's threads).
# speed:  the segmented evaluation on real generations at wider sigma0; tests/test_physics.py
#         at `highest` without joint-limit rows (the fastest setting); the determinism part
#         twice, in two processes, with fixed-order sums: equal bits across processes?
# Needs evosax on the device's Python (--preset best is CMA-ES); without it the robust run fails
# and the rest goes on.
# Results: $OUT/log.txt, $OUT/robust_gpu.jsonl, $OUT/speed.jsonl, run folders, pytest output.
set -u -o pipefail
. "$(dirname "$0")/_blocks.sh"
call_start gpu_checks 560 robust "${1:-}"
machine_header
ED=("$PY" -m edagait_jax.cli)
if [ "$WHAT" = robust ]; then
    if [ "$SMALL" = 1 ]; then R=(--small); G=(--population 8 --generations 2); N=20; else
        R=(); G=(); N=1000; fi
    for b in mjx mujoco; do
        block "optimize_robust_$b" $([ $b = mjx ] && echo 150 || echo 100) bash -c \
            "t0=\$(date +%s.%N); ${ED[*]} optimize --preset best --robust 8 --backend $b \
            ${G[*]} --no-progress --out $OUT/robust_best_$b && \
            awk -v t0=\$t0 -v t1=\$(date +%s.%N) 'BEGIN{print \"wall_s\", t1 - t0}'"
        [ -f "$OUT/robust_best_$b/best_gait.json" ] && block "robustness_$b" 50 bash -c \
            "${ED[*]} robustness $OUT/robust_best_$b/best_gait.json --num $N --seed 12345 \
            --json > $OUT/robustness_$b.json && head -c 400 $OUT/robustness_$b.json"
        [ $b = mjx ] && block robust_gpu 150 env XLA_FLAGS= $PY experiments/gpu/robust_gpu.py \
            --out "$OUT" "${R[@]}"
    done
fi
if [ "$WHAT" = speed ]; then
    if [ "$SMALL" = 1 ]; then S=(--small); else S=(); fi
    block segmented_wide 250 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" \
        "${S[@]}" --parts segmented --sigmas 0.05 0.1 0.2 --generations 4
    block physics_highest_no_limits 150 env XLA_FLAGS= EDAGAIT_TEST_PRECISION=highest \
        EDAGAIT_TEST_JOINT_LIMITS=0 $PY -m pytest -q -p no:cacheprovider tests/test_physics.py \
        > >(tee "$OUT/physics_highest_no_limits_pytest.txt")
    for i in 1 2; do
        block "determinism_process_$i" 60 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py \
            --out "$OUT" "${S[@]}" --parts determinism --repeats 1 --no-det-profile \
            --no-scatter-check --sums fixed --tag "process_$i"
    done
    block determinism_across_processes 20 $PY -c "
import numpy as np, json
a, b = (np.load('$OUT/determinism_process_%d.npz' % i) for i in (1, 2))
d = {k: float(np.max(np.abs(a[k].astype(float) - b[k]))) for k in a.files}
print(json.dumps(dict(part='determinism_across_processes', bit_identical=all(
    np.array_equal(a[k], b[k]) for k in a.files), max_abs_diff=max(d.values()),
    feasibility_flips=int(np.sum((a['violation'] <= 0) != (b['violation'] <= 0))))))" \
        | tee -a "$OUT/speed.jsonl"
fi
if [ "$WHAT" = all ]; then  # one call for both, when only one can be had (~9 minutes)
    if [ "$SMALL" = 1 ]; then R=(--small); G=(--population 8 --generations 2); N=20; S=(--small)
    else R=(); G=(); N=1000; S=(); fi
    block optimize_robust_mjx 130 bash -c \
        "t0=\$(date +%s.%N); ${ED[*]} optimize --preset best --robust 8 --backend mjx \
        ${G[*]} --no-progress --out $OUT/robust_best_mjx && \
        awk -v t0=\$t0 -v t1=\$(date +%s.%N) 'BEGIN{print \"wall_s\", t1 - t0}'"
    [ -f "$OUT/robust_best_mjx/best_gait.json" ] && block robustness_mjx 40 bash -c \
        "${ED[*]} robustness $OUT/robust_best_mjx/best_gait.json --num $N --seed 12345 \
        --json > $OUT/robustness_mjx.json && head -c 400 $OUT/robustness_mjx.json"
    block robust_gpu 120 env XLA_FLAGS= $PY experiments/gpu/robust_gpu.py --out "$OUT" "${R[@]}"
    block segmented_wide 200 env XLA_FLAGS= $PY experiments/bench/gpu_speed.py --out "$OUT" \
        "${S[@]}" --parts segmented --sigmas 0.1 0.2 --generations 4
    block physics_highest_no_limits 150 env XLA_FLAGS= EDAGAIT_TEST_PRECISION=highest \
        EDAGAIT_TEST_JOINT_LIMITS=0 $PY -m pytest -q -p no:cacheprovider tests/test_physics.py \
        > >(tee "$OUT/physics_highest_no_limits_pytest.txt")
fi
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
