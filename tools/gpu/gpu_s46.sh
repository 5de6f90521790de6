#!/usr/bin/env bash
# Session 46's GPU parts (run from the repository root on the device machine, warp installed under /tmp/site).
# PART takes several parts, run in order:
#   PART=mr:   the force pass's register cap against the wave count (change 101): at 2D 1e5 (x 2) WARPDEM_WAVE_FIT 1
#              and 0 (the cap of 80: 24 warps an SM, 792 blocks of 128 on 132 SMs, so 1e5 rows are one wave; 176 B
#              of spills; against the default's 123 registers, 16 warps, 528 blocks: 1.48 waves); at 2e5 and 1e6,
#              where the rule picks no cap, WARPDEM_FORCES_MAXREG 80 and 0 (predicted to lose), interleaved (~2 min)
#   PART=mrq:  as mr, short: 2D 1e5 x 2 only (a call with little device time left)                       (~1.5 min)
#   PART=wft:  change 101's CUDA test (test_wave_fit.py: WARPDEM_WAVE_FIT=1 at 1e5 picks the cap of 80 on 132 SMs
#              and runs the same contacts within the atomics' noise; the measurement is PART=mr, the same kernels)
#                                                                                                      (~1 min)
#   other parts: tools/gpu/gpu_s45.sh (rb, rbr, rbt, ss, ssq, ssr, sst) and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
mr|mrq) # (1e5: the rule, change 101, which caps the plain pass; 2e5 and 1e6, where the rule says no: the cap on
    # every force kernel, to test that it loses there)
    C=("WARPDEM_WAVE_FIT 1 2 100000 1000 1" "WARPDEM_FORCES_MAXREG 80 2 200000 1000 1"
       "WARPDEM_WAVE_FIT 1 2 100000 1000 2" "WARPDEM_FORCES_MAXREG 80 2 1000000 400 1")
    [ "$P" = mrq ] && C=("WARPDEM_WAVE_FIT 1 2 100000 1000 1" "WARPDEM_WAVE_FIT 1 2 100000 1000 2")
    for c in "${C[@]}"; do
      set -- $c
      for e in $2 0; do
        env $1=$e timeout 150 python3 -m warpdem bench --device cuda:0 --dim $3 --n $4 --steps $5 \
          --json "$OUT/${TAG:?}_mr_$3_$4_${e}_$6.json" 2>&1 | grep -E "^ +[23] " \
          | sed "s/^/$1 $e round $6: /" | tee -a "$OUT/${TAG}_mr.txt"
      done
    done ;;
wft) timeout 300 python3 -m pytest -q -p no:cacheprovider tests/verification/test_wave_fit.py \
      tests/unit/test_wave_fit.py 2>&1 | tail -6 | tee -a "$OUT/${TAG:?}_$P.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s45.sh" ;;
esac; done
