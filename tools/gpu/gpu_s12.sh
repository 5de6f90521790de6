#!/usr/bin/env bash
# Session 12 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md):
#   PART=p:  where the seed hopper's host time goes: tools/profile_run.py under cProfile (1 s of
#            discharge), then tools/profile_step.py's host timers at 2D and 3D 1e6                      (~2 min)
#   PART=g:  the seed hopper to drained on the defaults (SEED_BASE=0: not), with captured blocks of 16 (numerics.graph_block = 16) and with
#            the skin at 0.6 d; the bench at 12k and 1e5 with graphs off and on                        (~4 min)
#   PART=t:  the CUDA tests of changes 29 and 30 (graph blocks, restart; engine contracts)            (~2 min)
#   PART=n:  the bench against the tree before this session (_prev/), interleaved, 12k and 1e5, 2D 1e6  (~3 min)
#            (_prev/: `git archive 9ac9636 warpdem configs model | tar -x -C _prev`, carried: it is ignored)
#            (ROUNDS, BIG_ROUNDS: the trees in order, default "prev new prev new", "prev new"; "" skips)
#   PART=s:  the seed hopper to drained: the tree before (skin 0.4 d), this tree at 0.4 d and as set (0.6 d) (~3 min)
#            (SEEDS: which of prev, new04, new, in order)
# Every part packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s12_${PART}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s12_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/log_${PART}.txt" 2>/dev/null; }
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
case "${PART:?set PART to p, g, t, n or s}" in
p)
  timeout 150 python3 tools/profile_run.py --device cuda:0 --no-gpu-timer --set run.discharge_max_s=1.0 --cprofile 60 \
    --json "$W/prof_run_cprofile.json" > "$W/cprofile.txt" 2>&1
  tail -85 "$W/cprofile.txt" | tee -a "$W/log.txt" | tail -20; pack
  timeout 100 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --json "$W/prof_step.json" 2>&1 \
    | log | tail -30; pack ;;
g)
  [ "${SEED_BASE:-1}" = 1 ] && { seed base; pack; }
  seed g16 --set numerics.graph_block=16; pack
  seed skin06 --set numerics.skin_fraction=0.6; pack
  for G in off on off on; do
    timeout 60 $B --dim 2 --n 12000 100000 --steps 400 --graphs $G --graph-block 16 \
      --json "$W/bench_graphs_${G}_$(date +%s%N).json" 2>&1 | log | tail -3
  done; pack ;;
t)
  # the CUDA tests of what changed: blocks ending at the predicted rebuild, the gauge's events read when due
  timeout 280 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_graph_blocks.py \
    tests/verification/test_restart.py tests/verification/test_engine_contracts.py > "$W/t.txt" 2>&1
  tail -12 "$W/t.txt" | tee -a "$W/log.txt"; pack ;;
n)
  # the bench, this session's tree against the one before it (_prev/: `git archive 9ac9636 warpdem | tar -x -C _prev`),
  # interleaved: 2D and 3D at 12k and 1e5 (host-bound: the empty steps after a forced rebuild), then 2D 1e6 once each
  for T in ${ROUNDS:-prev new prev new}; do
    D=$PWD; [ $T = prev ] && D=$PWD/_prev
    ( cd "$D" && PYTHONPATH=/tmp/site:$D timeout 90 python3 -m warpdem bench --device cuda:0 --dim 2 3 --n 12000 100000 \
      --steps 400 --json "$W/bench_small_${T}_$(date +%s%N).json" ) 2>&1 | log | tail -4; pack
  done
  for T in ${BIG_ROUNDS:-prev new}; do
    D=$PWD; [ $T = prev ] && D=$PWD/_prev
    ( cd "$D" && PYTHONPATH=/tmp/site:$D timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 \
      --steps 400 --json "$W/bench_1e6_${T}.json" ) 2>&1 | log | tail -2; pack
  done ;;
s)
  # the seed hopper to drained: the tree before this session (_prev/, its config: skin 0.4 d), this tree with
  # the skin at 0.4 d (the code's effect alone) and this tree as configured (skin 0.6 d); SEEDS: which, in order
  D0=$PWD
  for T in ${SEEDS:-prev new04 new}; do
    case $T in
      prev) cd "$D0/_prev"; export PYTHONPATH=/tmp/site:$D0/_prev; seed prev --set numerics.skin_fraction=0.4 ;;
      new04) cd "$D0"; export PYTHONPATH=/tmp/site:$D0; seed new04 --set numerics.skin_fraction=0.4 ;;
      new) cd "$D0"; export PYTHONPATH=/tmp/site:$D0; seed new ;;
    esac
    cd "$D0"; pack
  done ;;
esac
