#!/usr/bin/env bash
# Session 20 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md); each part packs
# its results into $OUT as it goes (calls may be cut short):
#   PART=p:   tools/profile_step.py with captured blocks off (every kernel on its own row), 2D and 3D at 1e6,
#             200 steps, a rebuild forced every 20 (the bench's)                                       (~1.5 min)
#   PART=tc:  the CUDA tests of the force passes, the packed records, the pair memo, the captured blocks and
#             the books (-k cuda; TC_T seconds, default 280)                                            (~4.5 min)
#   PART=q:   the CUDA tests of the force passes, the packed records and the first partner (-k cuda)   (~1.5 min)
#   PART=all: the measurements changes 54-55 still need, in one call of ~9 min: PART=ab with AB_DIMS="2 3"
#             (the prepared _ab/4aafcde, session 19's tree, against this one), then PART=q, then PART=p on
#             this tree and _ab/4aafcde (copy tools/profile_step.py into _ab/4aafcde/tools/ first)
#   PART=ab, t, d3, s, bd: tools/gpu/gpu_s19.sh's parts (A/B of the prepared trees, the closing table, ...)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
case "${PART:?set PART}" in
p)
  W=/tmp/s20_p; mkdir -p "$W"
  for D in ${P_DIMS:-2 3}; do for T in ${P_TREES:-.}; do  # (a tree of _ab/ with its tools/profile_step.py copied in)
    tag=$(basename $(cd $T && pwd))
    timeout 150 python3 $T/tools/profile_step.py --graphs off --dim $D --n ${P_N:-1000000} --steps 200 \
      --json "$W/prof${D}d_$tag.json" > "$W/prof${D}d_$tag.txt" 2>&1
    echo "== tree $tag"; grep -v "^Module" "$W/prof${D}d_$tag.txt" | grep -v "^host" | head -22
    tar czf "$OUT/s20_p.tgz" -C "$W" .
  done; done ;;
tc)
  W=/tmp/s20_tc; mkdir -p "$W"
  timeout ${TC_T:-280} python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_force_pass.py \
    tests/verification/test_packed_acc.py tests/verification/test_pair_memo.py tests/verification/test_graph_blocks.py \
    tests/verification/test_feature_energy_books.py > "$W/t_cuda.txt" 2>&1
  tail -6 "$W/t_cuda.txt"; tar czf "$OUT/s20_tc.tgz" -C "$W" . ;;
q)
  W=/tmp/s20_q; mkdir -p "$W"
  timeout ${Q_T:-120} python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_force_pass.py \
    tests/verification/test_packed_acc.py tests/verification/test_pair_first.py > "$W/t_cuda.txt" 2>&1
  tail -4 "$W/t_cuda.txt"; tar czf "$OUT/s20_q.tgz" -C "$W" . ;;
all)
  PART=ab AB_NOTEST=1 AB_DIMS="2 3" AB_T=${AB_T:-200} bash tools/gpu/gpu_s19.sh
  PART=q bash "$0"
  PART=p P_DIMS=2 P_TREES=". _ab/4aafcde" bash "$0" ;;
*) bash tools/gpu/gpu_s19.sh ;;
esac
