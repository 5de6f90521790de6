#!/usr/bin/env bash
# Session 16 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md):
#   PART=a:  tools/red_probe.py (scalar atomics against sm_90 vector reductions), the CUDA tests of change 44 (the force pass ticks in deferred blocks: graph blocks, queued
#            blocks), then the seed hopper to drained for each of SEEDS (default "tick1 tick0 tick1 tick0
#            tick1"; tickT = this tree with WARPDEM_TICK_IN_PASS=T; the first run compiles)         (~5 min)
#   PART=b:  the bench, 2D 12k and 1e5 for each of ROUNDS (default "tick0 tick1 tick0 tick1"), 2D 1e6 and 3D
#            1e5 and 1e6 for each of LARGE (default "tick0 tick1"), the pairs pass against scatter at 12k
#            and 1e5, then the CUDA warm start (tools/bench_startup.py) and the large rows 2D 1e7 and
#            3D 4e6 on the defaults                                                                   (~6 min)
#   PART=v:  issues 6 and 7: the EPSD rebuild test, the 1:10 packing and chatter tests, the engine contracts
#            and the CPU-CUDA agreement test on CUDA (tools/gpu/gpu_next.sh PART=tests, its first two)   (~4 min)
#   PART=p:  the packed accumulators (change 45): CUDA tests, the 2D bench at 12k, 1e5, 1e6 and the seed hopper
#            for each of ROUNDS / SEEDS (default "p1 p0 p1 p0"; pP = WARPDEM_PACKED_ACC=P)          (~5 min)
#   PART=q:  PART=p's least: the CUDA tests of test_packed_acc, the 2D bench at 12k and 1e6, p1 p0 p1 p0, and
#            3D at 1e6, the scatter pass packed or not against the full pass                        (~3 min)
#   PART=r:  profile_run on the seed hopper (1 s of discharge): host calls and GPU busy time      (~1 min)
# Every part packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s16_${PART}; mkdir -p "$W"
pack() { tar czf "$OUT/s16_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/log_${PART}.txt" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
tickof() { case "$1" in tick0) echo 0 ;; *) echo 1 ;; esac; }
seed() {  # seed hopper to drained: $1 = tick0 / tick1
  local L=$1
  ( time WARPDEM_TICK_IN_PASS=$(tickof "$L") timeout 200 python3 -m warpdem run \
      --device cuda:0 --quiet --out "$W/seed_$L" configs/hopper2d_seed.toml ) > "$W/seed_${L}_$(date +%s).txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$L/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed $L', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), \
round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', f.get('particles_per_s'))" 2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed_$L/frames" "$W/seed_$L"/*.mcap "$W/seed_$L"/*.rrd "$W/seed_$L"/*.png "$W/seed_$L"/*.csv 2>/dev/null
}
bench() {  # $1 = tick0 / tick1, rest bench args
  local L=$1; shift
  WARPDEM_TICK_IN_PASS=$(tickof "$L") timeout 100 python3 -m warpdem bench --device cuda:0 "$@"
}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
export PYTHONPATH=/tmp/site:$PWD
case "${PART:?set PART to a, b, v, p, q or r}" in
a)
  timeout 60 python3 tools/red_probe.py --device cuda:0 --json "$W/red_probe.json" 2>&1 | log | tail -7; pack
  timeout 200 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_graph_blocks.py \
    tests/verification/test_queued_blocks.py > "$W/t.txt" 2>&1
  tail -6 "$W/t.txt" | tee -a "$W/log.txt"; pack
  for C in ${SEEDS:-tick1 tick0 tick1 tick0 tick1}; do seed "$C"; pack; done ;;
