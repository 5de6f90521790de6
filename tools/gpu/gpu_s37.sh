#!/usr/bin/env bash
# Session 37 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Results go into $OUT as each part ends. PART takes several parts, run in order:
#   PART=c84:  the CUDA cases of change 84 (contacts cut by a leaving grain, booked), change 81 (the diagnostics'
#              reduction, the leaving particle) and change 83 (the status view), with the packed accumulators'
#              and the energy books' tests                                                        (~3 min)
#   PART=ab84: the 2D bench at 1e5 and 1e6, R (2) rounds interleaved, 400 steps, against the trees prepared in _ab/
#              by `python3 tools/ab_trees.py prepare 13a3ec4 8f7a93b` (before change 81; before changes 83-84)
#                                                                                                  (~4 min)
#   PART=ab84x: the same in 3D at 1e6 (the full pass, its registers capped), 200 steps            (~3 min)
#   PART=t, seed, books ...: the parts of tools/gpu/gpu_s35.sh, gpu_parts.sh
set -u
for P in ${PART:?set PART}; do case "$P" in
c84) source "$(dirname "$0")/gpu_parts.sh"; CT=300 cuda c84 "tests/verification/test_cut_contacts.py \
      tests/verification/test_reduce_diag.py tests/verification/test_engine_contracts.py \
      tests/verification/test_packed_acc.py tests/verification/test_feature_energy_books.py"
    cp "/tmp/${TAG:?}_c84/t_cuda.txt" "$OUT/${TAG}_c84_t_cuda.txt" ;;
ab84) timeout 500 python3 tools/ab_trees.py run --rounds "${R:-2}" --json "$OUT/${TAG:?}_ab84_2d.json" -- \
        --device cuda:0 --dim 2 --n 100000 1000000 --steps 400 2>&1 | tail -16 ;;
ab84x) timeout 400 python3 tools/ab_trees.py run --rounds "${R:-2}" --json "$OUT/${TAG:?}_ab84_3d.json" -- \
        --device cuda:0 --dim 3 --n 1000000 --steps 200 2>&1 | tail -10 ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s35.sh" ;;
esac; done
