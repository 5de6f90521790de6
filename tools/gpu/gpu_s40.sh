#!/usr/bin/env bash
# Session 40 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=t:   the closing table on the defaults (changes 86 and 88 in): 2D 1e5 and 1e6 (400 steps), 2D 1e7 (200),
#             3D 1e6 and 4e6 (200)                                                                     (~3 min)
#   PART=ps:  change 89 (the packed particle state) against none, interleaved: 2D 1e6 (400 steps, 2 rounds),
#             2D 1e7 (200 steps, 1 round); then its CUDA tests                                          (~4 min)
#   PART=p5:  where a step's time goes beyond its kernels: tools/profile_step.py, 2D, a rebuild every 20 steps,
#             graphs on (the bench's schedule: wall against GPU busy) at 1e5 (1,000 steps) and 1e6 (400), then
#             off at 1e5 (every kernel on its own row); the bench at 1e5 and 1e6 without forced rebuilds  (~4 min)
#   PART=q:   the short form, for a call with little device time left: ps at 1e6 only (2 rounds), then the 1e5
#             profile with graphs on and the bench without forced rebuilds                            (~4 min)
#   PART=seed: the seed hopper to drained on this tree (tools/gpu/gpu_parts.sh)                              (~1 min)
#   PART=rest, c1, c2b, ...: the parts of tools/gpu/gpu_s39.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
ps_ab() {  # ps_ab "<N steps round> ...": the 2D bench with WARPDEM_PACKED_STATE 0 and 1 side by side, per case
  for c in "$@"; do
    set -- $c
    for f in 0 1; do
      WARPDEM_PACKED_STATE=$f timeout 150 python3 -m warpdem bench --device cuda:0 --dim 2 --n $1 --steps $2 \
        --json "$OUT/${TAG:?}_ps_$1_${f}_$3.json" 2>&1 | grep -E "^ +2 " \
        | sed "s/^/packed state $f round $3: /" | tee -a "$OUT/${TAG}_ps.txt"
    done
  done
}
prof() {  # prof "<N graphs steps> ...": tools/profile_step.py, 2D, a rebuild every 20 steps, per case
  for c in "$@"; do
    set -- $c
    timeout 150 python3 tools/profile_step.py --dim 2 --n $1 --device cuda:0 --steps $3 --rebuild-every 20 \
      --graphs $2 --json "$OUT/${TAG:?}_p5_$1_$2.json" 2>&1 | grep -v "^Module" > "$OUT/${TAG}_p5_$1_$2.txt"
    head -32 "$OUT/${TAG}_p5_$1_$2.txt"
  done
}
norb() {  # the bench at 1e5 and 1e6 without the forced rebuilds (only when needed: none in a settled packing)
  timeout 150 python3 -m warpdem bench --device cuda:0 --dim 2 --n 100000 1000000 --steps 400 --rebuild-every 0 \
    --json "$OUT/${TAG:?}_p5_norb.json" 2>&1 | grep -E "^ +2 " | tee -a "$OUT/${TAG}_p5_norb.txt"
}
for P in ${PART:?set PART}; do case "$P" in
t) for c in "2 100000 400" "2 1000000 400" "2 10000000 200" "3 1000000 200" "3 4000000 200"; do
      set -- $c
      timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
        --json "$OUT/${TAG:?}_t_$1_$2.json" 2>&1 | grep -E "^ +[23] " | tee -a "$OUT/${TAG}_t.txt"
    done ;;
ps) ps_ab "1000000 400 1" "1000000 400 2" "10000000 200 1"
    timeout 200 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_packed_state.py 2>&1 \
      | tail -3 | tee -a "$OUT/${TAG}_ps.txt" ;;
p5) prof "100000 on 1000" "1000000 on 400" "100000 off 1000"; norb ;;
q)  ps_ab "1000000 400 1" "1000000 400 2"; prof "100000 on 1000"; norb ;;
seed) source "$(dirname "$0")/gpu_parts.sh"; W=/tmp/${TAG:?}_seed; mkdir -p "$W"
    seed "$W" warm_a "" | tee -a "$OUT/${TAG}_seed.txt"; seed "$W" warm_b "" | tee -a "$OUT/${TAG}_seed.txt"
    cp "$W"/*_results.json "$OUT/" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s39.sh" ;;
esac; done
