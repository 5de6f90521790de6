#!/usr/bin/env bash
# Session 46's GPU parts (run from the repository root on the device machine, warp installed under /tmp/site).
# PART takes several parts, run in order:
#   PART=mr:   the force pass's register cap against the wave count at 1e5 discs: WARPDEM_FORCES_MAXREG 80 (24 warps
#              an SM: 792 blocks of 128 resident on 132 SMs, so 1e5 rows are one wave; 176 B of spills) against the
#              default (123 registers, 16 warps: 528 blocks, 1.48 waves), interleaved: 2D 1e5 x 2, 2D 2e5, 2D 1e6 (~2 min)
#   PART=mrq:  as mr, short: 2D 1e5 x 2 only (a call with little device time left)                       (~1.5 min)
#   other parts: tools/gpu_s45.sh (rb, rbr, rbt, ss, ssq, ssr, sst) and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
mr|mrq) C=("2 100000 1000 1" "2 200000 1000 1" "2 100000 1000 2" "2 1000000 400 1")
    [ "$P" = mrq ] && C=("2 100000 1000 1" "2 100000 1000 2")
    for c in "${C[@]}"; do
      set -- $c
      for e in 80 0; do
        WARPDEM_FORCES_MAXREG=$e timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
          --json "$OUT/${TAG:?}_mr_$1_$2_${e}_$4.json" 2>&1 | grep -E "^ +[23] " \
          | sed "s/^/maxreg $e round $4: /" | tee -a "$OUT/${TAG}_mr.txt"
      done
    done ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s45.sh" ;;
esac; done
