#!/usr/bin/env bash
# Session 25 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md); each part packs its results
# into $OUT as it goes (calls may be cut short). PART takes several parts, run in order:
#   PART=c1:   the CUDA cases of tests/integration tests/model tests/recording tests/stability        (~4 min)
#   PART=c2:   the CUDA cases of tests/study tests/sweep tests/unit tests/verification                (~4 min)
#   PART=q25:  change 66's CUDA cases first: force passes, friction kinematics, oblique impacts, packed records
#   PART=c2a / c2b: the same in two parts, tests/verification / tests/study tests/sweep tests/unit
#   PART=ab:   the small-N bisect over changes 61-65 (_ab/<commit>, tools/ab_trees.py): 2D 12k (2,000 steps) and
#              1e5 (1,000 steps), R rounds, trees d8c2d30 (before 61) 22d8c9a (61-62) 5cc016f (63) 0d76dfe (64)
#              and this (65)                                                                           (~5 min)
#   PART=knob: this tree's knobs at 2D 12k and 1e5, interleaved, R rounds: default / NOWRAP=0 (62 off) /
#              WARP_BOOKS=0 (61 off) / BOOKS_IN_INTEGRATE=0 (64 off) / FORCES_BLOCK_DIM=0 (65 off) / all off  (~3 min)
#   PART=fp:   the force passes side by side at small N (bench --force-pass scatter gather pairs records full
#              --repeat 3): 2D 12k and 1e5, 3D 12k                                                    (~2 min)
#   PART=x3:   3D scatter against full at 5e4, 1e5, 3e5 (where the 3D default's crossover lies)       (~1 min)
#   PART=prof: per-kernel GPU time at 2D 12k and 1e5 (tools/profile_step.py, 1,000 steps)            (~1 min)
#   PART=seed: the seed hopper to drained on this tree (and with SEEDENV's knobs, if set)              (~1 min each)
#   PART=t:    the closing table on the defaults (tools/gpu/gpu_s19.sh PART=t)                             (~2.5 min)
TAG=s25
source "$(dirname "$0")/gpu_parts.sh"
bench_row() {  # bench_row <dir> "<VAR=VALUE ...>" <dim> <n> <steps> <suffix>: one bench row, labelled by its knobs
  local W=$1 cfg=$2 D=$3 N=$4 S=$5 X=$6 lab=${2//[= ]/_}
  env $cfg timeout 90 python3 -m warpdem bench --device cuda:0 --dim "$D" --n "$N" --steps "$S" \
    --json "$W/b${D}_${N}_${lab}$X.json" 2>&1 | grep -E "^ +$D " | sed "s/^/$cfg: /"
}
for P in ${PART:?set PART}; do case "$P" in
ab)
  W=/tmp/s25_ab; mkdir -p "$W"
  for a in "12000 --steps 2000" "100000 --steps 1000"; do
    timeout 300 python3 tools/ab_trees.py run --rounds ${R:-3} --json "$W/ab2d_${a%% *}.json" -- --device cuda:0 \
      --dim 2 --n $a 2>&1 | grep -v "^Module" | tail -7
    tar czf "$OUT/s25_ab.tgz" -C "$W" .
  done ;;
knob)
  W=/tmp/s25_k; mkdir -p "$W"
  for r in $(seq ${R:-3}); do
    for a in "12000 2000" "100000 1000"; do
      for cfg in X=0 WARPDEM_CUDA_NOWRAP=0 WARPDEM_WARP_BOOKS=0 WARPDEM_BOOKS_IN_INTEGRATE=0 WARPDEM_FORCES_BLOCK_DIM=0 \
          "WARPDEM_CUDA_NOWRAP=0 WARPDEM_WARP_BOOKS=0 WARPDEM_BOOKS_IN_INTEGRATE=0 WARPDEM_FORCES_BLOCK_DIM=0"; do
        bench_row "$W" "$cfg" 2 ${a% *} ${a#* } "_$r"; done; done
    tar czf "$OUT/s25_k.tgz" -C "$W" .
  done ;;
fp)
  W=/tmp/s25_fp; mkdir -p "$W"
  for a in "2 --n 12000 --steps 2000" "2 --n 100000 --steps 1000" "3 --n 12000 --steps 1000"; do
    timeout 200 python3 -m warpdem bench --device cuda:0 --dim $a --force-pass scatter gather pairs records full \
      --repeat 3 --json "$W/fp_${a%% *}_$RANDOM.json" 2>&1 | grep -E "^ +[23] "
    tar czf "$OUT/s25_fp.tgz" -C "$W" .
  done ;;
x3)
  W=/tmp/s25_x3; mkdir -p "$W"
  timeout 150 python3 -m warpdem bench --device cuda:0 --dim 3 --n 50000 100000 300000 --steps 400 \
    --force-pass scatter full --repeat 2 --json "$W/x3.json" 2>&1 | grep -E "^ +3 "
  tar czf "$OUT/s25_x3.tgz" -C "$W" . ;;
prof)
  W=/tmp/s25_p; mkdir -p "$W"
  timeout 200 python3 tools/profile_step.py --dim 2 --n 12000 100000 --device cuda:0 --steps 1000 \
    --json "$W/prof2d.json" > "$W/prof2d.txt" 2>&1; grep -v "^Module" "$W/prof2d.txt" | head -70
  tar czf "$OUT/s25_p.tgz" -C "$W" . ;;
seed)
  W=/tmp/s25_s; mkdir -p "$W"
  seed "$W" this "$PWD"; tar czf "$OUT/s25_s.tgz" -C "$W" .
  if [ -n "${SEEDENV:-}" ]; then seed "$W" knobs "$PWD" $SEEDENV; tar czf "$OUT/s25_s.tgz" -C "$W" .; fi ;;
t)
  PART=t bash tools/gpu/gpu_s19.sh
  cp /tmp/s19_t/*.json "$OUT/" 2>/dev/null; tar czf "$OUT/s25_t.tgz" -C /tmp/s19_t . ;;
*) common_part "$P" ;;
esac; done
