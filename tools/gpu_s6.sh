#!/usr/bin/env bash
# Session 6 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md).
#   PART=a: the force kernel with its registers capped (WARPDEM_FORCES_MAXREG 0 | 80 | 64, in turn, 2D and 3D 1e6),
#           the energy books' share in 3D (--energy on/off), and captured blocks that survive a changing
#           particle count (bench --graphs off/on at 12k, 1e5, 1e6, in turn); deferred-sync blocks
#           (--sync-every 1 4 16)                                                                (~6 min)
#   PART=b: where the seed hopper's step goes (tools/profile_run.py, 1 s of discharge), then the whole run to
#           drained with numerics.graph_block=32, numerics.sync_every=16 and neither                   (~7 min)
# Everything goes into one tarball under $OUT (a call brings back only a few files).
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s6_${PART:-a}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s6_${PART:-a}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/" 2>/dev/null; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:-a}" in
a)
  for cap in 0 80 64 0 80 64; do
    echo "WARPDEM_FORCES_MAXREG=$cap" | tee -a "$W/log.txt"
    WARPDEM_FORCES_MAXREG=$cap timeout 60 $B --dim 2 3 --n 1000000 --steps 200 --json "$W/maxreg_${cap}_$RANDOM.json" \
      2>&1 | grep -v "^Module" | tail -2 | tee -a "$W/log.txt"
  done; pack
  echo "energy books on/off, 3D and 2D 1e6" | tee -a "$W/log.txt"
  timeout 80 $B --dim 2 3 --n 1000000 --steps 200 --energy off --json "$W/energy_off.json" 2>&1 | grep -v "^Module" \
    | tail -2 | tee -a "$W/log.txt"; pack
  for g in off on off on; do
    echo "graphs $g" | tee -a "$W/log.txt"
    timeout 60 $B --n 12000 100000 1000000 --steps 400 --graphs $g --json "$W/graphs_${g}_$RANDOM.json" 2>&1 \
      | grep -v "^Module" | tail -3 | tee -a "$W/log.txt"
  done; pack
  echo "deferred sync (graphs off): sync_every 1 4 16, side by side, best of 2" | tee -a "$W/log.txt"
  timeout 90 $B --n 12000 100000 1000000 --steps 400 --graphs off --sync-every 1 4 16 --repeat 2 \
    --json "$W/sync_every.json" 2>&1 | grep -v "^Module" | tail -9 | tee -a "$W/log.txt"; pack ;;
b)
  timeout 100 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 --set run.steady_skip_start_s=0.2 \
    --json "$W/profile_run.json" 2>&1 | grep -v "^Module" | tee -a "$W/log.txt"; pack
  for case in "graph_block=32" "sync_every=16" "graph_block=0"; do
    tag=${case//=/_}
    ( time timeout 170 python3 -m warpdem run --device cuda:0 --quiet --set numerics.$case \
      --out "$W/seed_$tag" ) > "$W/seed_$tag.txt" 2>&1
    python3 -c "import json; d=json.load(open('$W/seed_$tag/results.json')); print('$case', d.get('status'), d.get('steps'), d.get('wall_s'))" \
      2>&1 | tee -a "$W/log.txt"
    rm -rf "$W/seed_$tag/frames" "$W/seed_$tag"/*.mcap "$W/seed_$tag"/*.rrd 2>/dev/null
    pack
  done ;;
esac
