#!/usr/bin/env bash
# Session 44 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=db:   change 97 with its slots a 128-byte line each (session 44; in one line it lost 0.75x at 2D 1e6 on an
#              H200) against the test every step, WARPDEM_DISP_BOUND 1 and 0 interleaved: as tools/gpu_s43.sh
#              PART=db (2D 1e6 x 3, 1e5, 1e7, 3D 1e6, 4e6, the seed hopper with each)           (~2.5 min)
#   PART=db3:  the same, shorter (session 44's third machine: 2D 1e6 x 2, 1e5, 3D 1e6, the seed hopper)  (~1.5 min)
#   PART=dbt1: change 97's own CUDA tests (test_disp_bound.py)                                       (~1 min)
#   other parts: tools/gpu_s43.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
db3) for c in "2 1000000 400 1" "2 100000 1000 1" "2 1000000 400 2" "3 1000000 200 1"; do
      set -- $c
      for e in 1 0; do
        WARPDEM_DISP_BOUND=$e timeout 100 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
          --json "$OUT/${TAG:?}_db_$1_$2_${e}_$4.json" 2>&1 | grep -E "^ +[23] " \
          | sed "s/^/disp_bound $e round $4: /" | tee -a "$OUT/${TAG}_db.txt"
      done
    done
    source "$(dirname "$0")/gpu_parts.sh"; W=/tmp/${TAG}_seed; mkdir -p "$W"
    for e in 1 0; do seed "$W" "db$e" "" WARPDEM_DISP_BOUND=$e | tee -a "$OUT/${TAG}_db.txt"; done ;;
dbt1) timeout 300 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_disp_bound.py 2>&1 \
        | tail -6 | tee -a "$OUT/${TAG:?}_dbt1.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s43.sh" ;;
esac; done
