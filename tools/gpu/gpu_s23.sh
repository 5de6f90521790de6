#!/usr/bin/env bash
# Session 23 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md); each part packs its results
# into $OUT as it goes (calls may be cut short):
#   PART=ab:   tools/ab_trees.py's A/B of the prepared trees (_ab/, here 8c70b2a: before change 59) against this one,
#              2D and 3D at 1e6, 2 rounds                                                                 (~2.5 min)
#   PART=p:    per-kernel profiles with captured blocks off (tools/profile_step.py --graphs off), 2D 1e5 / 1e6 and
#              3D 1e6: what each pass costs                                                               (~1 min)
#   PART=q:    the CUDA tests of the changed kernels (warp_book, the preamble, the books, packed records, force
#              passes)                                                                                    (~2 min)
#   PART=env:  this tree's knobs, interleaved, R rounds: 2D 1e6 (400 steps) default / WARP_BOOKS=0 (change 61 off) /
#              CUDA_NOWRAP=0 (change 62 off) / MAXREG=96 with blocks of 64; 3D 1e6 (200 steps) the first three (~3 min)
#   PART=cuda: the whole suite's CUDA cases (pytest -k cuda)                                              (~5 min)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
for P in ${PART:?set PART}; do case "$P" in
ab) AB_NOTEST=1 AB_DIMS="${AB_DIMS:-2 3}" bash tools/gpu/gpu_s19.sh ;;
p)
  W=/tmp/s23_p; mkdir -p "$W"
  for a in "2 --n 100000 1000000" "3 --n 1000000"; do
    timeout 120 python3 tools/profile_step.py --device cuda:0 --graphs off --steps 200 --rebuild-every 10 --dim $a \
      --json "$W/prof_$RANDOM.json" > "$W/prof_${a// /_}.txt" 2>&1
    grep -v "^Module" "$W/prof_${a// /_}.txt" | head -40
    tar czf "$OUT/s23_p.tgz" -C "$W" .
  done ;;
q)
  W=/tmp/s23_q; mkdir -p "$W"
  timeout 200 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/unit/test_warp_book.py \
    tests/unit/test_cpu_preamble.py tests/verification/test_feature_energy_books.py tests/verification/test_packed_acc.py \
    tests/verification/test_force_pass.py > "$W/t_q.txt" 2>&1
  tail -8 "$W/t_q.txt"; tar czf "$OUT/s23_q.tgz" -C "$W" . ;;
env)
  W=/tmp/s23_e; mkdir -p "$W"
  for r in $(seq ${R:-2}); do
    for cfg in "X=0" "WARPDEM_WARP_BOOKS=0" "WARPDEM_CUDA_NOWRAP=0" "WARPDEM_FORCES_MAXREG=96 WARPDEM_BLOCK_DIM=64"; do
      env $cfg timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 \
        --json "$W/b2_${cfg// /_}_$r.json" 2>&1 | grep -E "^ +2 " | sed "s/^/$cfg: /"
    done
    for cfg in "X=0" "WARPDEM_WARP_BOOKS=0" "WARPDEM_CUDA_NOWRAP=0"; do
      env $cfg timeout 60 python3 -m warpdem bench --device cuda:0 --dim 3 --n 1000000 --steps 200 \
        --json "$W/b3_${cfg// /_}_$r.json" 2>&1 | grep -E "^ +3 " | sed "s/^/$cfg: /"
    done
    tar czf "$OUT/s23_e.tgz" -C "$W" .
  done ;;
cuda)
  W=/tmp/s23_c; mkdir -p "$W"
  timeout ${CT:-420} python3 -m pytest -q -p no:cacheprovider --tb=short -rf -o faulthandler_timeout=300 -k cuda \
    ${CFILES:-tests} > "$W/t_cuda.txt" 2>&1
  tail -15 "$W/t_cuda.txt"; tar czf "$OUT/s23_c.tgz" -C "$W" . ;;
esac; done
