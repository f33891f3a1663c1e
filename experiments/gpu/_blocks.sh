# Shared by the call scripts of this folder (sourced): the call's common variables
# (call_start), timed blocks within one call's budget (block) and the log's machine header.
call_start() {  # call_start NAME BUDGET DEFAULT_PART [PART]: OUT (default runs/NAME, made), PY
    # ($PYTHON or python3), TOTAL ($TOTAL_BUDGET or BUDGET s), START, LOG, WHAT (PART or
    # DEFAULT_PART) and SMALL (0 unless set)
    OUT=${OUT:-runs/$1}
    mkdir -p "$OUT"
    PY=${PYTHON:-python3}
    TOTAL=${TOTAL_BUDGET:-$2}
    START=$(date +%s)
    LOG="$OUT/log.txt"
    WHAT=${4:-$3}
    SMALL=${SMALL:-0}
}
left() { echo $(( TOTAL - ($(date +%s) - START) )); }
block() {  # block NAME BUDGET CMD...: run CMD for at most BUDGET s (less if the call's is spent)
    local name=$1 budget=$2 remain; shift 2
    remain=$(left)
    if [ "$remain" -lt 20 ]; then echo "## $name: SKIPPED (budget spent)" | tee -a "$LOG"; return 0; fi
    [ "$budget" -gt "$remain" ] && budget=$remain
    echo "## $name (budget $budget s, $(date +%T))" | tee -a "$LOG"
    timeout --kill-after=5 "$budget" "$@" 2>&1 | tee -a "$LOG"
    echo "## $name: rc=${PIPESTATUS[0]}" | tee -a "$LOG"
}
machine_header() {  # the card, the host's threads, jax and mujoco, at the top of the log (needs PY)
    { nvidia-smi --query-gpu=name,driver_version --format=csv,noheader 2>/dev/null
      echo "CPU threads: $(nproc)"
      $PY -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())"
    } 2>&1 | tee -a "$LOG"
}
