#!/usr/bin/env bash
# Can the GPU evaluator be trusted? Precision, agreement with native MuJoCo, determinism.
#
# One call of at most ~9 minutes on one GPU, started from the repository root:
#
#     OUT=/path/to/results bash experiments/gpu/gpu_trust.sh
#
# Blocks (each in its own process where the XLA flags differ, each with a time budget; a block
# that would overrun the total budget is cut or skipped, and the summary says so):
#   1. throughput at P=32768, Newton 2/4, 4 steps, full evaluation: precision highest, default,
#      float64 (one process), then highest with deterministic GPU ops (another process);
#   2. agreement with native MuJoCo (host CPU threads) over 400 gaits from N(nominal, 0.02):
#      highest, default, float64, each evaluated twice by MJX (the repeat check);
#   3. determinism: the agreement at highest with deterministic ops (repeat 2); one-step probe
#      of which mjx.Data fields differ between identical calls (default flags); two optimize
#      runs of one seed in deterministic mode plus one stopped at 3 generations and resumed to
#      6, compared bit for bit (metrics.csv without elapsed_s, best_gait.json decision/metrics);
#   4. python -m pytest -q tests/test_physics.py, 3 times at the default settings.
#
# Files in $OUT (7, all small): log.txt (everything, as it happens), throughput.csv,
# agreement.jsonl, probe.jsonl, determinism.txt, pytest.txt, summary.md (written last).
# Scratch run directories go to $WORK (default: a fresh /tmp directory), not to $OUT.
#
#   5. (group "full", not in the default set) one whole optimize run at the default precision,
#      P=32768, 20 generations, with its long-replay confirmation (optimize_full.txt).
#
# SMALL=1 shrinks every size (P, gait counts, generations) for a smoke test on a CPU; the
# total budget is TOTAL_BUDGET seconds (default 520), PYTEST_RUNS the pytest repeats (3).
# PARTS picks the groups to run (default "throughput agreement determinism pytest"; the
# determinism group holds the probe and the optimize runs, "optimize" those runs alone).
set -u -o pipefail

OUT=${OUT:-runs/gpu_trust}
mkdir -p "$OUT"
WORK=${WORK:-$(mktemp -d /tmp/gpu_trust.XXXXXX)}
mkdir -p "$WORK"
PY=${PYTHON:-python3}
TOTAL=${TOTAL_BUDGET:-520}
PYTEST_RUNS=${PYTEST_RUNS:-3}
LOG="$OUT/log.txt"
START=$(date +%s)
# The flags of this shell without deterministic ops (blocks that want them pass --deterministic).
BASE_FLAGS=$(printf '%s' "${XLA_FLAGS:-}" | sed -E 's/--xla_gpu_deterministic_ops(=[^ ]*)?//g')

if [ "${SMALL:-0}" = 1 ]; then
    P=64; N=40; STEPS=1; OPT_P=8; OPT_Q=4; GENS=2; HALF=1; PROBE_P=16; SCALE=4; FULL_GENS=2
else
    P=32768; N=400; STEPS=4; OPT_P=256; OPT_Q=128; GENS=6; HALF=3; PROBE_P=32768; SCALE=1
    FULL_GENS=20
fi

PARTS=${PARTS:-throughput agreement determinism pytest}
want() { case " $PARTS " in *" $1 "*) return 0 ;; esac; return 1; }

left() { echo $(( TOTAL - ($(date +%s) - START) )); }

# block NAME BUDGET_S CMD...: run CMD under a time limit (BUDGET_S x SCALE, cut to what is left
# of the total), its output to stdout, the log and $WORK/NAME.out; "NAME rc seconds" goes to
# $WORK/blocks.txt.
block() {
    local name=$1 budget=$(( $2 * SCALE )); shift 2
    local remain
    remain=$(left)
    if [ "$remain" -lt 15 ]; then
        echo "## $name: SKIPPED (total budget spent)" | tee -a "$LOG"
        echo "$name skipped 0" >> "$WORK/blocks.txt"
        return 0
    fi
    [ "$budget" -gt "$remain" ] && budget=$remain
    echo "## $name (budget ${budget} s, $(date +%T)): $*" | tee -a "$LOG"
    local t0 rc
    t0=$(date +%s)
    timeout --kill-after=5 "$budget" "$@" 2>&1 | tee "$WORK/$name.out" | tee -a "$LOG"
    rc=${PIPESTATUS[0]}
    echo "## $name: rc=$rc ($(( $(date +%s) - t0 )) s)" | tee -a "$LOG"
    echo "$name $rc $(( $(date +%s) - t0 ))" >> "$WORK/blocks.txt"
    return 0
}

