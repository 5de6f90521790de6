#!/usr/bin/env bash
# Accuracy against run time on the GPU machine (no network): `warpdem study accuracy` on the seed
# hopper (configs/hopper2d_seed.toml, 12,000 discs) on cuda:0, plus the device axis (cpu vs cuda:0)
# on the reduced scene. Writes under $OUT: seed/{results.jsonl,report.md,accuracy.png},
# reduced_devices/{...}, gpu.txt, log.txt.
#
# usage (after warp is installed on the device, see ../shared/gpu/README.md):
#   bash tools/gpu/gpu_accuracy.sh [quick|full]     (default quick)
#
# quick: dt_fraction 0.1 0.05 0.02 x stiffness 1 0.1, float32 and float64, window 1 s, 2 seeds;
#        reference float64, dt_fraction 0.02. About 9 min of H100 time (estimated from the seed
#        run's 6.5e3 steps/s: 2.2 s of simulated time per run, 170k steps at dt_fraction 0.05).
# full:  dt_fraction 0.2 0.1 0.05 0.02 x stiffness 1 0.1 0.01, windows 1 and 2 s, 2 seeds,
#        reference float64 dt_fraction 0.02 window 2 s: about 14 min.
# Each call stops starting new runs after BUDGET_S seconds (default 480, under the 10 min per
# call) and prints "N runs remain". The study resumes where it stopped when its results.jsonl is
# there: on the same warm machine nothing is needed; on a fresh one, copy the fetched
# $OUT/seed/results.jsonl to runs/gpu_accuracy/seed/results.jsonl here and carry that path
# (carry: ["runs/gpu_accuracy"]), then run the same command again. Finished runs are never redone.
# Render the report here afterwards (matplotlib, same numbers):
#   warpdem study accuracy configs/hopper2d_seed.toml --out runs/gpu_accuracy/seed --report-only \
#     --set run.discharge_max_s=1.3 --experiment-q 6.22e-3 --experiment-inputs 0.00227 0.025 25.3 0.35 [grid flags]
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
MODE=${1:-quick}
BUDGET_S=${BUDGET_S:-480}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
git rev-parse --short HEAD 2>/dev/null | tee -a "$OUT/gpu.txt"

EXP=(--experiment-q 6.22e-3 --experiment-inputs 0.00227 0.025 25.3 0.35)
if [ "$MODE" = full ]; then
  GRID=(--dt-fraction 0.2 0.1 0.05 0.02 --stiffness 1 0.1 0.01 --precision float32 float64 --window-s 1.0 2.0 --seeds 7 8)
else
  GRID=(--dt-fraction 0.1 0.05 0.02 --stiffness 1 0.1 --precision float32 float64 --window-s 1.0 --seeds 7 8)
fi
STUDY=runs/gpu_accuracy/seed
mkdir -p "$STUDY"
t0=$(date +%s)
# the seed scene, 1.0 s window after the 0.3 s start transient (run.discharge_max_s = 1.3 s)
python3 -m warpdem study accuracy configs/hopper2d_seed.toml --device cuda:0 --out "$STUDY" --quiet \
  --set run.discharge_max_s=1.3 "${GRID[@]}" "${EXP[@]}" --budget-s "$BUDGET_S" 2>&1 \
  | grep -v "RuntimeWarning\|diag = sim" | tee "$OUT/log.txt"
rc=${PIPESTATUS[0]}
mkdir -p "$OUT/seed"
cp "$STUDY/results.jsonl" "$STUDY/report.md" "$OUT/seed/" 2>/dev/null
cp "$STUDY/accuracy.png" "$OUT/seed/" 2>/dev/null
echo "seed study rc=$rc (0 complete, 3 runs remain), $(( $(date +%s) - t0 )) s" | tee -a "$OUT/log.txt"

# the device axis on the reduced scene (300 discs: small for a GPU, the launch overhead shows);
# only once the seed study is complete and when time is left in this call
if [ "$rc" = 0 ] && [ $(( $(date +%s) - t0 )) -lt $(( BUDGET_S - 60 )) ]; then
  R=runs/gpu_accuracy/reduced_devices
  python3 -m warpdem study accuracy configs/hopper2d_accuracy.toml --device cuda:0 cpu --dt-fraction 0.05 0.02 \
    --stiffness 1 --precision float32 --window-s 1.0 --seeds 7 8 --out "$R" --quiet --budget-s 120 2>&1 \
    | grep -v "RuntimeWarning\|diag = sim" | tee -a "$OUT/log.txt"
  mkdir -p "$OUT/reduced_devices"
  cp "$R/results.jsonl" "$R/report.md" "$OUT/reduced_devices/" 2>/dev/null
  cp "$R/accuracy.png" "$OUT/reduced_devices/" 2>/dev/null
fi
