#!/usr/bin/env bash
# Session 45 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=rb:   change 99 (the fill pass's history lookup stops at the match) against the whole-row lookup,
#              WARPDEM_REMAP_BREAK 1 and 0 interleaved: 2D 1e6 x 3, 1e5, 1e7, 3D 1e6, the seed hopper   (~2.5 min)
#   PART=rbr:  change 99's rebuild: tools/time_rebuild.py on cuda:0 at 2D 1e6 and 3D 1e6, 1 and 0 (GPU time of
#              each kernel of a forced rebuild; on the CPU the fill pass went 0.85x in 2D, 0.73x in 3D)        (~1 min)
#   PART=rbt:  change 99's CUDA tests (test_remap_break.py: the same run to the bit, deterministic mode)      (~1 min)
#   PART=ss:   change 100 (the pair search's count pass its own kernel: 38-40 registers, not 56) against one
#              kernel, WARPDEM_SPLIT_SEARCH 1 and 0 interleaved: 2D 1e6 x 3, 1e5, 3D 1e6 (NOSEED=1: no seed hopper)
#                                                                                                      (~1.5 min)
#   PART=ssq:  as ss, short: 2D 1e6 x 2, 3D 1e6, no seed hopper (a call with little device time left)  (~1 min)
#   PART=ssr:  change 100's rebuild: tools/time_rebuild.py on cuda:0 at 2D 1e6 and 3D 1e6, 1 and 0       (~1 min)
#   PART=sst:  change 100's CUDA tests (test_split_search.py: the same run to the bit, deterministic mode)  (~1 min)
#   other parts: tools/gpu/gpu_s44.sh (db, db3, dbt1, dbp) and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
ss|ssq) NOSEED=1 PART=abv_$P bash "$(dirname "$0")/gpu_s44.sh" ;;
rb) PART=abv_rb bash "$(dirname "$0")/gpu_s44.sh" ;;
rbr|ssr) V=WARPDEM_REMAP_BREAK; [ "$P" = ssr ] && V=WARPDEM_SPLIT_SEARCH
    for e in 1 0; do
      env $V=$e timeout 150 python3 tools/time_rebuild.py --device cuda:0 --dim 2 3 --n 1000000 \
        --repeat 20 --json "$OUT/${TAG:?}_${P}_$e.json" 2>&1 | grep -vE "^Module|^Warp|^ +\"|Devices|Kernel cache" \
        | sed "s/^/$V $e: /" | tee -a "$OUT/${TAG}_$P.txt"
    done ;;
rbt|sst) F=test_remap_break; [ "$P" = sst ] && F=test_split_search
    timeout 300 python3 -m pytest -q -p no:cacheprovider -k cuda "tests/verification/$F.py" 2>&1 \
      | tail -6 | tee -a "$OUT/${TAG:?}_$P.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s44.sh" ;;
esac; done
