#!/usr/bin/env bash
# Session 11 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md), on the
# defaults (3D CUDA: full pass, 32 lanes, 128-register cap; skin 0.4 d) with change 27 (the bench's
# forced rebuild tested on the device, so its deferred blocks stop where a run's do; --sync-every 0,
# as a run: 16 on CUDA):
#   PART=s:  change 27: bench one flag read per step (1) against a run's (0 = 16), side by side, best of 2
#            interleaved, 2D and 3D at 1e5 and 1e6; then the table rows 2D 1e7 and 3D 4e6 on both     (~4 min)
#            (QUICK_E=1: then the per-kernel profile on the new default and the CUDA tests of change 27)
#   PART=m:  change 26 (the pair search's memo) against searching twice (MEMO_WIDTH 0), interleaved,
#            bench 2D and 3D at 1e6; then the per-kernel profile on the new defaults                 (~3 min)
#   PART=e:  the CUDA tests of what changed (graph blocks with forced rebuilds, restart, force pass,
#            determinism, pair memo, bench)                                                        (~4 min)
#   PART=d:  the seed hopper to drained on the defaults                                              (~2 min)
#   PART=f:  tools/profile_run.py on the seed hopper (host time per rebuild, per flag read), warm start (~4 min)
# Every part is short so that a machine taken back loses one part; each packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s11_${PART}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s11_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/log_${PART}.txt" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
# the bench with the pair search's memo off (MEMO_WIDTH 0: the count pass and the fill pass both search)
W0='import sys; from warpdem.engine import Simulation as S; S.MEMO_WIDTH = dict.fromkeys(S.MEMO_WIDTH, 0); '\
'from warpdem.bench import main; sys.exit(main(sys.argv[1:]))'
case "${PART:?set PART to s, m, e, d or f}" in
s)
  echo "bench sync_every 1 and 0 (16), 1e5 1e6, best of 2" | tee -a "$W/log.txt"
  timeout 200 $B --dim 2 3 --n 100000 1000000 --steps 400 --sync-every 1 0 --repeat 2 \
    --json "$W/bench_sync.json" 2>&1 | log | tail -10; pack
  timeout 80 $B --dim 3 --n 4000000 --steps 100 --sync-every 1 0 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -3; pack
  timeout 90 $B --dim 2 --n 10000000 --steps 100 --sync-every 1 0 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -3
  pack
  if [ "${QUICK_E:-0}" = 1 ]; then  # (one call: the profile on the new default and the tests of change 27)
    timeout 80 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --json "$W/prof_s11.json" 2>&1 \
      | log | head -50; pack
    timeout 120 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda \
      tests/verification/test_graph_blocks.py tests/unit/test_bench.py > "$W/e_quick.txt" 2>&1
    tail -12 "$W/e_quick.txt" | tee -a "$W/log.txt"; pack
  fi ;;
m)
  for T in w0 new w0 new; do
    echo "memo $T: bench 1e6" | tee -a "$W/log.txt"
    J="$W/bench_c26_${T}_$(date +%s%N).json"
    if [ $T = w0 ]; then
      timeout 100 python3 -c "$W0" --device cuda:0 --dim 2 3 --n 1000000 --steps 400 --json "$J" 2>&1 | log | tail -3
    else
      timeout 100 $B --dim 2 3 --n 1000000 --steps 400 --json "$J" 2>&1 | log | tail -3
    fi; pack
  done
  timeout 100 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --json "$W/prof_s11.json" 2>&1 \
    | log | head -50; pack ;;
e)
  timeout 290 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_graph_blocks.py \
    tests/verification/test_restart.py tests/verification/test_force_pass.py tests/verification/test_cuda_determinism.py \
    tests/verification/test_pair_memo.py tests/unit/test_bench.py > "$W/e.txt" 2>&1
  tail -30 "$W/e.txt" | tee -a "$W/log.txt"; pack ;;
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
esac
