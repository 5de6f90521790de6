#!/usr/bin/env bash
# Session 18 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md); each part packs
# its results into $OUT as it goes (calls may be cut short):
#   PART=next: tools/gpu_s17.sh's CUDA tests of the packed records and its A/B at 1e6 (PART=ab; prepare the trees
#              here first: python3 tools/ab_trees.py prepare 540c345)                                  (~3 min)
#   PART=t:    tools/gpu_s17.sh PART=t, the closing table on the defaults                               (~4 min)
#   PART=s:    the seed hopper to drained on the defaults, then the CUDA warm start of the CI scene with warp's
#              bytecode compiled, its profile by own time and python -X importtime                     (~2 min)
#   PART=w2:   the CUDA tests of the tiled order and the window (tests/verification/test_cell_order_window.py), then
#              the 2D bench at 1e6 (and 1e5) over (WARPDEM_CELL_TILE, WARPDEM_ACC_WINDOW) = (0,0) (16,0) (16,32)
#              (8,32), ROUNDS rounds interleaved (default 2)                                            (~3 min)
#   PART=w3:   the 3D bench at 1e6: scatter (0,0) (4,0) (4,64) (8,64), full (0,0) (4,0)                  (~2 min)
#   PART=ncu:  Nsight Compute (if the machine has it) on the force pass and integrate of the benchmark packing,
#              tools/ncu_forces.py: 2D 1e6 (scatter, packed records) and 3D 1e6 (the full pass)           (~3 min)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
case "${PART:?set PART}" in
next)
  W=/tmp/s17_next; mkdir -p "$W"
  timeout 90 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    > "$W/t_packed.txt" 2>&1
  tail -4 "$W/t_packed.txt"; tar czf "$OUT/s17_next.tgz" -C "$W" .
  AB_N=1000000 PART=ab bash tools/gpu_s17.sh ;;
t) PART=t bash tools/gpu_s17.sh ;;
s)
  W=/tmp/s18_s; mkdir -p "$W"
  timeout 100 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed" configs/hopper2d_seed.toml > "$W/seed.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed/results.json')); f=d['flow_rate'] or {}; \
print('seed', d['status'], d['steps'], round(d['wall_s'], 1), round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', \
f.get('particles_per_s'), f.get('particles_per_s_err'), d.get('energy', {}).get('residual_relative'))"
  cp "$W/seed/results.json" "$W/seed_results.json"; rm -rf "$W/seed"; tar czf "$OUT/s18_s.tgz" -C "$W" .
  timeout 60 python3 -m compileall -q /tmp/site/warp > /dev/null 2>&1
  timeout 120 python3 tools/bench_startup.py --device cuda:0 --repeat 2 --json "$W/startup_cuda.json" \
    --profile "$W/startup_prof.txt" 2>&1 | grep -v "^Module" | tail -4
  python3 -c "import pstats; pstats.Stats('$W/startup_prof.txt.prof').sort_stats('tottime').print_stats(45)" \
    > "$W/startup_tottime.txt" 2>&1; sed -n 1,70p "$W/startup_tottime.txt" | cut -c1-150
  python3 -X importtime -c "import warp, warpdem.run" 2> "$W/importtime.txt"; sort -t'|' -k2 -n "$W/importtime.txt" | tail -25
  tar czf "$OUT/s18_s.tgz" -C "$W" . ;;
w2)
  W=/tmp/s18_w; mkdir -p "$W"
  [ -n "${NO_TESTS:-}" ] || { timeout 150 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda \
    tests/verification/test_cell_order_window.py > "$W/t_window.txt" 2>&1; tail -4 "$W/t_window.txt"; }
  tar czf "$OUT/s18_w.tgz" -C "$W" .
  for R in $(seq 1 "${ROUNDS:-2}"); do
    for C in ${W2_CONFIGS:-0,0 16,0 16,32 8,32}; do
      WARPDEM_CELL_TILE=${C%,*} WARPDEM_ACC_WINDOW=${C#*,} timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 \
        --n ${W2_N:-100000 1000000} --steps 400 --json "$W/b2_${C/,/_}_r$R${TAG:-}.json" 2>&1 | grep -v "^Module" | tail -2 \
        | sed "s/^/tile,win $C r$R /"
      tar czf "$OUT/s18_w.tgz" -C "$W" .
    done
  done ;;
w3)
  W=/tmp/s18_w3; mkdir -p "$W"
  for C in ${W3_CONFIGS:-scatter:0,0 scatter:4,0 scatter:4,64 scatter:8,64 full:0,0 full:4,0}; do
    P=${C%:*}; T=${C#*:}
    WARPDEM_CELL_TILE=${T%,*} WARPDEM_ACC_WINDOW=${T#*,} timeout 80 python3 -m warpdem bench --device cuda:0 --dim 3 \
      --n 1000000 --steps 200 --force-pass $P --json "$W/b3_${P}_${T/,/_}.json" 2>&1 | grep -v "^Module" | tail -1 \
      | sed "s/^/$P tile,win $T /"
    tar czf "$OUT/s18_w3.tgz" -C "$W" .
  done ;;
ncu)
  W=/tmp/s18_ncu; mkdir -p "$W"
  NCU=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
  echo "ncu: ${NCU:-none}"; [ -n "$NCU" ] || exit 0
  for D in 2 3; do
    timeout 200 "$NCU" -k regex:"forces|integrate" --launch-skip 4 --launch-count 4 --set full \
      -o "$W/ncu_${D}d" python3 tools/ncu_forces.py --dim $D --n 1000000 --warm 20 --steps 4 > "$W/ncu_${D}d.log" 2>&1
    tail -3 "$W/ncu_${D}d.log"
    timeout 60 "$NCU" -i "$W/ncu_${D}d.ncu-rep" --page details > "$W/ncu_${D}d.txt" 2>&1
    grep -E "^  [a-z_]+|Duration|Memory Throughput|DRAM Throughput|L1/TEX Hit|L2 Hit|Compute \(SM\)|Achieved Occupancy|Registers Per|Issued Warp|No Eligible|Stall" \
      "$W/ncu_${D}d.txt" | head -60
    tar czf "$OUT/s18_ncu.tgz" -C "$W" .
  done ;;
esac
