#!/usr/bin/env bash
# Session 50's GPU parts (run from the repository root on the device machine, warp installed under /tmp/site).
# PART takes several parts, run in order:
#   PART=lt:  the lane tests on CUDA (tools/gpu/gpu_s47.sh's lt: the ops against numpy to the bit, the lane pass
#             against the scatter pass) and this session's check of the same loops on the CPU           (~1.5 min)
#   PART=q:   the issue's rows on the defaults (change 99 on, change 107's wall fill): 2D 1e6 x 2, 2D 1e5, 2D 1e7,
#             3D 1e6 (warpdem bench, a rebuild forced every 20 steps)                                  (~2.5 min)
#   PART=q1:  the two rows that decide issue 8's open GPU targets, for a short budget: 2D 1e6 and 2D 1e5     (~1 min)
#   other parts: tools/gpu/gpu_s47.sh (lt, wft, mr, sst, ss, rb, ...)
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
lt) PART=lt bash "$(dirname "$0")/gpu_s47.sh"
    timeout 200 python3 -m pytest -q -p no:cacheprovider tests/verification/test_lanes_loop.py 2>&1 | tail -3 \
      | tee -a "$OUT/${TAG:?}_lt.txt" ;;
q)  for c in "2 1000000 400 1" "2 100000 1000 1" "2 1000000 400 2" "2 10000000 200 1" "3 1000000 200 1"; do
      set -- $c
      timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
        --json "$OUT/${TAG:?}_q_$1_$2_$4.json" 2>&1 | grep -E "^ +[23] " | sed "s/^/round $4: /" \
        | tee -a "$OUT/${TAG}_q.txt"
    done ;;
q1) for c in "2 1000000 400" "2 100000 1000"; do
      set -- $c
      timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
        --json "$OUT/${TAG:?}_q1_$1_$2.json" 2>&1 | grep -E "^ +[23] " | tee -a "$OUT/${TAG}_q1.txt"
    done ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s47.sh" ;;
esac; done
