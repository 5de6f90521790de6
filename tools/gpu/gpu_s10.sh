#!/usr/bin/env bash
# Session 10 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md), all on the
# defaults of session 9 (3D CUDA: full pass, 32 lanes, 128-register cap; skin 0.4 d):
#   PART=a:  per-kernel profile of the bench step (2D and 3D, 1e6), then the bench's scaling rows:
#            2D 1e5 1e6 1e7, 3D 1e5 1e6 4e6                                                          (~4 min)
#   PART=e:  the CUDA graph-block, restart, force-pass and determinism tests with tracebacks         (~4 min)
#   PART=d:  the seed hopper to drained on the defaults                                              (~2 min)
#   PART=f:  tools/profile_run.py on the seed hopper (host time per rebuild, per step), warm start    (~4 min)
#   PART=h:  the bench's host sync per step: sync_every 1 against 16 (the run's CUDA default), 2D and 3D at
#            1e5 and 1e6, this tree against _prev/ (carried: the tree before change 25), and the
#            per-kernel profile at 16                                                               (~4 min)
#   PART=m:  change 26 (the pair search's memo) against the tree before it: _prev/ must hold commit b4643f7
#            (git archive b4643f7 warpdem tools model configs pyproject.toml | tar -x -C _prev; carry it):
#            bench 2D and 3D at 1e6, interleaved, and the per-kernel profile (the searches)          (~3 min)
#   PART=g:  change 24 A/B (WARPDEM_FULL_HOIST=0/1): bench 3D 1e6 and the force floor's full-pass rows
# Every part is short so that a machine taken back loses one part; each packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s10_${PART}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s10_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:?set PART to a, d, e, f, g, h or m}" in
a)
  echo "profile_step 2D, 3D 1e6 (defaults)" | tee -a "$W/log.txt"
  timeout 100 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --json "$W/prof_1e6.json" 2>&1 \
    | log | head -70; pack
  echo "bench 2D 3D at 1e5, 1e6 (defaults)" | tee -a "$W/log.txt"
  timeout 70 $B --dim 2 3 --n 100000 1000000 --steps 400 --json "$W/bench_1e5_1e6.json" 2>&1 | log | tail -6; pack
  timeout 70 $B --dim 3 --n 4000000 --steps 100 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -2; pack
  timeout 80 $B --dim 2 --n 10000000 --steps 100 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -2; pack ;;
e)
  # (and change 25's users: the deferred and captured blocks, the restarts)
  timeout 280 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_graph_blocks.py \
    tests/verification/test_restart.py tests/verification/test_force_pass.py tests/verification/test_cuda_determinism.py \
    > "$W/e.txt" 2>&1; tail -30 "$W/e.txt" | tee -a "$W/log.txt"; pack ;;
d)
  echo "seed hopper to drained, defaults" | tee -a "$W/log.txt"
  ( time timeout 220 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed" ) > "$W/seed.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), f.get('particles_per_s'))" \
    2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed/frames" "$W/seed"/*.mcap "$W/seed"/*.rrd "$W/seed"/*.png "$W/seed"/*.csv 2>/dev/null; pack ;;
f)
  timeout 200 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 \
    --json "$W/prof_run.json" 2>&1 | log | tail -25; pack
  timeout 120 python3 tools/bench_startup.py --device cuda:0 --repeat 3 --json "$W/startup.json" 2>&1 | log | tail -4
  pack ;;
h)
  # the flag read: sync_every 1 against 16 (this tree), and change 25 (the step's status in one copy)
  # against the tree before it (_prev/, carried) at one read per step, interleaved
  echo "bench sync_every 1 and 16, 1e5 1e6" | tee -a "$W/log.txt"
  timeout 150 $B --dim 2 3 --n 100000 1000000 --steps 400 --sync-every 1 16 --json "$W/bench_sync.json" 2>&1 \
    | log | tail -9; pack
  for T in prev new prev new; do
    R=$PWD; [ $T = prev ] && R=$PWD/_prev
    echo "tree $T: bench 1e6, sync_every 1" | tee -a "$W/log.txt"
    ( cd $R && PYTHONPATH=/tmp/site:$R timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 3 \
        --n 1000000 --steps 400 --sync-every 1 --json "$W/bench_c25_$T.json" ) 2>&1 | log | tail -3
    mv "$W/bench_c25_$T.json" "$W/bench_c25_${T}_$(date +%s%N).json"; pack
  done
  echo "profile_step 2D, 3D 1e6, sync_every 16" | tee -a "$W/log.txt"
  timeout 100 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --sync-every 16 \
    --json "$W/prof_sync16.json" 2>&1 | log | head -50; pack ;;
m)
  for T in prev new prev new; do
    R=$PWD; [ $T = prev ] && R=$PWD/_prev
    echo "tree $T: bench 1e6" | tee -a "$W/log.txt"
    ( cd $R && PYTHONPATH=/tmp/site:$R timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 3 \
        --n 1000000 --steps 400 --json "$W/bench_c26_${T}_$(date +%s%N).json" ) 2>&1 | log | tail -3; pack
  done
  timeout 100 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --json "$W/prof_c26.json" 2>&1 \
    | log | head -50; pack ;;
g)
  # change 24 (the partner's state read once per pair): the full pass before (0) and after (1), scatter beside
  echo "WARPDEM_FULL_HOIST=1: bench 1e6, full and scatter, 3D and 2D" | tee -a "$W/log.txt"
  WARPDEM_FULL_HOIST=1 timeout 120 $B --dim 3 2 --n 1000000 --steps 200 --force-pass full scatter \
    --json "$W/bench_h1.json" 2>&1 | log | tail -5; pack
  echo "WARPDEM_FULL_HOIST=0: bench 1e6, full, 3D and 2D" | tee -a "$W/log.txt"
  WARPDEM_FULL_HOIST=0 timeout 90 $B --dim 3 2 --n 1000000 --steps 200 --force-pass full \
    --json "$W/bench_h0.json" 2>&1 | log | tail -3; pack
  for H in 1 0; do
    echo "WARPDEM_FULL_HOIST=$H: force floor, full pass 3D 1e6" | tee -a "$W/log.txt"
    WARPDEM_FULL_HOIST=$H timeout 100 python3 tools/force_floor.py --device cuda:0 --dim 3 --n 1000000 --reps 20 \
      --only full_ell_books "full pass, sliced list 32" --json "$W/floor_h$H.json" 2>&1 | log | tail -4; pack
  done ;;
esac
