#!/usr/bin/env bash
# MJX against native MuJoCo on one card, at most ~9.5 minutes a call (the parts below):
#
#     OUT=/path/to/results bash experiments/gpu/mjx_vs_native.sh robust_a   # first call
#     OUT=/path/to/results bash experiments/gpu/mjx_vs_native.sh robust_b   # second call
#     OUT=/path/to/results bash experiments/gpu/mjx_vs_native.sh table      # third call (Warp)
#
# robust_a: the robust fitness on MJX against native MuJoCo (400 gaits x 16 robots, the GPU
#           default precision: experiments/gpu/robust_gpu.py --parts agreement).
# robust_run: `edagait optimize --preset robust` on MJX, seed 0 alone (its wall time).
# robust_b: the same preset on native MuJoCo on this host's threads, seed 0 alone (the
#           16-thread wall time), then MJX seeds 1-4 as four processes side by side on the one
#           card (their gaits; wall times shared, not reported as a run's), each with a share of
#           the card's memory (side_by_side; SIDE_MEM_FRACTION overrides the share).
# table:    experiments/gpu/impl_table.py for MJX-Warp, MJX-JAX as shipped (with native MuJoCo
#           in the same process) and MJX-JAX tuned (XLA command buffers around loops, float64;
#           then float32 `highest` with them), one process each.
# single:   robust_a and table without Warp, in one call (when three calls do not fit).
# robust_warp: after `single` on the same machine: Warp's table row, then robust_run and the
#           16-thread native run of seed 0 (robust_b without the side-by-side seeds).
# mini:     the agreement around the robust gait and MJX-JAX as shipped (~5 minutes).
# study:    experiments/studies/baselines_gait.py --backend mjx --batch (issue 23 item 5).
# Warp comes in two parts (.wa/xa with `single`, .wb/xb with robust_warp: a tar of the wheel's
# files without warp-clang.so, warp.so xz-compressed) or in three (the wheel, split).
# Every run folder is packed into $OUT/runs_<part>.tgz (a call brings back 8 files at most).
# SMALL=1: tiny sizes, a smoke test on a CPU.
set -u -o pipefail
. "$(dirname "$0")/_blocks.sh"
call_start mjx_vs_native 555 table "${1:-}"
machine_header
ED="$PY -m edagait_jax.cli"
R="$OUT/runs"
mkdir -p "$R"
if [ "$SMALL" = 1 ]; then
    G="--generations 2 --population 8 --set confirm.robots=2 --set robust.models=2"
    A="--small"; T="--small"
else
    G=""; A="--robots 16 --gaits 400"; T=""
fi
export ED G R
. "$(dirname "$0")/_preset_runs.sh"  # opt, side_by_side
pack() { tar czf "$OUT/runs_$1.tgz" -C "$R" . 2>/dev/null; }
if [ "$WHAT" = robust_a ]; then
    block agreement_16 120 $PY experiments/gpu/robust_gpu.py --out "$OUT" --parts agreement $A
fi
if [ "$WHAT" = robust_run ]; then
    block mjx_seed0 170 bash -c "opt mjx 0"
    pack robust_run
fi
if [ "$WHAT" = robust_b ]; then
    block native16_seed0 150 bash -c "opt mujoco 0"
    block mjx_seeds1to4 180 bash -c "side_by_side mjx 1 2 3 4"
    pack robust_b
fi
if [ "$WHAT" = single ]; then  # one call without Warp: the robust agreement, then the JAX rows
    block agreement_16 100 $PY experiments/gpu/robust_gpu.py --out "$OUT" --parts agreement $A
    # around the robust preset's seed-0 gait (sigma 0.01), where gaits feasible on all 16 are
    # common (around the nominal none is)
    block agreement_16c 80 $PY experiments/gpu/robust_gpu.py --out "$OUT" --parts agreement $A \
        --center docs/data/robust_preset/gaits/seed0.json --sigma 0.01
fi
ensure_warp() {  # warp-lang into the first folder of PYTHONPATH, from what the calls carried
    $PY -c "import warp" 2>/dev/null && return 0
    mkdir -p /tmp/wparts; cp .wa/* .wb/* .wc/* /tmp/wparts/ 2>/dev/null
    if [ -f /tmp/wparts/xa ] && [ -f /tmp/wparts/xb ]; then
        # two parts of a tar of warp.so.xz and rest.tar.xz: the wheel's files without
        # warp-clang.so (Warp's CPU compiler; CUDA kernels compile through NVRTC in warp.so)
        local site=${PYTHONPATH%%:*} w=/tmp/wgpu
        mkdir -p "$w" && cat /tmp/wparts/xa /tmp/wparts/xb | tar xf - -C "$w" &&
            tar xJf "$w/rest.tar.xz" -C "$site" &&
            xz -dc -T4 "$w/warp.so.xz" > "$site/warp/bin/warp.so" 2>&1 | tee -a "$LOG"
    else  # the whole wheel in three parts
        local W=/tmp/warp_lang-1.20.0-py3-none-manylinux_2_28_x86_64.whl
        cat /tmp/wparts/part0 /tmp/wparts/part1 /tmp/wparts/part2 > "$W" 2>/dev/null &&
            $PY -m pip install -q --no-index --no-deps --no-compile --no-cache-dir \
                --target "${PYTHONPATH%%:*}" "$W" 2>&1 | tee -a "$LOG"
    fi
    $PY -c "import warp; print('warp-lang', warp.__version__)" 2>&1 | tee -a "$LOG"
}
if [ "$WHAT" = table ] || [ "$WHAT" = robust_warp ]; then
    ensure_warp
    block warp 190 $PY experiments/gpu/impl_table.py --out "$OUT" --impl warp --tag warp \
        --budget 150 $T
fi
if [ "$WHAT" = robust_warp ]; then  # the second of two calls: Warp's row, then the preset runs
    block mjx_seed0 170 bash -c "opt mjx 0"
    block native16_seed0 150 bash -c "opt mujoco 0"
    pack robust_warp
fi
if [ "$WHAT" = mini ]; then  # one short call: the robust agreement around a robust gait, then
    # MJX-JAX as shipped with native MuJoCo in the same process
    block agreement_16c 80 $PY experiments/gpu/robust_gpu.py --out "$OUT" --parts agreement $A \
        --center docs/data/robust_preset/gaits/seed0.json --sigma 0.01
    block jax_shipped 190 $PY experiments/gpu/impl_table.py --out "$OUT" --impl jax \
        --tag shipped --native --budget 150 $T
fi
if [ "$WHAT" = table ] || [ "$WHAT" = single ]; then
    block jax_shipped 190 $PY experiments/gpu/impl_table.py --out "$OUT" --impl jax \
        --tag shipped --native --budget 150 $T
    block jax_cmdbuf 80 env XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL \
        $PY experiments/gpu/impl_table.py --out "$OUT" --impl jax --tag cmdbuf_float64 \
        --robots 0 --budget 80 $T
    block jax_cmdbuf_highest 90 env XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL \
        $PY experiments/gpu/impl_table.py --out "$OUT" --impl jax --precision highest \
        --tag cmdbuf_highest --robots 0 --budget 70 $T
fi
if [ "$WHAT" = study ]; then  # the gait study (7 methods x 30 seeds, 4,000 evaluations) on MJX,
    # every method's seeds in one program; compared with the native study by
    # experiments/diagnostics/study_agreement.py afterwards
    SQ=""; [ "$SMALL" = 1 ] && SQ="--quick"
    block study 400 $PY experiments/studies/baselines_gait.py --backend mjx --batch --check-num 0 \
        --out "$R/study" $SQ
    pack study
fi
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