{
    echo "# gpu_trust $(date -u +%FT%TZ) SMALL=${SMALL:-0} WORK=$WORK"
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null
    echo "CPU threads: $(nproc)  XLA_FLAGS(base)='$BASE_FLAGS'"
    $PY -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())"
} 2>&1 | tee -a "$LOG"

# 1. Throughput ------------------------------------------------------------------------------
if want throughput; then
block throughput 95 env XLA_FLAGS="$BASE_FLAGS" $PY experiments/gpu/precision_throughput.py \
    --population $P --steps $STEPS --precision highest default float64 --csv "$OUT/throughput.csv"
block throughput_det 40 env XLA_FLAGS="$BASE_FLAGS" $PY experiments/gpu/precision_throughput.py \
    --population $P --steps $STEPS --precision highest --deterministic --csv "$OUT/throughput.csv"
fi

# 2. Agreement with native MuJoCo (repeat 2: also the in-process determinism check) -----------
if want agreement; then
block agreement 80 env XLA_FLAGS="$BASE_FLAGS" $PY experiments/diagnostics/backend_agreement.py \
    --num-gaits $N --sigma 0.02 --steps $STEPS --precision highest default float64 --repeat 2
grep -h '^{' "$WORK/agreement.out" >> "$OUT/agreement.jsonl" 2>/dev/null
fi

# 3. Determinism -----------------------------------------------------------------------------
if want determinism; then
block agreement_det 35 env XLA_FLAGS="$BASE_FLAGS" $PY experiments/diagnostics/backend_agreement.py \
    --num-gaits $N --sigma 0.02 --steps $STEPS --precision highest --repeat 2 --deterministic
grep -h '^{' "$WORK/agreement_det.out" >> "$OUT/agreement.jsonl" 2>/dev/null

block probe 30 env XLA_FLAGS="$BASE_FLAGS" $PY experiments/diagnostics/determinism_probe.py \
    --population $PROBE_P --repeat 3 --out "$WORK/probe"
cat "$WORK"/probe/probe_*.json 2>/dev/null | $PY -c \
    "import json,sys; print(json.dumps(json.loads(sys.stdin.read())))" >> "$OUT/probe.jsonl" \
    2>/dev/null
fi

if want determinism || want optimize; then
OPT=(-m edagait_jax.cli optimize --backend mjx --deterministic --population $OPT_P
     --selected $OPT_Q --checkpoint-every $HALF --no-figures --no-progress --seed 0)
block optimize_a 75 env XLA_FLAGS="$BASE_FLAGS" $PY "${OPT[@]}" --generations $GENS \
    --out "$WORK/opt_a"
block optimize_b 75 env XLA_FLAGS="$BASE_FLAGS" $PY "${OPT[@]}" --generations $GENS \
    --out "$WORK/opt_b"
block optimize_c 75 env XLA_FLAGS="$BASE_FLAGS" $PY "${OPT[@]}" --generations $HALF \
    --out "$WORK/opt_c"
block resume_c 75 env XLA_FLAGS="$BASE_FLAGS" $PY -m edagait_jax.cli resume "$WORK/opt_c" \
    --generations $GENS --no-figures --no-progress
$PY - "$WORK" >> "$OUT/determinism.txt" 2>&1 <<'EOF'
import csv, json, sys
from pathlib import Path

work = Path(sys.argv[1])


def table(run):
    with open(run / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in csv.DictReader(f)]


def gait(run):
    doc = json.loads((run / "best_gait.json").read_text())
    return {"decision": doc.get("decision"), "metrics": doc.get("metrics")}


def config(run):
    return json.loads((run / "config.json").read_text()).get("numerics")


a = work / "opt_a"
for name in ("opt_b", "opt_c"):
    b = work / name
    what = "same seed, fresh process" if name == "opt_b" else "stopped at half, resumed"
    try:
        same_m = table(a) == table(b)
        same_g = gait(a) == gait(b)
        verdict = "IDENTICAL" if (same_m and same_g) else "DIFFERENT"
        print(f"opt_a vs {name} ({what}): {verdict} (metrics.csv {len(table(a))} vs "
              f"{len(table(b))} rows equal: {same_m}; best_gait.json decision+metrics equal: "
              f"{same_g})")
    except Exception as e:  # a missing run (skipped, timed out) is reported, not fatal
        print(f"opt_a vs {name} ({what}): NOT COMPARED ({type(e).__name__}: {e})")
try:
    print("numerics of opt_a:", json.dumps(config(a)))
except Exception as e:
    print("numerics of opt_a: unavailable", e)
EOF
tee -a "$LOG" < "$OUT/determinism.txt" > /dev/null
fi

