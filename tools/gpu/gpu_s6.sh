#!/usr/bin/env bash
# Session 6 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md).
#   PART=a: change 13 (no tdt) against the tree before it (_prev/), the register cap (WARPDEM_FORCES_MAXREG 80, 64),
#           the energy books' share (--energy off), deferred-sync blocks (--sync-every 1 4 16) and captured
#           blocks (--graphs on) at 12k, 1e5, 1e6                                                 (~6 min)
#   PART=b: where the seed hopper's step goes (tools/profile_run.py, 1 s of discharge), then the whole run to
#           drained with numerics.graph_block=32, numerics.sync_every=16 and neither                   (~7 min)
#   PART=c: the seed hopper with the run defaults of the end of session 6 (sync_every auto, pooled rebuild
#           launches): profile, then whole runs with numerics.sync_every 0 (auto) and 1         (~5 min)
# Everything goes into one tarball under $OUT (a call brings back only a few files).
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s6_${PART:-a}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s6_${PART:-a}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/" 2>/dev/null; }
# the seed hopper: where the step goes (1 s of discharge), then one whole run to drained per numerics case
seed_profile_and_runs() {
  timeout 100 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 --set run.steady_skip_start_s=0.2 \
    --json "$W/profile_run.json" 2>&1 | grep -v "^Module" | tee -a "$W/log.txt"; pack
  for case in "$@"; do
    tag=${case//=/_}
    ( time timeout 170 python3 -m warpdem run --device cuda:0 --quiet --set numerics.$case \
      --out "$W/seed_$tag" ) > "$W/seed_$tag.txt" 2>&1
    python3 -c "import json; d=json.load(open('$W/seed_$tag/results.json')); print('$case', d.get('status'), d.get('steps'), d.get('wall_s'))" \
      2>&1 | tee -a "$W/log.txt"
    rm -rf "$W/seed_$tag/frames" "$W/seed_$tag"/*.mcap "$W/seed_$tag"/*.rrd 2>/dev/null
    pack
  done
}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:-a}" in
a)
  # 1. change 13 (the books' torque is tq: no tdt) against the tree before it (_prev/, made by
  #    `git archive 63654f1 warpdem | tar -x -C _prev`), interleaved, 2D and 3D at 1e6
  for rep in 1 2; do
    for tree in prev new; do
      echo "tree $tree (rep $rep)" | tee -a "$W/log.txt"
      D=$PWD; [ $tree = prev ] && D=$PWD/_prev  # (python -m imports from the working folder first)
      ( cd "$D" && PYTHONPATH=/tmp/site:$D timeout 80 $B --dim 2 3 --n 1000000 --steps 200 \
        --json "$W/tdt_${tree}_$rep.json" ) 2>&1 | grep -v "^Module" | tail -2 | tee -a "$W/log.txt"
    done
  done; pack
  # 2. the register cap (change 10) on the new tree: 80 and 64 (0 is step 1's "new")
  for cap in 80 64; do
    echo "WARPDEM_FORCES_MAXREG=$cap" | tee -a "$W/log.txt"
    WARPDEM_FORCES_MAXREG=$cap timeout 80 $B --dim 2 3 --n 1000000 --steps 200 --json "$W/maxreg_$cap.json" \
      2>&1 | grep -v "^Module" | tail -2 | tee -a "$W/log.txt"
  done; pack
  # 3. the energy books' share (books off)
  echo "energy books off, 2D and 3D 1e6" | tee -a "$W/log.txt"
  timeout 80 $B --dim 2 3 --n 1000000 --steps 200 --energy off --json "$W/energy_off.json" 2>&1 | grep -v "^Module" \
    | tail -2 | tee -a "$W/log.txt"; pack
  # 4. per-step syncs at small N: one by one, deferred-sync blocks (change 12), captured blocks (change 11)
  echo "deferred sync (graphs off): sync_every 1 4 16, side by side, best of 2" | tee -a "$W/log.txt"
  timeout 100 $B --n 12000 100000 1000000 --steps 400 --graphs off --sync-every 1 4 16 --repeat 2 \
    --json "$W/sync_every.json" 2>&1 | grep -v "^Module" | tail -9 | tee -a "$W/log.txt"; pack
  echo "graphs on (blocks of 32)" | tee -a "$W/log.txt"
  timeout 80 $B --n 12000 100000 1000000 --steps 400 --graphs on --repeat 2 --json "$W/graphs_on.json" 2>&1 \
    | grep -v "^Module" | tail -3 | tee -a "$W/log.txt"; pack ;;
b)
  seed_profile_and_runs "graph_block=32" "sync_every=16" "graph_block=0" ;;
c)
  # the new defaults (numerics.sync_every auto = 16 on CUDA, rebuild launches from the pool) against one step per sync
  seed_profile_and_runs "sync_every=0" "sync_every=1" ;;
esac
