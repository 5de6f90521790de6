#!/usr/bin/env bash
# Session 7 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md).
#   PART=a: the force pass against a ladder of minimal kernels and scene variants (tools/force_floor.py,
#           2D and 3D at 1e6), the seed hopper's profile (tools/profile_run.py) on the session-start tree
#           (_prev/) and this one, the bench at 1e6 / 1e7 (2D) and 1e6 / 4e6 (3D), one whole seed run on
#           the defaults, the CI scene's time to first step                                        (~8 min)
#   PART=b: the records pass (change 17): the ladder (records against the default), the bench scatter vs
#           records at 1e6, its tests on CUDA, records at 1e7 / 4e6, the seed profile A/B of PART=a again
#           (_prev/ made whole: it needs model/)                                                   (~6 min)
#   PART=c: the ELL layout check: history over CSR and ELL lists, the ELL records rung (~2 min)
#   PART=d: the sliced-ELL pair list (WARPDEM_LIST_LANES=32) against CSR, scatter and records, 1e6 (~2 min)
# Everything goes into one tarball under $OUT (a call brings back only a few files).
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s7_${PART:-a}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s7_${PART:-a}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
seed_run() {  # one whole seed-hopper run to drained: $1 = a numerics override (or "-")
  local case=$1 tag=${1//=/_} set=()
  [ "$case" != "-" ] && set=(--set "numerics.$case")
  ( time timeout 170 python3 -m warpdem run --device cuda:0 --quiet "${set[@]}" --out "$W/seed_$tag" ) \
    > "$W/seed_$tag.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$tag/results.json')); print('seed $case', d.get('status'), d.get('steps'), d.get('wall_s'))" \
    2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed_$tag/frames" "$W/seed_$tag"/*.mcap "$W/seed_$tag"/*.rrd 2>/dev/null
}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:-a}" in
a)
  echo "force floor ladder, 1e6" | tee -a "$W/log.txt"
  timeout 280 python3 tools/force_floor.py --device cuda:0 --dim 2 3 --n 1000000 --reps 20 --json "$W/floor.json" \
    2>&1 | log; pack
  # the seed hopper's profile (1 s of discharge): the session-start tree (_prev/, `git archive 7c0b6f5 warpdem
  # configs` + this tools/profile_run.py) against this one (one read-back per rebuild), interleaved
  for tree in prev new prev new; do
    echo "seed profile, tree $tree" | tee -a "$W/log.txt"
    D=$PWD; [ $tree = prev ] && D=$PWD/_prev
    ( cd "$D" && PYTHONPATH=/tmp/site:$D timeout 100 python3 tools/profile_run.py --device cuda:0 \
      --set run.discharge_max_s=1.0 --set run.steady_skip_start_s=0.2 --json "$W/profile_$tree.json" ) 2>&1 | log
    pack
  done
  echo "bench 2D 1e6 1e7" | tee -a "$W/log.txt"
  timeout 120 $B --dim 2 --n 1000000 10000000 --steps 200 --json "$W/bench2d.json" 2>&1 | log | tail -3; pack
  echo "bench 3D 1e6 4e6" | tee -a "$W/log.txt"
  timeout 120 $B --dim 3 --n 1000000 4000000 --steps 200 --json "$W/bench3d.json" 2>&1 | log | tail -3; pack
  seed_run -; pack
  echo "startup" | tee -a "$W/log.txt"
  timeout 60 python3 tools/bench_startup.py --scene configs/hopper2d_ci.toml --device cuda:0 --repeat 1 \
    --json "$W/startup.json" 2>&1 | log | tail -6; pack ;;
b)
  # the records pass (change 17) on CUDA
  echo "force floor: records against the default, 1e6" | tee -a "$W/log.txt"
  timeout 150 python3 tools/force_floor.py --device cuda:0 --dim 2 3 --n 1000000 --reps 20 \
    --only read "records pass" --json "$W/floor_b.json" 2>&1 | log; pack
  echo "bench: scatter against records, 1e6, best of 2" | tee -a "$W/log.txt"
  timeout 120 $B --dim 2 3 --n 1000000 --steps 200 --force-pass scatter records --repeat 2 \
    --json "$W/bench_records.json" 2>&1 | log | tail -5; pack
  echo "tests: force passes, graph blocks and restarts with the records pass" | tee -a "$W/log.txt"
  timeout 100 python3 -m pytest -q -x tests/verification/test_force_pass.py 2>&1 | tail -2 | tee -a "$W/log.txt"
  WARPDEM_FORCE_PASS=records timeout 100 python3 -m pytest -q -x tests/verification/test_graph_blocks.py \
    tests/verification/test_restart.py 2>&1 | tail -2 | tee -a "$W/log.txt"; pack
  echo "bench records 1e7 (2D), 4e6 (3D)" | tee -a "$W/log.txt"
  timeout 60 $B --dim 2 --n 10000000 --steps 200 --force-pass records --json "$W/bench_rec_2d1e7.json" 2>&1 | log \
    | tail -2; pack
  timeout 60 $B --dim 3 --n 4000000 --steps 200 --force-pass records --json "$W/bench_rec_3d4e6.json" 2>&1 | log \
    | tail -2; pack
  for tree in prev new; do
    echo "seed profile, tree $tree" | tee -a "$W/log.txt"
    D=$PWD; [ $tree = prev ] && D=$PWD/_prev
    ( cd "$D" && PYTHONPATH=/tmp/site:$D timeout 70 python3 tools/profile_run.py --device cuda:0 \
      --set run.discharge_max_s=0.6 --set run.steady_skip_start_s=0.2 --json "$W/profile_$tree.json" ) 2>&1 \
      | log | grep -E "on cuda|_rebuild|GPU busy"
    pack
  done ;;
c)
  # the ELL layout check (session 7's last reading): the history rung over CSR and over an ELL copy, and the
  # ELL records rung (no atomics), against warpdem's pass, 1e6
  echo "force floor: CSR against ELL, 1e6" | tee -a "$W/log.txt"
  timeout 150 python3 tools/force_floor.py --device cuda:0 --dim 2 3 --n 1000000 --reps 20 --no-variants \
    --only read normal history history_ell records_ell --json "$W/floor_c.json" 2>&1 | log; pack
  echo "seed profile (removed particles booked from one packed read)" | tee -a "$W/log.txt"
  timeout 70 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=0.6 \
    --set run.steady_skip_start_s=0.2 --json "$W/profile_c.json" 2>&1 | log | grep -E "on cuda|_rebuild|_book|GPU busy"
  pack ;;
d)
  # the sliced-ELL pair list (list_lanes 32) against CSR (1), scatter and records passes, 1e6, one call
  for L in 1 32 1 32; do
    echo "WARPDEM_LIST_LANES=$L" | tee -a "$W/log.txt"
    WARPDEM_LIST_LANES=$L timeout 70 $B --dim 3 2 --n 1000000 --steps 200 --force-pass scatter records \
      --json "$W/bench_lanes_$L.json" 2>&1 | log | tail -5; pack
  done ;;
esac
