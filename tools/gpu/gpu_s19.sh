#!/usr/bin/env bash
# Session 19 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md); each part packs
# its results into $OUT as it goes (calls may be cut short):
#   PART=bd:  tools/gpu/gpu_s18.sh PART=bd, the 2D bench at 1e6 with WARPDEM_BLOCK_DIM = 256, 96, 64, 256   (~1.5 min)
#   PART=s:   tools/gpu/gpu_s18.sh PART=s, the seed hopper and the CUDA warm start with warp's bytecode    (~2 min)
#   PART=ab:  the CUDA tests of the force pass (test_force_pass, test_packed_acc), then tools/ab_trees.py's A/B of
#             the prepared trees (_ab/) against this one, 2D at 1e6 (AB_DIMS="2 3" adds 3D), 2 rounds    (~2 min)
#   PART=tc:  the CUDA tests of the force passes and the books (test_force_pass, test_packed_acc,
#             test_feature_energy_books)                                                               (~2.5 min)
#   PART=t:   the closing table on the defaults: 2D 1e5 / 1e7 (200 steps), 2D 1e6 (400), 3D 1e6 / 4e6 (200) (~2.5 min)
#   PART=d3:  the 3D bench at 1e6 and 4e6 on the defaults (4e6 last measured on an H200, session 16)     (~1.5 min)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
case "${PART:?set PART}" in
bd|s) bash tools/gpu/gpu_s18.sh ;;
ab)
  W=/tmp/s19_ab; mkdir -p "$W"
  [ -n "${AB_NOTEST:-}" ] || timeout 100 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_force_pass.py \
    tests/verification/test_packed_acc.py > "$W/t_cuda.txt" 2>&1
  tail -3 "$W/t_cuda.txt" 2>/dev/null; tar czf "$OUT/s19_ab.tgz" -C "$W" .
  for D in ${AB_DIMS:-2}; do
    timeout ${AB_T:-280} python3 tools/ab_trees.py run --rounds ${AB_ROUNDS:-2} ${AB_TREES:+--trees $AB_TREES} --json "$W/ab${D}d_$RANDOM.json" -- --device cuda:0 \
      --dim $D --n ${AB_N:-1000000} --steps 400 2>&1 | grep -v "^Module" | tail -8
    tar czf "$OUT/s19_ab.tgz" -C "$W" .
  done ;;
tc)
  W=/tmp/s19_tc; mkdir -p "$W"
  timeout 280 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_force_pass.py \
    tests/verification/test_packed_acc.py tests/verification/test_feature_energy_books.py > "$W/t_cuda.txt" 2>&1
  tail -4 "$W/t_cuda.txt"; tar czf "$OUT/s19_tc.tgz" -C "$W" . ;;
t)
  W=/tmp/s19_t; mkdir -p "$W"
  for a in "2 --n 1000000 --steps 400" "3 --n 1000000 4000000 --steps 200" "2 --n 100000 10000000 --steps 200"; do
    timeout 120 python3 -m warpdem bench --device cuda:0 --dim $a --json "$W/b_$RANDOM.json" 2>&1 | grep -v "^Module" \
      | grep -E "^ +[23] "
    tar czf "$OUT/s19_t.tgz" -C "$W" .
  done ;;
d3)
  W=/tmp/s19_d3; mkdir -p "$W"
  for N in 1000000 4000000; do
    timeout 70 python3 -m warpdem bench --device cuda:0 --dim 3 --n $N --steps 200 --json "$W/b3_$N.json" 2>&1 \
      | grep -v "^Module" | tail -1 | sed "s/^/3d $N /"
    tar czf "$OUT/s19_d3.tgz" -C "$W" .
  done ;;
esac