b)
  for C in ${ROUNDS:-tick0 tick1 tick0 tick1}; do
    bench "$C" --dim 2 --n 12000 100000 --steps 400 --json "$W/bench2s_${C}_$(date +%s%N).json" 2>&1 | log | tail -3
  done
  for C in ${LARGE:-tick0 tick1}; do
    bench "$C" --dim 2 --n 1000000 --steps 400 --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 | log | tail -2
    bench "$C" --dim 3 --n 100000 1000000 --steps 400 --json "$W/bench3_${C}_$(date +%s%N).json" 2>&1 | log | tail -3
    pack
  done
  bench tick1 --dim 2 --n 12000 100000 --steps 400 --force-pass scatter pairs --json "$W/bench2_pairs.json" 2>&1 \
    | log | tail -5; pack
  timeout 150 python3 tools/bench_startup.py --device cuda:0 --repeat 2 --json "$W/startup_cuda.json" 2>&1 | log | tail -4
  pack
  bench tick1 --dim 2 --n 10000000 --steps 200 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -2; pack
  bench tick1 --dim 3 --n 4000000 --steps 200 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -2; pack ;;
v)  # issues 6 and 7: the CUDA tests their sessions could not run (tools/gpu/gpu_next.sh PART=tests, first two)
  timeout 280 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -rf -k cuda \
    "tests/verification/test_rolling_resistance.py::test_epsd_rolling_springs_survive_rebuilds_and_books_close" \
    tests/stability/test_stability_polydisperse.py tests/stability/test_stability_chatter.py \
    tests/verification/test_engine_contracts.py > "$W/v.txt" 2>&1
  tail -8 "$W/v.txt" | tee -a "$W/log.txt"; pack
  timeout 90 python3 -m pytest -q -p no:cacheprovider -rs -rf tests/stability/test_stability_devices.py > "$W/v_devices.txt" 2>&1
  tail -6 "$W/v_devices.txt" | tee -a "$W/log.txt"; pack ;;
p)  # the packed accumulators (WARPDEM_PACKED_ACC=P: pP): CUDA tests, the 2D bench, the seed hopper
  timeout 150 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    tests/verification/test_force_pass.py > "$W/t_packed.txt" 2>&1
  tail -6 "$W/t_packed.txt" | tee -a "$W/log.txt"; pack
  for C in ${ROUNDS:-p1 p0 p1 p0}; do
    WARPDEM_PACKED_ACC=${C#p} timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 --n 12000 100000 1000000 \
      --steps 400 --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 | log | tail -3
  done
  pack
  for C in ${SEEDS:-p1 p0 p1 p0}; do
    ( time WARPDEM_PACKED_ACC=${C#p} timeout 200 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed_$C" \
      configs/hopper2d_seed.toml ) > "$W/seed_${C}_$(date +%s).txt" 2>&1
    python3 -c "import json; d=json.load(open('$W/seed_$C/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed $C', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), \
round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', f.get('particles_per_s'), d.get('energy', {}).get('residual_relative'))" 2>&1 | tee -a "$W/log.txt"
    rm -rf "$W/seed_$C/frames" "$W/seed_$C"/*.mcap "$W/seed_$C"/*.rrd "$W/seed_$C"/*.png "$W/seed_$C"/*.csv 2>/dev/null
    pack
  done ;;
q)  # the packed accumulators, the least: CUDA tests of test_packed_acc, the 2D bench at 12k and 1e6 (p1 p0 p1 p0)
  timeout 60 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    > "$W/t_packed.txt" 2>&1
  tail -4 "$W/t_packed.txt" | tee -a "$W/log.txt"; pack
  for C in p1 p0 p1 p0; do
    WARPDEM_PACKED_ACC=${C#p} timeout 40 python3 -m warpdem bench --device cuda:0 --dim 2 --n 12000 1000000 \
      --steps 400 --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 | log | tail -2; pack
  done
  for C in p1 p0; do  # 3D: the scatter pass packed or not, against the full pass (the CUDA default)
    WARPDEM_PACKED_ACC=${C#p} timeout 60 python3 -m warpdem bench --device cuda:0 --dim 3 --n 1000000 --steps 400 \
      --force-pass scatter full --json "$W/bench3_${C}_$(date +%s%N).json" 2>&1 | log | tail -2; pack
  done ;;
r)
  timeout 150 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 --json "$W/prof_run.json" \
    > "$W/prof_run.txt" 2>&1
  tail -40 "$W/prof_run.txt" | tee -a "$W/log.txt" | tail -30; pack ;;
esac
