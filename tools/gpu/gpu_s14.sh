#!/usr/bin/env bash
# Session 14 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md):
#   PART=p:  where the time goes on the current tree: the seed hopper's host time under cProfile (1 s of
#            discharge) and the per-kernel GPU time of the bench step, 2D and 3D at 1e6          (~3 min)
#   PART=s:  the seed hopper to drained, this tree against _prev/ (the session-start tree), interleaved
#            (SEEDS, default "new prev")                                                            (~3 min)
#   PART=b:  the bench, this tree against _prev/ interleaved: 2D 12k, 1e5, 1e6 and 3D 1e5, 1e6 (ROUNDS)
#   PART=t:  the CUDA tests of the step's and the rebuild's paths                                    (~3 min)
#   PART=l:  the large rows on the defaults: 2D 1e7, 3D 4e6                                            (~2 min)
#   PART=x:  change 40 (the deferred rebuild's tail captured, off by default): the queued blocks' and the
#            captured rebuild's CUDA tests with WARPDEM_CAPTURE_TAIL=1, then the seed hopper with it off
#            and on (TAILS, default "0 1"), and the 2D bench with it off / on interleaved twice         (~6 min)
# _prev/ is made here by `git archive <commit> warpdem configs model | tar -x -C _prev`.
# Every part packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s14_${PART}; mkdir -p "$W"
pack() { tar czf "$OUT/s14_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/log_${PART}.txt" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
tree() { [ "$1" = prev ] && echo "$PWD/_prev" || echo "$PWD"; }
seed() {  # seed hopper to drained: $1 tree (new / prev)
  local L=$1 T; T=$(tree "$1")
  ( cd "$T" && time PYTHONPATH=/tmp/site:$T timeout 200 python3 -m warpdem run --device cuda:0 --quiet \
      --out "$W/seed_$L" configs/hopper2d_seed.toml ) > "$W/seed_$L.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$L/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed $L', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), f.get('particles_per_s'))" \
    2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed_$L/frames" "$W/seed_$L"/*.mcap "$W/seed_$L"/*.rrd "$W/seed_$L"/*.png "$W/seed_$L"/*.csv 2>/dev/null
}
bench() {  # $1 tree, rest bench args
  local T; T=$(tree "$1"); shift
  (cd "$T" && PYTHONPATH=/tmp/site:$T timeout 100 python3 -m warpdem bench --device cuda:0 "$@")
}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
export PYTHONPATH=/tmp/site:$PWD
case "${PART:?set PART to p, s, b, t, l or x}" in
p)
  timeout 150 python3 tools/profile_run.py --device cuda:0 --no-gpu-timer --set run.discharge_max_s=1.0 --cprofile 70 \
    --json "$W/prof_run_cprofile.json" > "$W/cprofile.txt" 2>&1
  tail -95 "$W/cprofile.txt" | tee -a "$W/log.txt" | tail -20; pack
  timeout 150 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 \
    --json "$W/prof_run.json" > "$W/prof_run.txt" 2>&1
  tail -40 "$W/prof_run.txt" | tee -a "$W/log.txt" | tail -8; pack
  timeout 120 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --json "$W/prof_step.json" 2>&1 \
    | log | tail -40; pack ;;
s)
  for C in ${SEEDS:-new prev}; do seed "$C"; pack; done ;;
b)
  for C in ${ROUNDS:-prev new prev new}; do
    bench "$C" --dim 2 --n 12000 100000 1000000 --steps 400 --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 \
      | log | tail -4
    bench "$C" --dim 3 --n 100000 1000000 --steps 400 --json "$W/bench3_${C}_$(date +%s%N).json" 2>&1 | log | tail -3
    pack
  done ;;
t)
  timeout 290 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_graph_blocks.py \
    tests/verification/test_restart.py tests/verification/test_engine_contracts.py tests/verification/test_force_pass.py \
    tests/verification/test_reinjection.py tests/verification/test_pair_memo.py tests/verification/test_rebuild_capture.py \
    tests/verification/test_queued_blocks.py \
    tests/unit > "$W/t.txt" 2>&1
  tail -15 "$W/t.txt" | tee -a "$W/log.txt"; pack ;;
l)
  bench new --dim 2 --n 10000000 --steps 200 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -2; pack
  bench new --dim 3 --n 4000000 --steps 200 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -2; pack ;;
x)
  WARPDEM_CAPTURE_TAIL=1 timeout 200 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda \
    tests/verification/test_queued_blocks.py tests/verification/test_rebuild_capture.py \
    tests/verification/test_graph_blocks.py > "$W/t.txt" 2>&1
  tail -6 "$W/t.txt" | tee -a "$W/log.txt"; pack
  for T in ${TAILS:-0 1}; do WARPDEM_CAPTURE_TAIL=$T seed "tail$T"; pack; done
  for T in 0 1 0 1; do WARPDEM_CAPTURE_TAIL=$T bench new --dim 2 --n 12000 100000 1000000 --steps 400 \
    --json "$W/bench2_tail${T}_$(date +%s%N).json" 2>&1 | log | tail -3; pack; done ;;
esac
