#!/usr/bin/env bash
# Session 35 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Results go into $OUT as each part ends. PART takes several parts, run in order:
#   PART=ab80:  change 80's cost and change 81 in the 2D bench: the trees prepared in _ab/ by
#               `python3 tools/ab_trees.py prepare 13a3ec4 f0b3e74` (the tree before change 81, change 79's tree)
#               against this one, 2D at 1e5 and 1e6, R (2) rounds interleaved, 400 steps               (~4 min)
#   PART=ab80x: the same over 2D 1e7, 200 steps, 2 rounds                                             (~5 min)
#   PART=c81:   change 81's CUDA tests (the diagnostics' reduction, the leaving particle) and the pair lists'
#               (change 75)                                                                        (~2-3 min)
#   PART=mini:  on a short lease: test_reduce_diag.py's CUDA cases, then 2D 1e6 over 400 steps against _ab/ (2 rounds)
#   PART=c75s etc.: the parts of tools/gpu/gpu_s27.sh
set -u
for P in ${PART:?set PART}; do case "$P" in
ab80) timeout 500 python3 tools/ab_trees.py run --rounds "${R:-2}" --json "$OUT/${TAG:?}_ab80_2d.json" -- \
        --device cuda:0 --dim 2 --n 100000 1000000 --steps 400 2>&1 | tail -24 ;;
ab80x) timeout 560 python3 tools/ab_trees.py run --rounds "${R:-2}" --json "$OUT/${TAG:?}_ab80_2d_1e7.json" -- \
        --device cuda:0 --dim 2 --n 10000000 --steps 200 2>&1 | tail -14 ;;
c81) source "$(dirname "$0")/gpu_parts.sh"; CT=200 cuda c81 "tests/verification/test_reduce_diag.py \
      tests/verification/test_engine_contracts.py tests/verification/test_pair_memo.py tests/verification/test_pair_first.py" ;;
mini) timeout 60 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_reduce_diag.py 2>&1 | tail -3
  timeout 150 python3 tools/ab_trees.py run --rounds 2 --json "$OUT/${TAG:?}_mini_2d_1e6.json" -- \
    --device cuda:0 --dim 2 --n 1000000 --steps 400 2>&1 | tail -8 ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s27.sh" ;;
esac; done
