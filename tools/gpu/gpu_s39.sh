#!/usr/bin/env bash
# Session 39 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Results go into $OUT as each part ends. PART takes several parts, run in order:
#   PART=fp:  the 2D full pass (each pair in both rows, no atomics) against the scatter pass, books on: the bench at
#             1e6 (400 steps) and 1e7 (200 steps), side by side, 2 repeats; then tools/profile_step.py at 1e6 for
#             both passes with the captured blocks off (every kernel on its own row), 200 steps      (~4 min)
#   PART=wm:  change 88 (the warp hand-over of the packed scatter pass): its CUDA tests and the packed records',
#             then the bench with WARPDEM_WARP_MERGE=0 and 1 interleaved: 2D 1e5 and 1e6 (400 steps, 2 rounds), 2D 1e7
#             (200 steps, 1 round), 3D 1e6 (200 steps, 1 round)                                       (~6 min)
#   PART=ps:  change 89 (the packed particle state, asked for): the 2D bench with WARPDEM_PACKED_STATE=0 and 1
#             interleaved at 1e6 (400 steps, 2 rounds), each line into $OUT as it ends; then its CUDA tests (~3 min)
#   PART=rest: the CUDA cases of tests/verification that session 39's c2a call did not reach (test_rebuild_capture.py
#             on) and of the packed state                                                             (~4 min)
#   Next session, one call each after the install: PART=t (the H100 closing table), PART=ps, PART=rest, then
#   PART="c1 c2b" (the rest of the CUDA suite)
#   PART=cb pr ab ...: the parts of tools/gpu/gpu_s38.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
fp) W=/tmp/${TAG:?}_fp; mkdir -p "$W"
    for n in 1000000 10000000; do
      timeout 240 python3 -m warpdem bench --device cuda:0 --dim 2 --n $n \
        --steps $([ $n = 1000000 ] && echo 400 || echo 200) --force-pass scatter full --repeat 2 \
        --json "$W/fp_$n.json" 2>&1 | grep -E "^ +2 "
    done
    for fp in scatter full; do
      timeout 150 python3 tools/profile_step.py --dim 2 --n 1000000 --device cuda:0 --steps 200 --rebuild-every 20 \
        --graphs off --force-pass $fp --json "$W/prof_$fp.json" > "$W/prof_$fp.txt" 2>&1
      grep -v "^Module" "$W/prof_$fp.txt" | head -30
    done
    tar czf "$OUT/${TAG}_fp.tgz" -C "$W" . ;;
wm) timeout 240 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_warp_merge.py \
      tests/verification/test_packed_acc.py 2>&1 | tail -3
    W=/tmp/${TAG:?}_wm; mkdir -p "$W"
    for c in "2 100000 400 2" "2 1000000 400 2" "2 10000000 200 1" "3 1000000 200 1"; do
      set -- $c
      for r in $(seq 1 $4); do for f in 0 1; do
        WARPDEM_WARP_MERGE=$f timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
          --json "$W/wm_$1_$2_${f}_$r.json" 2>&1 | grep -E "^ +[23] " | sed "s/^/merge $f round $r: /"
      done; done
    done
    tar czf "$OUT/${TAG}_wm.tgz" -C "$W" . ;;
ps) for r in 1 2; do for f in 0 1; do
      WARPDEM_PACKED_STATE=$f timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 \
        --json "$OUT/${TAG:?}_ps_${f}_$r.json" 2>&1 | grep -E "^ +2 " | sed "s/^/packed state $f round $r: /" \
        | tee -a "$OUT/${TAG}_ps.txt"
    done; done
    timeout 200 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_packed_state.py 2>&1 \
      | tail -3 | tee -a "$OUT/${TAG}_ps.txt" ;;
rest) source "$(dirname "$0")/gpu_parts.sh"; CT=400 cuda rest "tests/verification/test_rebuild_capture.py \
      tests/verification/test_reduce_diag.py tests/verification/test_reinjection.py tests/verification/test_restart.py \
      tests/verification/test_rolling_resistance.py tests/verification/test_rotating_drum.py \
      tests/verification/test_vec_ldst.py tests/verification/test_warp_merge.py tests/verification/test_packed_state.py" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s38.sh" ;;
esac; done
