#!/usr/bin/env bash
# Session 13 GPU rounds for issue 8, change 33 (the neighbour rebuild as a captured graph; run after the warp
# install of ../shared/gpu/README.md) and change 34 (deferred blocks as captured graphs). WARPDEM_CAPTURE_REBUILD and
# WARPDEM_CAPTURE_BLOCKS = 0 / 1 turn them off / on (default: on, CUDA):
#   PART=s:  the seed hopper to drained: both on, both off, the rebuild only (SEEDS, default "on off rb")   (~3 min)
#   PART=b:  the bench, both off / on interleaved: 2D 12k, 1e5, 1e6 and 3D 1e5, 1e6 (ROUNDS)              (~3 min)
#   PART=t:  the CUDA tests of the rebuild's paths (graph blocks, restart, force passes, engine contracts,
#            reinjection, pair memo)                                                                  (~3 min)
#   PART=l:  the large rows on the defaults: 2D 1e7, 3D 4e6                                              (~2 min)
# Every part packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s13_${PART}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s13_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/log_${PART}.txt" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
seed() {  # seed hopper to drained: $1 label, rest --set overrides
  local L=$1; shift
  ( time timeout 200 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed_$L" "$@" ) > "$W/seed_$L.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$L/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed $L', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), f.get('particles_per_s'))" \
    2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed_$L/frames" "$W/seed_$L"/*.mcap "$W/seed_$L"/*.rrd "$W/seed_$L"/*.png "$W/seed_$L"/*.csv 2>/dev/null
}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:?set PART to s, b, t or l}" in
s)
  for C in ${SEEDS:-on off rb}; do
    case $C in on) R=1; K=1 ;; off) R=0; K=0 ;; rb) R=1; K=0 ;; esac
    WARPDEM_CAPTURE_REBUILD=$R WARPDEM_CAPTURE_BLOCKS=$K seed "cap_$C"; pack
  done ;;
b)
  for C in ${ROUNDS:-off on off on}; do
    V=1; [ $C = off ] && V=0
    export WARPDEM_CAPTURE_REBUILD=$V WARPDEM_CAPTURE_BLOCKS=$V
    timeout 100 $B --dim 2 --n 12000 100000 1000000 --steps 400 \
      --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 | log | tail -4
    timeout 100 $B --dim 3 --n 100000 1000000 --steps 400 \
      --json "$W/bench3_${C}_$(date +%s%N).json" 2>&1 | log | tail -3; pack
  done ;;
t)
  timeout 290 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_graph_blocks.py \
    tests/verification/test_restart.py tests/verification/test_engine_contracts.py tests/verification/test_force_pass.py \
    tests/verification/test_reinjection.py tests/verification/test_pair_memo.py tests/unit > "$W/t.txt" 2>&1
  tail -15 "$W/t.txt" | tee -a "$W/log.txt"; pack ;;
l)
  timeout 150 $B --dim 2 --n 10000000 --steps 200 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -2; pack
  timeout 150 $B --dim 3 --n 4000000 --steps 200 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -2; pack ;;
esac
