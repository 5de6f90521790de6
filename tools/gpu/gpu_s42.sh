#!/usr/bin/env bash
# Session 42 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=qt:  change 91's CUDA tests (the queued last step and output: test_queued_output.py), then those of the
#             queued blocks, the captured rebuilds and the cell sort it builds on                     (~3 min)
#   PART=qo:  change 91 against the last step one by one, WARPDEM_QUEUE_OUTPUT 1 and 0 interleaved: 2D 1e6 (400
#             steps, 3 rounds), 2D 1e5 (1,000 steps), 2D 1e7 (200), 3D 1e6 (200)                       (~6 min)
#   PART=qp:  tools/profile_step.py on the default schedule at 2D 1e6 (400 steps; GPU busy against wall), and
#             the bench at 1e6 with diagnostics every 100 and every 400 steps, one round               (~2 min)
#   PART=ab:  change 92 (the per-particle diagnostics a column a particle) against the tree before it (b5e7ecb: change
#             91 alone), tools/ab_trees.py, 2D 1e6 (400 steps, 3 rounds) and 1e5 (1,000 steps, 2 rounds); needs
#             `python3 tools/ab_trees.py prepare b5e7ecb` here first                                    (~4 min)
#   PART=fin: the closing table on the defaults (changes 91-93 in): 2D 1e6 (400 steps), 1e5 (1,000), 1e7 (200), 3D 1e6
#             (200), 2D 1e6 again, 3D 4e6 (200); then change 93's CUDA tests (the counting sort on the bench
#             packing and its permutation)                                                              (~4 min)
#   PART=oa:  change 94's CUDA tests (test_queued_output.py). Session 43 also timed change 95 (`--output-ahead`,
#             0.993x on an H200) here; it was taken out, and its bench rows with it                     (~1 min)
#   PART=rb, cs, idle, t, ps, p5, q, seed, rest, c1, ...: the parts of tools/gpu/gpu_s41.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
qt) timeout 200 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_queued_output.py 2>&1 \
      | tail -15 | tee -a "$OUT/${TAG:?}_qt.txt"
    timeout 300 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_queued_blocks.py \
      tests/verification/test_rebuild_capture.py tests/verification/test_cell_sort.py \
      tests/verification/test_reduce_diag.py 2>&1 | tail -6 \
      | tee -a "$OUT/${TAG}_qt.txt" ;;
qo) for c in "2 1000000 400 1" "2 1000000 400 2" "2 100000 1000 1" "2 1000000 400 3" "2 10000000 200 1" \
             "3 1000000 200 1"; do
      set -- $c
      for q in 1 0; do
        WARPDEM_QUEUE_OUTPUT=$q timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
          --json "$OUT/${TAG:?}_qo_$1_$2_${q}_$4.json" 2>&1 | grep -E "^ +[23] " \
          | sed "s/^/queue_output $q round $4: /" | tee -a "$OUT/${TAG}_qo.txt"
        python3 -c "import json,sys; r=json.load(open(sys.argv[1]))['results'][0]; print('  queued_outputs',
          r['queued_outputs'], 'rebuilds', r['rebuilds'], 'speculated', r['speculated_rebuilds'])" \
          "$OUT/${TAG}_qo_$1_$2_${q}_$4.json" 2>&1 | tee -a "$OUT/${TAG}_qo.txt"
      done
    done ;;
qp) timeout 100 python3 tools/profile_step.py --dim 2 --n 1000000 --device cuda:0 --steps 400 --rebuild-every 20 \
      --json "$OUT/${TAG:?}_qp_prof.json" 2>&1 | grep -v "^Module" | head -16 | tee "$OUT/${TAG}_qp.txt"
    for o in 100 400; do
      timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 --output-every $o 2>&1 \
        | grep -E "^ +2 " | sed "s/^/output every $o: /" | tee -a "$OUT/${TAG}_qp.txt"
    done ;;
ab) timeout 280 python3 tools/ab_trees.py run --rounds 3 --json "$OUT/${TAG:?}_ab_1e6.json" -- --device cuda:0 --dim 2 \
      --n 1000000 --steps 400 2>&1 | grep -v "^Module" | tail -8 | tee -a "$OUT/${TAG}_ab.txt"
    timeout 200 python3 tools/ab_trees.py run --rounds 2 --json "$OUT/${TAG}_ab_1e5.json" -- --device cuda:0 --dim 2 \
      --n 100000 --steps 1000 2>&1 | grep -v "^Module" | tail -8 | tee -a "$OUT/${TAG}_ab.txt" ;;
fin) for c in "2 1000000 400 1" "2 100000 1000 1" "2 10000000 200 1" "3 1000000 200 1" "2 1000000 400 2" \
              "3 4000000 200 1"; do
      set -- $c
      timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
        --json "$OUT/${TAG:?}_fin_$1_$2_$4.json" 2>&1 | grep -E "^ +[23] " | sed "s/^/round $4: /" \
        | tee -a "$OUT/${TAG}_fin.txt"
    done
    timeout 120 python3 -m pytest -q -p no:cacheprovider -k "cuda and (bench_as_before or radix_permutation)" \
      tests/verification/test_cell_sort.py 2>&1 | tail -3 | tee -a "$OUT/${TAG}_fin.txt" ;;
oa) timeout 200 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_queued_output.py 2>&1 \
      | tail -8 | tee -a "$OUT/${TAG:?}_oa.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s41.sh" ;;
esac; done
