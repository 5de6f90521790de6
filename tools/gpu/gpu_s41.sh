#!/usr/bin/env bash
# Session 41 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=rb:  where a forced rebuild's cost goes on the bench's default schedule (session 40's p5 profiled the
#             opt-in graphs=on path, not the default): tools/time_rebuild.py --device cuda:0 (GPU time of the
#             rebuild by kernel, eager, and whole as the bench runs it) at 2D 1e5 and 1e6; the bench at 2D 1e6
#             with a rebuild forced every 20, 10 and 0 steps, two rounds interleaved (the wall cost per rebuild);
#             tools/profile_step.py on the default schedule at 1e5 (1,000 steps) and 1e6 (400)        (~3 min)
#   PART=cs:  change 90, the counting sort by cell, against CUB's radix sort: its CUDA tests (test_cell_sort.py,
#             test_rebuild_capture.py), then the bench with WARPDEM_CELL_SORT count and radix interleaved: 2D 1e6
#             (400 steps, 2 rounds), 2D 1e5 (1,000 steps), 2D 1e7 (200), 3D 1e6 (200); then time_rebuild at
#             2D 1e6 with the counting sort                                                            (~5 min)
#   PART=idle: where the H100's idle ~6 % at 2D 1e6 goes: tools/profile_step.py on the default schedule at 1e6
#             (400 steps), then the bench at 1e6 with diagnostics every 100 and every 400 steps, two rounds
#             interleaved, and without forced rebuilds                                                  (~2 min)
#   PART=t, ps, p5, q, seed, rest, c1, ...: the parts of tools/gpu/gpu_s40.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
rb) timeout 240 python3 tools/time_rebuild.py --device cuda:0 --dim 2 --n 100000 1000000 --repeat 20 \
      --json "$OUT/${TAG:?}_rb_gpu.json" 2>&1 | grep -v "^Module" | tee -a "$OUT/${TAG}_rb.txt"
    for r in 1 2; do for e in 20 10 0; do
      timeout 120 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 --rebuild-every $e \
        --json "$OUT/${TAG}_rb_bench_${e}_$r.json" 2>&1 | grep -E "^ +2 " \
        | sed "s/^/rebuild every $e round $r: /" | tee -a "$OUT/${TAG}_rb.txt"
    done; done
    for c in "100000 1000" "1000000 400"; do
      set -- $c
      timeout 150 python3 tools/profile_step.py --dim 2 --n $1 --device cuda:0 --steps $2 --rebuild-every 20 \
        --json "$OUT/${TAG}_rb_prof_$1.json" 2>&1 | grep -v "^Module" > "$OUT/${TAG}_rb_prof_$1.txt"
      head -24 "$OUT/${TAG}_rb_prof_$1.txt"
    done ;;
cs) timeout 240 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_cell_sort.py \
      tests/verification/test_rebuild_capture.py 2>&1 | tail -4 | tee -a "$OUT/${TAG:?}_cs.txt"
    for c in "2 1000000 400 1" "2 1000000 400 2" "2 100000 1000 1" "2 10000000 200 1" "3 1000000 200 1"; do
      set -- $c
      for m in count radix; do
        WARPDEM_CELL_SORT=$m timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
          --json "$OUT/${TAG}_cs_$1_$2_${m}_$4.json" 2>&1 | grep -E "^ +[23] " \
          | sed "s/^/$m round $4: /" | tee -a "$OUT/${TAG}_cs.txt"
      done
    done
    WARPDEM_CELL_SORT=count timeout 120 python3 tools/time_rebuild.py --device cuda:0 --dim 2 --n 1000000 \
      --repeat 20 --json "$OUT/${TAG}_cs_rb.json" 2>&1 | grep -v "^Module" | tee -a "$OUT/${TAG}_cs.txt" ;;
idle) timeout 100 python3 tools/profile_step.py --dim 2 --n 1000000 --device cuda:0 --steps 400 --rebuild-every 20 \
      --json "$OUT/${TAG:?}_idle_prof.json" 2>&1 | grep -v "^Module" | head -16 | tee "$OUT/${TAG}_idle.txt"
    for r in 1 2; do for o in 100 400; do
      timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 --output-every $o 2>&1 \
        | grep -E "^ +2 " | sed "s/^/output every $o round $r: /" | tee -a "$OUT/${TAG}_idle.txt"
    done; done
    timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 --rebuild-every 0 2>&1 \
      | grep -E "^ +2 " | sed "s/^/no forced rebuilds: /" | tee -a "$OUT/${TAG}_idle.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s40.sh" ;;
esac; done
