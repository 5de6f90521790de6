#!/usr/bin/env bash
# Session 18 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md); each part packs
# its results into $OUT as it goes (calls may be cut short):
#   PART=next: tools/gpu/gpu_s17.sh's CUDA tests of the packed records and its A/B at 1e6 (PART=ab; prepare the trees
#              here first: python3 tools/ab_trees.py prepare 540c345)                                  (~3 min)
#   PART=t:    tools/gpu/gpu_s17.sh PART=t, the closing table on the defaults                               (~4 min)
#   PART=s:    the seed hopper to drained on the defaults, then the CUDA warm start of the CI scene with warp's
#              bytecode compiled, its profile by own time and python -X importtime                     (~2 min)
#   (PART=w2 / w3, the A/B of changes 47-48, the tiled cell order and the shared-memory window, ran by hand in
#   session 18 and the changes were reverted: see docs/performance.md and git show daed0b2)
#   PART=bd:   the 2D bench at 1e6 with WARPDEM_BLOCK_DIM = 256, 96, 64, 256 (the register file holds 18 warps an SM
#              of the 110-register scatter pass; blocks of 256 fit 16, of 64 or 96 fit 18)             (~1.5 min)
#   PART=ncu:  Nsight Compute (/usr/local/cuda/bin/ncu on the H100 machine) on the force pass and integrate of the
#              benchmark packing, tools/ncu_forces.py: 2D 1e6 (scatter, packed) and 3D 1e6 (the full pass): the
#              sections of docs/gpu_s18/ncu/ (speed of light, memory, warp state, occupancy; ~8 s a dimension)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
case "${PART:?set PART}" in
next)
  W=/tmp/s17_next; mkdir -p "$W"
  timeout 90 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    > "$W/t_packed.txt" 2>&1
  tail -4 "$W/t_packed.txt"; tar czf "$OUT/s17_next.tgz" -C "$W" .
  AB_N=1000000 PART=ab bash tools/gpu/gpu_s17.sh ;;
t) PART=t bash tools/gpu/gpu_s17.sh ;;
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
bd)
  W=/tmp/s18_bd; mkdir -p "$W"
  for B in 256 96 64 256; do
    WARPDEM_BLOCK_DIM=$B timeout 40 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 \
      --json "$W/b2_bd${B}_$RANDOM.json" 2>&1 | grep -v "^Module" | tail -1 | sed "s/^/block $B /"
    tar czf "$OUT/s18_bd.tgz" -C "$W" .
  done ;;
ncu)
  W=/tmp/s18_ncu; mkdir -p "$W"
  NCU=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
  echo "ncu: ${NCU:-none}"; [ -n "$NCU" ] || exit 0
  for D in 2 3; do
    timeout 90 "$NCU" -k regex:"make_forces|integrate" --launch-skip 6 --launch-count 3 --section SpeedOfLight \
      --section MemoryWorkloadAnalysis --section WarpStateStats --section Occupancy --section LaunchStats \
      --section SchedulerStats python3 tools/ncu_forces.py --dim $D --n 1000000 --warm 10 --steps 4 > "$W/ncu${D}d.txt" 2>&1
    grep -E "forces_|integrate_|Duration|DRAM Throughput|L1/TEX Hit|L2 Hit|Compute \(SM\) Thr|Achieved Occupancy|Registers Per|No Eligible" \
      "$W/ncu${D}d.txt" | cut -c1-110 | head -40
    tar czf "$OUT/s18_ncu.tgz" -C "$W" .
  done ;;
esac
