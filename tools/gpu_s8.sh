#!/usr/bin/env bash
# Session 8 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md).
#   PART=a: the sliced-ELL pair list (change 18, list_lanes 32) against CSR on the H100: the force-pass
#           ladder's warpdem rows (scatter and records, books on and off), the bench 2D/3D at 1e6 with
#           WARPDEM_LIST_LANES 1 and 32 interleaved (scatter and records), the force-pass tests on CUDA
#           (sliced lists against CSR), the per-kernel profile of the 3D bench step with 32 lanes  (~7 min)
#   PART=b: the full pair list (change 19): the ladder's full-list rungs (tools/force_floor.py full_ell*) and
#           warpdem's full pass against scatter over CSR and sliced lists, 1e6; the bench scatter against full at
#           1e6, 1e7 (2D), 4e6 (3D) and 1e5; the CUDA tests of the force passes and of the files with 3D
#           scenes (3D now defaults to 32 lanes on CUDA)                                               (~5 min)
#   PART=c (next session; run PART=b first, then b2): the CUDA suites with the 3D default of 32 lanes
#           (verification and stability, -k cuda), the bench scatter against full at 1e7 (2D) / 4e6 (3D) and
#           the 1e5 scaling rows, the seed hopper to drained on the defaults                         (~9 min)
# Everything goes into one tarball under $OUT (a call brings back only a few files).
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s8_${PART:-a}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s8_${PART:-a}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:-a}" in
a)
  echo "force floor: warpdem's pass over CSR and over the sliced list, 1e6" | tee -a "$W/log.txt"
  timeout 200 python3 tools/force_floor.py --device cuda:0 --dim 2 3 --n 1000000 --reps 20 \
    --only read "records pass" "sliced list 32" "sliced list 32, records pass" --json "$W/floor_a.json" 2>&1 | log
  pack
  for L in 1 32 1 32; do
    echo "bench WARPDEM_LIST_LANES=$L" | tee -a "$W/log.txt"
    WARPDEM_LIST_LANES=$L timeout 80 $B --dim 3 2 --n 1000000 --steps 200 --force-pass scatter records \
      --json "$W/bench_lanes_${L}_$RANDOM.json" 2>&1 | log | tail -5; pack
  done
  echo "tests: force passes on CUDA (sliced lists against CSR)" | tee -a "$W/log.txt"
  timeout 120 python3 -m pytest -q -x tests/verification/test_force_pass.py 2>&1 | tail -3 | tee -a "$W/log.txt"
  pack
  for FP in scatter records; do
    echo "profile 3D 1e6, lanes 32, $FP" | tee -a "$W/log.txt"
    WARPDEM_LIST_LANES=32 timeout 60 python3 tools/profile_step.py --dim 3 --n 1000000 --force-pass $FP \
      --json "$W/prof3d_L32_$FP.json" 2>&1 | log | head -25; pack
  done ;;
b)
  echo "bench 1e6: scatter against full (3D default lanes 32, 2D 1)" | tee -a "$W/log.txt"
  timeout 80 $B --dim 3 2 --n 1000000 --steps 200 --force-pass scatter full --json "$W/bench_full_1e6.json" 2>&1 \
    | log | tail -5; pack
  echo "force floor: the full-list rung and warpdem's full pass over the sliced list, 1e6" | tee -a "$W/log.txt"
  timeout 150 python3 tools/force_floor.py --device cuda:0 --dim 3 2 --n 1000000 --reps 20 \
    --only full_ell_books "sliced list 32" "full pass, sliced list 32" --json "$W/floor_b.json" 2>&1 | log; pack ;;
b2)
  echo "tests on CUDA: the full pass against scatter" | tee -a "$W/log.txt"
  timeout 90 python3 -m pytest -q -p no:cacheprovider tests/verification/test_force_pass.py -k "full" \
    2>&1 | tail -4 | tee -a "$W/log.txt"; pack ;;
c)
  echo "CUDA suites (3D scenes on the sliced list by default)" | tee -a "$W/log.txt"
  timeout 260 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k cuda tests/verification \
    tests/stability 2>&1 | tail -6 | tee -a "$W/log.txt"; pack
  echo "bench 2D 1e7, 3D 4e6, 1e5: scatter and full" | tee -a "$W/log.txt"
  timeout 80 $B --dim 2 --n 10000000 --steps 100 --force-pass scatter full --json "$W/bench_2d1e7.json" 2>&1 \
    | log | tail -3; pack
  timeout 80 $B --dim 3 --n 4000000 --steps 100 --force-pass scatter full --json "$W/bench_3d4e6.json" 2>&1 \
    | log | tail -3; pack
  timeout 60 $B --dim 2 3 --n 100000 --steps 400 --force-pass scatter full --json "$W/bench_1e5.json" 2>&1 \
    | log | tail -5; pack
  echo "seed hopper to drained (defaults)" | tee -a "$W/log.txt"
  ( time timeout 150 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed" ) > "$W/seed.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed/results.json')); print('seed', d.get('status'), d.get('steps'), d.get('wall_s'))" \
    2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed/frames" "$W/seed"/*.mcap "$W/seed"/*.rrd 2>/dev/null; pack ;;
esac
