#!/usr/bin/env bash
# Session 47's GPU parts (run from the repository root on the device machine, warp installed under /tmp/site).
# PART takes several parts, run in order:
#   PART=lt:   change 102's tests on CUDA (the lane ops as loops over the lanes there, each op against numpy to
#              the bit; the lane pass's springs against the scatter pass's within float32 rounding)     (~1 min)
#   other parts: tools/gpu/gpu_s46.sh (mr, mrq, wft) and the scripts it hands on to (rb, rbr, rbt, ss, ssq, ssr, sst)
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
lt) timeout 300 python3 -m pytest -q -p no:cacheprovider tests/unit/test_lanes_ops.py tests/verification/test_lanes.py \
      2>&1 | tail -6 | tee -a "$OUT/${TAG:?}_$P.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s46.sh" ;;
esac; done
