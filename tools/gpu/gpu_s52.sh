#!/usr/bin/env bash
# Session 52's GPU parts (run from the repository root on the device machine, warp installed under /tmp/site).
# PART takes several parts, run in order:
#   PART=dr:  the drum scene on CUDA: `warpdem run configs/drum3d.toml` on its default device ("auto": cuda:0),
#             and the drum tests (tests/unit/test_drum_run.py on the CPU path, the CUDA cases of
#             tests/verification/test_rotating_drum.py)                                                (~1.5 min)
#   other parts: tools/gpu/gpu_s50.sh (lt, q, q1, and through it tools/gpu/gpu_s47.sh's wft, mr, sst, ss, rb, ...)
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
dr) timeout 150 python3 -m warpdem run configs/drum3d.toml --out "$OUT/${TAG:?}_drum" 2>&1 | tail -3 \
      | tee -a "$OUT/${TAG}_dr.txt"
    timeout 200 python3 -m pytest -q -p no:cacheprovider tests/unit/test_drum_run.py \
      tests/verification/test_rotating_drum.py -k "cuda or drum_run" 2>&1 | tail -3 | tee -a "$OUT/${TAG}_dr.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s50.sh" ;;
esac; done
