#!/usr/bin/env bash
# Session 27 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md); each part packs its results
# into $OUT as it goes (calls may be cut short). PART takes several parts, run in order:
#   PART=v1 / v2 / v3: the CUDA cases of tests/verification in three parts, test_[c-f]* / test_[g-n]* /
#              test_[o-z]* (the whole directory takes more than one call; session 26 ran part of it)  (~3 min each)
#   PART=c2b:  the CUDA cases of tests/study tests/sweep tests/unit                                   (~1 min)
#   PART=c1:   the CUDA cases of tests/integration tests/model tests/recording tests/stability        (~1 min)
#   PART=w:    the bench's warm-up (session 26): 2D 1e5 over 200 and 1,000 steps, 12k over 2,000; the
#              JSON's captures_timed must be 0                                                        (~1 min)
#   PART=wt:   the CUDA cases of tests/unit/test_bench.py (the warm-up's tests; never run on a GPU)    (~1 min)
#   PART=sp:   the speculative rebuild (session 27): its CUDA tests (test_scan.py, test_queued_blocks.py), then the bench
#              2D 12k / 1e5 / 1e6 over 1,000 steps with WARPDEM_SPECULATE_REBUILD=0 / 1, 2 rounds
#              interleaved; then the seed hopper with it on (SEEDENV) against off                  (~4 min)
#   PART=sp3:  the speculative rebuild on the sliced list (session 29, change 73): the CUDA cases of
#              test_queued_blocks.py and test_graph_blocks.py (change 74's fused tick), then the bench 3D 1e5 / 1e6 over 400 steps with
#              WARPDEM_CAPTURE_TAIL=0 / 1 (the sliced list's tail, off on CUDA by default until measured;
#              1 also lets it speculate), 2 rounds interleaved                                          (~4 min)
#   PART=mr:   the force kernels' register cap (session 29; ptxas 13.0 offline, docs/cpu_s29: 2D books on 96
#              registers, 80 with 40 B of spills; 3D 118): the bench over 400 steps, 2D 1e5 and 1e6 with
#              WARPDEM_FORCES_MAXREG unset / 80 / 72 (at 80, 1e5 discs fit one wave of blocks of 128 on
#              132 SMs), 3D 1e6 unset / 96 / 80, 2 rounds interleaved                                   (~5 min)
#   PART=ft:   the fused tick (session 29, change 74): the bench 2D 12k / 1e5 / 1e6 over 1,000 steps with
#              WARPDEM_FUSED_TICK=0 / 1, 2 rounds interleaved; then the seed hopper with it off and on    (~4 min)
#   PART=x3:   3D scatter (the default since change 68) against full at 1e5, 1e6, 4e6 on this card   (~2 min)
#   PART=x2:   2D scatter against full at 1e5 ... 1e6 (whether 2D has a crossover too)               (~1 min)
#   PART=books: the energy books on / off side by side, 2D and 3D at 1e6, R rounds interleaved       (~2 min)
#   PART=prof: per-kernel GPU time at 2D and 3D 1e6 (tools/profile_step.py, 200 steps)              (~1 min)
#   PART=hprof: the host's Python time (cProfile) of the bench at 2D 12k, 4,000 steps               (~1 min)
#   PART=seed: the seed hopper to drained on this tree (and with SEEDENV's knobs, if set)              (~1 min each)
#   PART=t:    the closing table on the defaults (tools/gpu/gpu_s19.sh PART=t)                             (~2.5 min)
#   PART=c75:  change 75 (session 31): the CUDA cases of the pair-list tests, then the bench 2D / 3D at 1e5 and
#              1e6 with WARPDEM_SEARCH_SKIP=0 / 1, 2 rounds interleaved                                  (~5 min)
#   PART=c75s: the same on a short lease: test_pair_memo.py and test_pair_first.py, then 3D and 2D at 1e6 (~3 min)
#   PART=c79:  change 79 (session 32, CPU only): the branchless pair count on CUDA, WARPDEM_COUNT_EVERY=0 / 1
#              (0 is CUDA's default), its CUDA list tests, then the bench 3D and 2D at 1e6               (~3 min)
TAG=${TAG:-s27}  # (session 28 runs it as TAG=s28)
source "$(dirname "$0")/gpu_parts.sh"
for P in ${PART:?set PART}; do case "$P" in
v1) cuda v1 "$(ls tests/verification/test_[c-f]*.py | tr '\n' ' ')" ;;
v2) cuda v2 "$(ls tests/verification/test_[g-n]*.py | tr '\n' ' ')" ;;
v3) cuda v3 "$(ls tests/verification/test_[o-z]*.py | tr '\n' ' ')" ;;
w)
  W=/tmp/${TAG}_w; mkdir -p "$W"
  for a in "100000 --steps 200" "100000 --steps 1000" "12000 --steps 2000"; do
    timeout 120 python3 -m warpdem bench --device cuda:0 --dim 2 --n $a --json "$W/w_${a// /_}.json" 2>&1 | grep -E "^ +2 "
  done
  python3 -c "import json, glob; [print(f, r['steps'], r['warmup_steps'], r['captures_timed']) for f in sorted(glob.glob('$W/*.json')) \
for r in json.load(open(f))['results']]"; tar czf "$OUT/${TAG}_w.tgz" -C "$W" . ;;
wt) cuda wt "tests/unit/test_bench.py" ;;
sp)
  CT=200 cuda sp "tests/unit/test_scan.py tests/verification/test_queued_blocks.py"
  ab sp WARPDEM_SPECULATE_REBUILD "0 1" 2 "12000 100000 1000000" 1000 ;;
