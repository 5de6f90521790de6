#!/usr/bin/env bash
# Session 15 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md):
#   PART=x:  CUDA tests of the queued blocks, the captured rebuild and the graph blocks with the deferred
#            rebuild's tail captured (WARPDEM_CAPTURE_TAIL=1), and the queued-block tests on the defaults
#            (change 41: the removed rows packed with the deferred rebuild's status)              (~3 min)
#   PART=s:  the seed hopper to drained for each of SEEDS (default "prev tail0 tail1"): prev = _prev/ (the
#            session-start tree), tailT = this tree with WARPDEM_CAPTURE_TAIL=T, mid = _mid/ (faaf74a: change 41
#            and the captured tail on, before the discharge sample's cuts), new = this tree          (~3 min)
#   PART=b:  the 2D bench (12k, 1e5, 1e6) and 3D (1e5, 1e6) for each of ROUNDS (default
#            "prev tail0 tail1 prev tail0 tail1")                                                      (~4 min)
#   PART=k:  the per-kernel GPU time of the bench step at 1e6, 2D and 3D, with the captures off (the
#            kernels one by one, as a graph hides them)                                               (~1 min)
#   PART=t:  the CUDA tests of this session's changes (queued blocks and block_dim, captured rebuilds and
#            blocks, the force passes, restarts, the arch measurement)                               (~4 min)
#   PART=r:  profile_run on the seed hopper (1 s of discharge): host calls and GPU busy time      (~1 min)
#   PART=d:  threads per block at 1e6 (2D and 3D bench) for each of BDS: bdN = this tree with WARPDEM_BLOCK_DIM=N
#   PART=n:  (next session) the pairs pass against scatter at 12k and 1e5, the CUDA warm start
#            (tools/bench_startup.py), the large rows 2D 1e7 and 3D 4e6                             (~4 min)
#   PART=c:  the seed hopper's host time under cProfile (1 s of discharge), WARPDEM_CAPTURE_TAIL=${TAIL:-1}
# _prev/ is made here by `git archive <commit> warpdem configs model | tar -x -C _prev`.
# Every part packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s15_${PART}; mkdir -p "$W"
pack() { tar czf "$OUT/s15_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/log_${PART}.txt" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
tree() { case "$1" in prev) echo "$PWD/_prev" ;; mid) echo "$PWD/_mid" ;; *) echo "$PWD" ;; esac; }
tailof() { case "$1" in tail0|prev) echo 0 ;; *) echo 1 ;; esac; }
bdof() { case "$1" in bd*) echo "${1#bd}" ;; *) echo 0 ;; esac; }  # bdN: this tree, N threads per block
seed() {  # seed hopper to drained: $1 = prev / tail0 / tail1
  local L=$1 T; T=$(tree "$1")
  ( cd "$T" && time WARPDEM_BLOCK_DIM=$(bdof "$L") WARPDEM_CAPTURE_TAIL=$(tailof "$L") PYTHONPATH=/tmp/site:$T timeout 200 python3 -m warpdem run \
      --device cuda:0 --quiet --out "$W/seed_$L" configs/hopper2d_seed.toml ) > "$W/seed_$L.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$L/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed $L', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), \
round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', f.get('particles_per_s'))" 2>&1 | tee -a "$W/log.txt"
  rm -rf "$W/seed_$L/frames" "$W/seed_$L"/*.mcap "$W/seed_$L"/*.rrd "$W/seed_$L"/*.png "$W/seed_$L"/*.csv 2>/dev/null
}
bench() {  # $1 = prev / tail0 / tail1, rest bench args
  local L=$1 T; T=$(tree "$1"); shift
  (cd "$T" && WARPDEM_BLOCK_DIM=$(bdof "$L") WARPDEM_CAPTURE_TAIL=$(tailof "$L") PYTHONPATH=/tmp/site:$T timeout 100 python3 -m warpdem bench \
     --device cuda:0 "$@")
}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
export PYTHONPATH=/tmp/site:$PWD
case "${PART:?set PART to x, s, b, k, c, t, r, d or n}" in
t)
  timeout 290 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_queued_blocks.py \
    tests/verification/test_rebuild_capture.py tests/verification/test_graph_blocks.py \
    tests/verification/test_force_pass.py tests/verification/test_restart.py tests/recording/test_arch.py \
    > "$W/t.txt" 2>&1
  tail -6 "$W/t.txt" | tee -a "$W/log.txt"; pack ;;
r)
  timeout 150 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 --json "$W/prof_run.json" \
    > "$W/prof_run.txt" 2>&1
  tail -40 "$W/prof_run.txt" | tee -a "$W/log.txt" | tail -30; pack ;;
x)
  WARPDEM_CAPTURE_TAIL=1 timeout 240 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda \
    tests/verification/test_queued_blocks.py tests/verification/test_rebuild_capture.py \
    tests/verification/test_graph_blocks.py > "$W/t_tail1.txt" 2>&1
  tail -6 "$W/t_tail1.txt" | tee -a "$W/log.txt"; pack
  timeout 120 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda \
    tests/verification/test_queued_blocks.py > "$W/t_tail0.txt" 2>&1
  tail -4 "$W/t_tail0.txt" | tee -a "$W/log.txt"; pack ;;
s)
  for C in ${SEEDS:-prev tail0 tail1}; do seed "$C"; pack; done ;;
b)
  for C in ${ROUNDS:-prev tail0 tail1 prev tail0 tail1}; do
    bench "$C" --dim 2 --n 12000 100000 1000000 --steps 400 --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 \
      | log | tail -4
    bench "$C" --dim 3 --n 100000 1000000 --steps 400 --json "$W/bench3_${C}_$(date +%s%N).json" 2>&1 | log | tail -3
    pack
  done ;;
k)
  WARPDEM_CAPTURE_REBUILD=0 WARPDEM_CAPTURE_BLOCKS=0 timeout 150 python3 tools/profile_step.py --dim 2 3 \
    --n 1000000 --steps 200 --json "$W/prof_step_nocap.json" 2>&1 | log | tail -50; pack ;;
c)
  WARPDEM_CAPTURE_TAIL=${TAIL:-1} timeout 150 python3 tools/profile_run.py --device cuda:0 --no-gpu-timer \
    --set run.discharge_max_s=1.0 --cprofile 60 --json "$W/prof_run_cprofile.json" > "$W/cprofile.txt" 2>&1
  tail -85 "$W/cprofile.txt" | tee -a "$W/log.txt" | tail -20
  WARPDEM_CAPTURE_TAIL=${TAIL:-1} timeout 150 python3 tools/profile_run.py --device cuda:0 \
    --set run.discharge_max_s=1.0 --json "$W/prof_run.json" > "$W/prof_run.txt" 2>&1
  tail -40 "$W/prof_run.txt" | tee -a "$W/log.txt" | tail -30; pack ;;
n)  # for the next session: the pairs pass at small N, the CUDA warm start, the large rows
  bench new --dim 2 --n 12000 100000 --steps 400 --force-pass scatter pairs --json "$W/bench2_pairs.json" 2>&1 \
    | log | tail -5; pack
  timeout 200 python3 tools/bench_startup.py --device cuda:0 --repeat 2 --json "$W/startup_cuda.json" 2>&1 | log | tail -4
  pack
  bench new --dim 2 --n 10000000 --steps 200 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -2; pack
  bench new --dim 3 --n 4000000 --steps 200 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -2; pack ;;
d)  # threads per block at 1e6: the large rows for each of BDS (default "bd256 bd128 bd512 bd256 bd128 bd512")
  for C in ${BDS:-bd256 bd128 bd512 bd256 bd128 bd512}; do
    bench "$C" --dim 2 --n 1000000 --steps 400 --json "$W/bench2_${C}_$(date +%s%N).json" 2>&1 | log | tail -1
    bench "$C" --dim 3 --n 1000000 --steps 400 --json "$W/bench3_${C}_$(date +%s%N).json" 2>&1 | log | tail -1
    pack
  done ;;
esac
