#!/usr/bin/env bash
# Session 43 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=db:  change 97 (the displacement bound: integrate reads x_ref only where a row's bound passes skin/2)
#             against the test every step, WARPDEM_DISP_BOUND 1 and 0 interleaved: 2D 1e6 (400 steps, 3 rounds),
#             2D 1e5 (1,000), 2D 1e7 (200), 3D 1e6 (200), 3D 4e6 (200); then the seed hopper to drained with
#             each                                                                                       (~5 min)
#   PART=dbt: change 97's CUDA tests (test_disp_bound.py), then those of the restarts, the queued output and
#             blocks and the captured rebuilds with it on (WARPDEM_DISP_BOUND=1: opt-in until this has run) (~4 min)
#   PART=oa, fin, qt, rb, seed, ...: tools/gpu/gpu_s42.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
db) for c in "2 1000000 400 1" "2 1000000 400 2" "2 100000 1000 1" "2 1000000 400 3" "2 10000000 200 1" \
             "3 1000000 200 1" "3 4000000 200 1"; do
      set -- $c
      for e in 1 0; do
        WARPDEM_DISP_BOUND=$e timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
          --json "$OUT/${TAG:?}_db_$1_$2_${e}_$4.json" 2>&1 | grep -E "^ +[23] " \
          | sed "s/^/disp_bound $e round $4: /" | tee -a "$OUT/${TAG}_db.txt"
      done
    done
    source "$(dirname "$0")/gpu_parts.sh"; W=/tmp/${TAG}_seed; mkdir -p "$W"
    for e in 1 0; do seed "$W" "db$e" "" WARPDEM_DISP_BOUND=$e | tee -a "$OUT/${TAG}_db.txt"; done
    cp "$W"/seed_*_results.json "$OUT/" ;;
dbt) WARPDEM_DISP_BOUND=1 timeout 500 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_disp_bound.py \
       tests/verification/test_restart.py tests/verification/test_queued_output.py \
       tests/verification/test_queued_blocks.py tests/verification/test_rebuild_capture.py 2>&1 | tail -12 \
       | tee -a "$OUT/${TAG:?}_dbt.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s42.sh" ;;
esac; done
