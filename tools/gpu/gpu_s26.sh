#!/usr/bin/env bash
# Session 26 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md); each part packs its results
# into $OUT as it goes (calls may be cut short). PART takes several parts, run in order:
#   PART=q25:  change 66's CUDA cases first: force passes, friction kinematics, oblique impacts, packed records
#   PART=c2a / c2b: the CUDA cases of tests/verification / tests/study tests/sweep tests/unit           (~4 min each)
#   PART=c1:   the CUDA cases of tests/integration tests/model tests/recording tests/stability        (~1 min)
#   PART=x3:   3D scatter against full at 2e4 ... 5e5 (where the 3D default's crossover lies)         (~2 min)
#   PART=x2:   2D scatter against full at 1e5 ... 1e6 (whether 2D has a crossover too)               (~1 min)
#   PART=books: the energy books on / off side by side, 2D and 3D at 1e6, R rounds interleaved       (~2 min)
#   PART=prof: per-kernel GPU time at 2D and 3D 1e6 (tools/profile_step.py, 200 steps)              (~1 min)
#   PART=hprof: the host's Python time (cProfile) of the bench at 2D 12k, 4,000 steps               (~1 min)
#   PART=seed: the seed hopper to drained on this tree (and with SEEDENV's knobs, if set)              (~1 min each)
#   PART=t:    the closing table on the defaults (tools/gpu/gpu_s19.sh PART=t)                             (~2.5 min)
TAG=s26
source "$(dirname "$0")/gpu_parts.sh"
for P in ${PART:?set PART}; do case "$P" in
x3)
  W=/tmp/s26_x3; mkdir -p "$W"
  for n in 20000 50000 100000 200000 500000; do
    timeout 150 python3 -m warpdem bench --device cuda:0 --dim 3 --n $n --steps 400 \
      --force-pass scatter full --repeat 2 --json "$W/x3_$n.json" 2>&1 | grep -E "^ +3 "
    tar czf "$OUT/s26_x3.tgz" -C "$W" .
  done ;;
*) common_part "$P" ;;
esac; done
