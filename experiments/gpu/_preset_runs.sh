# Shared by mjx_vs_native.sh and mjx_settings.sh of this folder (sourced): runs of `edagait
# optimize --preset robust`, each its wall time. Needs ED (the command line), G (extra optimize
# arguments, e.g. the SMALL=1 sizes) and R (the runs folder) set by the caller.
opt() {  # opt BACKEND SEED [NAME ARGS...]: one robust-preset run (with ARGS), its wall time in
    # R/<backend>_s<seed>[_NAME].wall_s, its output in R/<...>.log, its run folder R/<...>/
    local b=$1 s=$2 name=${3:-}; shift 2; [ $# -gt 0 ] && shift
    local d="$R/${b}_s${s}${name:+_$name}"
    local t0; t0=$(date +%s.%N)
    $ED optimize --preset robust --backend "$b" --seed "$s" $G "$@" --no-check --no-figures \
        --no-progress --out "$d" > "$d.log" 2>&1
    local rc=$?
    awk -v t0="$t0" -v t1="$(date +%s.%N)" 'BEGIN{printf "%.1f\n", t1 - t0}' > "$d.wall_s"
    echo "$b seed $s ${name}: rc=$rc wall $(cat "$d.wall_s") s; $(tail -n 2 "$d.log" | tr '\n' ' ')"
}
side_by_side() {  # side_by_side BACKEND SEED...: one process per seed, all at once
    # Each process gets its share of the card's memory: by default JAX preallocates 75 % of it
    # in every process, so four at once ran out of memory (2026-12-20, H200: seeds 1 and 3 died
    # of CUDA_ERROR_OUT_OF_MEMORY). No preallocation, and a cap of SIDE_MEM_FRACTION (default
    # 0.9 / the number of processes) under the variable's current name (jaxlib refuses it set
    # under both names, so the deprecated XLA_PYTHON_CLIENT_MEM_FRACTION is unset here).
    local b=$1; shift
    local frac=${SIDE_MEM_FRACTION:-$(awk -v n=$# 'BEGIN{printf "%.3f", 0.9 / n}')}
    echo "side by side: $# processes, each XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_CLIENT_MEM_FRACTION=$frac"
    for s in "$@"; do
        ( unset XLA_PYTHON_CLIENT_MEM_FRACTION
          export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_CLIENT_MEM_FRACTION="$frac"
          opt "$b" "$s" ) &
    done
    wait
}
export -f opt side_by_side
