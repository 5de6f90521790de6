#!/usr/bin/env bash
# Session 17 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md):
#   PART=q:  tools/gpu/gpu_s16.sh PART=q (packed accumulators: CUDA tests, 2D bench 12k/1e6 p1 p0 p1 p0, 3D 1e6
#            scatter packed or not against full), then tools/profile_step.py per kernel at 2D 1e6 and 3D 1e6
#            with WARPDEM_PACKED_ACC 1 and 0, the CUDA warm start under cProfile, seed hopper p1 p0               (~7 min)
#   PART=all: the CUDA tests of the packed records with the new default (test_packed_acc, graph and queued
#            blocks), then PART=ab                                                                    (~4 min)
#   PART=next: for the next session, each step packed into $OUT as it ends (calls may be cut short): the CUDA
#            tests of the packed records, then PART=ab at 1e6, then PART=t                             (~6 min)
#   PART=t:  the closing table on the defaults (env as given, e.g. WARPDEM_PACKED_ACC): the bench 2D 1e5, 1e6, 1e7
#            and 3D 1e5, 1e6, 4e6 (200 steps, books on), the pairs pass against scatter at 12k and 1e5 (small N:
#            a thread per pair), then (STARTUP=1) the CUDA start of the CI scene                     (~4 min)
#   PART=ab: tools/ab_trees.py run over the trees prepared here before the call (untracked, so they travel:
#            python3 tools/ab_trees.py prepare 540c345 ...) and this one, the 2D bench at AB_N (default 1e5 1e6)
#            with WARPDEM_PACKED_ACC=0, ROUNDS rounds (default 2); then this tree packed. (Session 17's A/B ran
#            an earlier form of this part, with trees in _ab/A and _ab/B: see git history.)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
case "${PART:?set PART}" in
q)
  OUT=$OUT PART=q bash tools/gpu/gpu_s16.sh
  W=/tmp/s17_q; mkdir -p "$W"
  for C in p1 p0; do
    WARPDEM_PACKED_ACC=${C#p} timeout 120 python3 tools/profile_step.py --device cuda:0 --dim 2 3 --n 100000 1000000 \
      --steps 200 --force-pass scatter --json "$W/prof_${C}.json" > "$W/prof_${C}.txt" 2>&1
    grep -v "^Module" "$W/prof_${C}.txt" | tail -30
  done
  tar czf "$OUT/s17_q.tgz" -C "$W" .
  timeout 120 python3 tools/bench_startup.py --device cuda:0 --repeat 1 --json "$W/startup_cuda.json" \
    --profile "$W/startup_cuda_prof.txt" 2>&1 | grep -v "^Module" | tail -5
  # the wheel goes in with pip --no-compile (../shared/gpu): the warm start again with warp's bytecode compiled
  timeout 60 python3 -m compileall -q /tmp/site/warp > /dev/null 2>&1
  timeout 120 python3 tools/bench_startup.py --device cuda:0 --repeat 1 --json "$W/startup_cuda_pyc.json" 2>&1 \
    | grep -v "^Module" | tail -4
  head -60 "$W/startup_cuda_prof.txt"
  tar czf "$OUT/s17_q.tgz" -C "$W" .
  for C in p1 p0; do  # the seed hopper to drained (12,000 discs, 2D scatter pass)
    WARPDEM_PACKED_ACC=${C#p} timeout 100 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed_$C" \
      configs/hopper2d_seed.toml > "$W/seed_$C.txt" 2>&1
    python3 -c "import json; d=json.load(open('$W/seed_$C/results.json')); f=d['flow_rate'] or {}; \
print('seed $C', d['status'], d['steps'], round(d['wall_s'], 1), round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', \
f.get('particles_per_s'), d.get('energy', {}).get('residual_relative'))"
    rm -rf "$W/seed_$C/frames" "$W/seed_$C"/*.mcap "$W/seed_$C"/*.rrd "$W/seed_$C"/*.png 2>/dev/null
  done
  tar czf "$OUT/s17_q.tgz" -C "$W" . ;;
all)
  W=/tmp/s17_all; mkdir -p "$W"
  timeout 150 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    tests/verification/test_graph_blocks.py tests/verification/test_queued_blocks.py > "$W/t_all.txt" 2>&1
  tail -6 "$W/t_all.txt"; tar czf "$OUT/s17_all.tgz" -C "$W" .
  [ -n "${NO_AB:-}" ] || PART=ab bash tools/gpu/gpu_s17.sh ;;
next)
  W=/tmp/s17_next; mkdir -p "$W"
  timeout 90 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    > "$W/t_packed.txt" 2>&1
  tail -4 "$W/t_packed.txt"; tar czf "$OUT/s17_next.tgz" -C "$W" .
  AB_N=1000000 PART=ab bash tools/gpu/gpu_s17.sh; PART=t bash tools/gpu/gpu_s17.sh ;;
ab)
  W=/tmp/s17_ab; mkdir -p "$W"
  timeout 400 python3 tools/ab_trees.py run --rounds "${ROUNDS:-2}" --env WARPDEM_PACKED_ACC=0 --json "$W/ab.json" \
    -- --device cuda:0 --dim 2 --n ${AB_N:-100000 1000000} --steps 400 2>&1 | grep -v "^Module" | tail -8
  tar czf "$OUT/s17_ab.tgz" -C "$W" .
  WARPDEM_PACKED_ACC=1 timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 --n ${AB_N:-100000 1000000} --steps 400 \
    --json "$W/bench2_packed.json" 2>&1 | grep -v "^Module" | tail -2 | sed "s/^/packed /"
  tar czf "$OUT/s17_ab.tgz" -C "$W" . ;;
t)
  W=/tmp/s17_t; mkdir -p "$W"
  timeout 200 python3 -m warpdem bench --device cuda:0 --dim 2 --n 100000 1000000 10000000 --steps 200 \
    --json "$W/bench2.json" 2>&1 | grep -v "^Module" | tail -4; tar czf "$OUT/s17_t.tgz" -C "$W" .
  timeout 200 python3 -m warpdem bench --device cuda:0 --dim 3 --n 100000 1000000 4000000 --steps 200 \
    --json "$W/bench3.json" 2>&1 | grep -v "^Module" | tail -4; tar czf "$OUT/s17_t.tgz" -C "$W" .
  timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 --n 12000 100000 --steps 400 --force-pass scatter pairs \
    --json "$W/bench2_pairs.json" 2>&1 | grep -v "^Module" | tail -5; tar czf "$OUT/s17_t.tgz" -C "$W" .
  [ -n "${STARTUP:-}" ] && timeout 150 python3 tools/bench_startup.py --device cuda:0 --repeat 2 \
    --json "$W/startup_cuda.json" 2>&1 | grep -v "^Module" | tail -4
  tar czf "$OUT/s17_t.tgz" -C "$W" . ;;
esac