sp3)
  CT=240 cuda sp3 "tests/verification/test_queued_blocks.py tests/verification/test_graph_blocks.py"
  ab sp3 WARPDEM_CAPTURE_TAIL "0 1" 3 "100000 1000000" 400 ;;  # (1: the tail captured, and so speculation)
mr)
  ab mr WARPDEM_FORCES_MAXREG "0 80 72" 2 "100000 1000000" 400
  ab mr WARPDEM_FORCES_MAXREG "0 96 80" 3 "1000000" 400 ;;
ft)
  ab ft WARPDEM_FUSED_TICK "0 1" 2 "12000 100000 1000000" 1000
  W=/tmp/${TAG}_ft; seed "$W" off "$PWD" WARPDEM_FUSED_TICK=0; seed "$W" on "$PWD" WARPDEM_FUSED_TICK=1
  tar czf "$OUT/${TAG}_ft.tgz" -C "$W" . ;;
x3)
  W=/tmp/${TAG}_x3; mkdir -p "$W"
  for n in 100000 1000000 4000000; do
    timeout 150 python3 -m warpdem bench --device cuda:0 --dim 3 --n $n --steps 200 \
      --force-pass scatter full --repeat 2 --json "$W/x3_$n.json" 2>&1 | grep -E "^ +3 "
    tar czf "$OUT/${TAG}_x3.tgz" -C "$W" .
  done ;;
c75)  # change 75 (session 31, CPU only so far): the pair search skipping the cells before its own; its CUDA tests,
  # then the bench with WARPDEM_SEARCH_SKIP=0 (every row reads every cell) / 1 (the default), 2 rounds interleaved
  CT=300 cuda c75 "tests/verification/test_engine_contracts.py tests/verification/test_pair_memo.py \
    tests/verification/test_pair_first.py tests/verification/test_queued_blocks.py"
  ab c75 WARPDEM_SEARCH_SKIP "0 1" 2 "100000 1000000" 400
  ab c75 WARPDEM_SEARCH_SKIP "0 1" 3 "100000 1000000" 400 ;;
c75s)  # change 75 on a short lease (session 32): two of its CUDA test files, then 3D and 2D at 1e6 only
  CT=200 cuda c75s "tests/verification/test_pair_memo.py tests/verification/test_pair_first.py"
  ab c75s WARPDEM_SEARCH_SKIP "0 1" 3 "1000000" 400
  ab c75s WARPDEM_SEARCH_SKIP "0 1" 2 "1000000" 400 ;;
c79)  # change 79 on CUDA (session 33): the count pass writing every candidate's memo slot, against the branch
  CT=200 WARPDEM_COUNT_EVERY=1 cuda c79 "tests/verification/test_pair_memo.py tests/verification/test_engine_contracts.py"
  ab c79 WARPDEM_COUNT_EVERY "0 1" 3 "1000000" 400
  ab c79 WARPDEM_COUNT_EVERY "0 1" 2 "1000000" 400 ;;
*) common_part "$P" ;;
esac; done
