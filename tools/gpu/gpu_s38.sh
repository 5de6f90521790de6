#!/usr/bin/env bash
# Session 38 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Results go into $OUT as each part ends. PART takes several parts, run in order:
#   PART=pr:  where the 2D step's time goes now: tools/profile_step.py with the captured blocks off (every kernel on
#             its own row, the rebuild's included) at 1e5 and 1e6, 200 steps, a rebuild every 20; then the bench at
#             1e6 with a rebuild every 20 steps against none forced (--rebuild-every 0), 400 steps      (~2 min)
#   PART=ab:  the 2D bench at 1e5, 1e6, R (2) rounds interleaved, 400 steps, against the trees in _ab/  (~3 min)
#   PART=ab7: the same at 1e7, 200 steps                                                              (~4 min)
#   PART=nc:  the force pass's registers: this tree (112 in 2D with the books) against _ab/nocut (the contacts' cut
#             books compiled out: 96), each also under WARPDEM_FORCES_MAXREG=96 and 80; 2D 1e6, 400 steps, 2 rounds
#                                                                                                   (~4 min)
#   PART=fm:  the force pass with CUDA's fast math (approximate division and square root, no slow-path calls):
#             this tree against _ab/nocut, _ab/fm (fast math in the force kernels) and _ab/fmnc (both); 2D 1e5 and
#             1e6, 400 steps, 2 rounds                                                                (~3 min)
#   PART=ncu: Nsight Compute on the 2D force pass and integrate at 1e6, books on and off (tools/ncu_forces.py; the
#             memory tables for the L2's atomics and the source counters for the stalls)                 (~2 min)
#   PART=vl:  change 86 (whole-element vector loads and stores on CUDA): its CUDA tests (packed records, first
#             partner), then this tree against _ab/ (the tree before it), 2D 1e5 and 1e6, 400 steps, 2 rounds, and
#             3D 1e6, 200 steps, 1 round                                                                (~3 min)
#   PART=cb:  change 87 (the contact books on packed records, asked for): its CUDA tests and change 86's, then the
#             2D bench at 1e6 and 1e7 with the books atomic (the default) and contact, packed, side by side
#             (warpdem bench --books atomic contact --repeat 2)                                          (~4 min)
#   PART=v1 v2 v3 c1 c2b t seed ...: the parts of tools/gpu/gpu_s37.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
pr) W=/tmp/${TAG:?}_pr; mkdir -p "$W"
    for n in 100000 1000000; do
      timeout 150 python3 tools/profile_step.py --dim 2 --n $n --device cuda:0 --steps 200 --rebuild-every 20 \
        --graphs off --json "$W/prof2d_$n.json" > "$W/prof2d_$n.txt" 2>&1; grep -v "^Module" "$W/prof2d_$n.txt" | head -45
    done
    for re in 20 0; do
      timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 --n 1000000 --steps 400 --rebuild-every $re \
        --json "$W/b_re$re.json" 2>&1 | grep -E "^ +2 " | sed "s/^/rebuild-every $re: /"
    done
    tar czf "$OUT/${TAG}_pr.tgz" -C "$W" . ;;
nc) for cap in 0 96 80; do
      E=""; [ "$cap" != 0 ] && E="--env WARPDEM_FORCES_MAXREG=$cap"
      timeout 240 python3 tools/ab_trees.py run --rounds 2 $E --json "$OUT/${TAG:?}_nc_$cap.json" -- \
        --device cuda:0 --dim 2 --n 1000000 --steps 400 2>&1 | tail -4 | sed "s/^/cap $cap: /"
    done ;;
fm) timeout 400 python3 tools/ab_trees.py run --rounds 2 --json "$OUT/${TAG:?}_fm.json" -- \
      --device cuda:0 --dim 2 --n 100000 1000000 --steps 400 2>&1 | tail -10 ;;
ncu) W=/tmp/${TAG:?}_ncu; mkdir -p "$W"
    NCU=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
    echo "ncu: ${NCU:-none}"; [ -n "$NCU" ] || exit 0
    for E in on off; do
      WARPDEM_CAPTURE_REBUILD=0 timeout 150 "$NCU" -k regex:"make_forces|integrate" --launch-skip 6 --launch-count 2 \
        --section SpeedOfLight --section MemoryWorkloadAnalysis --section MemoryWorkloadAnalysis_Tables \
        --section WarpStateStats --section Occupancy --section LaunchStats --section SchedulerStats \
        --section SourceCounters python3 tools/ncu_forces.py --dim 2 --n 1000000 --warm 10 --steps 4 --energy $E \
        > "$W/ncu2d_$E.txt" 2>&1
      grep -E "forces_|integrate_|Duration|DRAM Throughput|L1/TEX Hit|L2 Hit|L2 Cache Thr|Compute \(SM\) Thr|Achieved Occ|Registers Per|No Eligible|Stall" \
        "$W/ncu2d_$E.txt" | cut -c1-120 | head -30
      tar czf "$OUT/${TAG}_ncu.tgz" -C "$W" .
    done ;;
vl) timeout 90 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_packed_acc.py \
      tests/verification/test_pair_first.py 2>&1 | tail -3
    timeout 200 python3 tools/ab_trees.py run --rounds 2 --json "$OUT/${TAG:?}_vl_2d.json" -- \
      --device cuda:0 --dim 2 --n 100000 1000000 --steps 400 2>&1 | tail -6
    timeout 120 python3 tools/ab_trees.py run --rounds 1 --json "$OUT/${TAG:?}_vl_3d.json" -- \
      --device cuda:0 --dim 3 --n 1000000 --steps 200 2>&1 | tail -3 ;;
cb) timeout 150 python3 -m pytest -q -p no:cacheprovider -k cuda tests/verification/test_packed_acc.py \
      tests/verification/test_vec_ldst.py 2>&1 | tail -3
    for n in 1000000 10000000; do
      WARPDEM_PACKED_ACC=1 timeout 200 python3 -m warpdem bench --device cuda:0 --dim 2 --n $n \
        --steps $([ $n = 1000000 ] && echo 400 || echo 200) --books atomic contact --repeat 2 \
        --json "$OUT/${TAG:?}_cb_$n.json" 2>&1 | grep -E "^ +2 "
    done ;;
ab) timeout 500 python3 tools/ab_trees.py run --rounds "${R:-2}" --json "$OUT/${TAG:?}_ab_2d.json" -- \
      --device cuda:0 --dim 2 --n 100000 1000000 --steps 400 2>&1 | tail -16 ;;
ab7) timeout 500 python3 tools/ab_trees.py run --rounds "${R:-2}" --json "$OUT/${TAG:?}_ab_2d_1e7.json" -- \
      --device cuda:0 --dim 2 --n 10000000 --steps 200 2>&1 | tail -10 ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s37.sh" ;;
esac; done