# 4. Physics tests at the default settings ---------------------------------------------------
if want pytest; then
for i in $(seq 1 "$PYTEST_RUNS"); do
    block "pytest_$i" 45 env XLA_FLAGS="$BASE_FLAGS" $PY -m pytest -q -p no:cacheprovider \
        tests/test_physics.py
    { echo "### run $i"; tail -n 25 "$WORK/pytest_$i.out" 2>/dev/null; } >> "$OUT/pytest.txt"
done
fi

# 5. One whole optimize run at the default precision -----------------------------------------
if want full; then
block optimize_full 150 env XLA_FLAGS="$BASE_FLAGS" $PY -m edagait_jax.cli optimize --backend mjx \
    --population $P --selected $(( P / 2 )) --generations $FULL_GENS --no-figures --no-progress \
    --seed 0 --out "$WORK/opt_full"
{ tail -n 3 "$WORK/optimize_full.out"
  $PY -c "import json,sys; print('numerics:', json.dumps(json.load(open(sys.argv[1])).get('numerics')))" \
      "$WORK/opt_full/config.json"; } > "$OUT/optimize_full.txt" 2>&1
tee -a "$LOG" < "$OUT/optimize_full.txt" > /dev/null
fi

# Summary ------------------------------------------------------------------------------------
$PY - "$OUT" "$WORK" > "$OUT/summary.md" 2>&1 <<'EOF'
import csv, json, sys
from pathlib import Path

out, work = Path(sys.argv[1]), Path(sys.argv[2])
print("# GPU trust summary\n")
print("Blocks (name, exit status, seconds; 124 = cut by its time budget):\n")
for line in (work / "blocks.txt").read_text().splitlines() if (work / "blocks.txt").exists() else []:
    print(f"    {line}")
print("\n## 1. Throughput (full evaluation, M physics steps/s)\n")
rows = list(csv.DictReader(open(out / "throughput.csv"))) if (out / "throughput.csv").exists() else []
ref = [float(r["physics_steps_per_s"]) for r in rows
       if r["precision"] == "highest" and r["deterministic_ops"] == "False"]
print("| precision | deterministic ops | P | M steps/s | vs highest | s/gen | compile s |")
print("|---|---|---:|---:|---:|---:|---:|")
for r in rows:
    v = float(r["physics_steps_per_s"])
    ratio = f"{v / ref[0]:.2f}x" if ref else "n/a"
    print(f"| {r['precision']} | {r['deterministic_ops']} | {r['population']} | {v / 1e6:.2f} "
          f"| {ratio} | {float(r['s_per_generation']):.3f} | {float(r['compile_s']):.1f} |")
print("\n## 2-3. Agreement with native MuJoCo, repeatability\n")
res = [json.loads(l) for l in open(out / "agreement.jsonl")] if (out / "agreement.jsonl").exists() else []
keys = ("feasibility_agreement", "spearman_fitness", "spearman_cost_feasible",
        "num_jointly_feasible", "overlap_mean", "overlap_worst", "same_best",
        "best_ref_feasible_in_other")
print("| precision | det. ops | N | " + " | ".join(keys) + " | repeat max diff | flips | bit-identical |")
print("|" + "---|" * (len(keys) + 6))
for r in res:
    rep = r.get("repeats", {})
    cells = [f"{r[k]:.3f}" if isinstance(r[k], float) else str(r[k]) for k in keys]
    print(f"| {r['precision']} | {r['numerics']['deterministic_ops']} | {r['num_gaits']} | "
          + " | ".join(cells) + f" | {rep.get('max_abs_diff_any', '')} | "
          f"{rep.get('feasibility_flips', '')} | {rep.get('bit_identical', '')} |")
print("\n## 3. One-step probe (default flags): mjx.Data fields differing between identical calls\n")
for l in open(out / "probe.jsonl") if (out / "probe.jsonl").exists() else []:
    p = json.loads(l)
    print(f"P={p['population']}, {p['repeat']} calls, bit-identical: {p['bit_identical']}")
    for d in p["differing"]:
        print(f"    {d['field']}: max |diff| {d['max_abs_diff']:.3g} in {d['gaits_differing']} gaits")
print("\n## 3. Optimize runs in deterministic mode\n")
print((out / "determinism.txt").read_text() if (out / "determinism.txt").exists() else "(none)")
if (out / "optimize_full.txt").exists():
    print("## 5. One whole optimize run at the default precision\n")
    print((out / "optimize_full.txt").read_text())
print("## 4. tests/test_physics.py\n")
for f in sorted(work.glob("pytest_*.out")):
    lines = [l for l in f.read_text().splitlines() if l.strip()]
    print(f"    {f.stem}: {lines[-1] if lines else '(no output)'}")
EOF
tee -a "$LOG" < "$OUT/summary.md"
echo "## done in $(( $(date +%s) - START )) s" | tee -a "$LOG"
