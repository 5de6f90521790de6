#!/usr/bin/env bash
# Session 55's GPU parts (run from the repository root on the device machine, warp installed under /tmp/site).
# PART takes several parts, run in order:
#   PART=lf:   why the lane tests fail on CUDA (session 55's PART=lt: 10 of 66 failed, and test_lanes_loop.py failed
#              in 1 s there while it passes on this CPU): the first failing case of each, with its traceback  (~40 s)
#   PART=db:   change 97's CUDA failure (session 55: the bound 2x the test's path a step after a rebuild): the probe,
#              step by step, and the test itself with its traceback                                    (~40 s)
#   PART=dt:   tests/verification/test_cuda_determinism.py (session 55's two-phase fix of the books and the bound) (~1 min)
#   PART=fp5:  the flat-cost question at 1e5: the 2D bench's force passes side by side at 1e5 (scatter, full, and
#              pairs: a thread a pair, the most threads at small N; the lane pass is a CPU pass)             (~1 min)
#   PART=fx:   the flat-cost gap as a fixed cost a step (tools/plot_bench.py --flat fits t(N) = a + b N): the 2D
#              bench at 1e5, 3e5, 1e6, 3e6, 1e7 on the defaults, then 1e5, 3e5, 1e6 with no forced rebuild, so that
#              a with and without the rebuilds says how much of the fixed cost the rebuilds are       (~2 min)
#   PART=fx34: the flat-cost ratio with rebuilds forced at the seed hopper's own interval in discharge (every 34
#              steps, session 59) instead of 20: the 2D bench at 1e5 and 1e7                          (~1 min)
#   PART=lat:  the floor under the fixed cost (tools/launch_floor.py): a near-empty kernel's cost in a captured graph
#              and what each dependent load adds, at 1e3-1e7 threads; how many kernels / chained loads a step
#              can afford within the 4.6 us the flat-cost target allows at 1e5                        (~30 s)
#   PART=seed: the seed hopper to drained on cuda:0, twice (warm kernel cache), one summary line each        (~1 min)
#   PART=kc:   every CUDA case of the suite (pytest -k cuda; the lane tests of PART=lf left out), the failures with
#              short tracebacks; SIGINT at 400 s (pytest then prints its summary); KC_PATHS: the folders                         (~5-7 min)
#   other parts: tools/gpu/gpu_s52.sh (dr, lt, q, q1) and the scripts it hands on to (wft, mr, mrq, sst, ss, rb, ...)
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
for P in ${PART:?set PART}; do case "$P" in
lf) timeout 120 python3 -m pytest -x -q -p no:cacheprovider --tb=long \
      "tests/verification/test_lanes.py::test_lane_pass_gives_each_contact_the_scatter_pass_terms" -k cuda \
      > "$OUT/${TAG:?}_lf_lanes.txt" 2>&1; tail -5 "$OUT/${TAG}_lf_lanes.txt"
    timeout 120 python3 -m pytest -x -q -p no:cacheprovider --tb=long tests/verification/test_lanes_loop.py \
      > "$OUT/${TAG}_lf_loop.txt" 2>&1; tail -5 "$OUT/${TAG}_lf_loop.txt"
    timeout 60 python3 -m pytest -q -p no:cacheprovider --tb=short tests/verification/test_restart.py \
      -k "other_accumulator and cuda" > "$OUT/${TAG}_lf_restart.txt" 2>&1; tail -3 "$OUT/${TAG}_lf_restart.txt" ;;
kc) timeout -s INT 400 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k cuda --tb=short -rf \
      --deselect "tests/verification/test_lanes.py::test_lane_pass_gives_each_contact_the_scatter_pass_terms" \
      --durations=15 ${KC_PATHS:-tests/verification tests/stability tests/integration tests/unit} \
      > "$OUT/${TAG:?}_kc.txt" 2>&1; tail -25 "$OUT/${TAG}_kc.txt" ;;
db) WARPDEM_DISP_BOUND=1 timeout 120 python3 tools/gpu/disp_bound_probe.py --device cuda:0 --steps 60 2>&1 \
      | grep -v "^Module" > "$OUT/${TAG:?}_db.txt"; tail -20 "$OUT/${TAG}_db.txt"
    timeout 120 python3 -m pytest -q -p no:cacheprovider --tb=short tests/verification/test_disp_bound.py -k cuda \
      >> "$OUT/${TAG}_db.txt" 2>&1; tail -3 "$OUT/${TAG}_db.txt" ;;
dt) timeout 150 python3 -m pytest -q -p no:cacheprovider --tb=short -rf tests/verification/test_cuda_determinism.py \
      > "$OUT/${TAG:?}_dt.txt" 2>&1; tail -8 "$OUT/${TAG}_dt.txt" ;;
fp5) timeout 200 python3 -m warpdem bench --device cuda:0 --dim 2 --n 100000 --steps 1000 --repeat 2 \
      --force-pass scatter full pairs --json "$OUT/${TAG:?}_fp5.json" 2>&1 | grep -vE "^Module|^Warp|^ +\"" \
      | tee -a "$OUT/${TAG}_fp5.txt" ;;
fx) B="python3 -m warpdem bench --device cuda:0 --dim 2"
    timeout 150 $B --n 100000 300000 --steps 2000 --json "$OUT/${TAG:?}_fx_small.json" 2>&1 \
      | grep -vE "^Module|^Warp|^ +\"" | tee -a "$OUT/${TAG}_fx.txt"
    timeout 200 $B --n 1000000 3000000 10000000 --steps 400 --json "$OUT/${TAG}_fx_large.json" 2>&1 \
      | grep -vE "^Module|^Warp|^ +\"" | tee -a "$OUT/${TAG}_fx.txt"
    timeout 150 $B --n 100000 300000 1000000 --steps 1000 --rebuild-every 0 --json "$OUT/${TAG}_fx_norb.json" 2>&1 \
      | grep -vE "^Module|^Warp|^ +\"" | tee -a "$OUT/${TAG}_fx.txt"
    python3 tools/plot_bench.py "$OUT/${TAG}_fx_small.json" "$OUT/${TAG}_fx_large.json" --out "$OUT/${TAG}_fx.png" \
      --flat | tee -a "$OUT/${TAG}_fx.txt"
    python3 tools/plot_bench.py "$OUT/${TAG}_fx_norb.json" --out "$OUT/${TAG}_fx_norb.png" --flat \
      | tee -a "$OUT/${TAG}_fx.txt" ;;
fx34) B="python3 -m warpdem bench --device cuda:0 --dim 2 --rebuild-every 34"
    timeout 100 $B --n 100000 --steps 2040 --json "$OUT/${TAG:?}_fx34_small.json" 2>&1 \
      | grep -vE "^Module|^Warp|^ +\"" | tee -a "$OUT/${TAG}_fx34.txt"
    timeout 150 $B --n 10000000 --steps 408 --json "$OUT/${TAG}_fx34_large.json" 2>&1 \
      | grep -vE "^Module|^Warp|^ +\"" | tee -a "$OUT/${TAG}_fx34.txt" ;;
lat) timeout 150 python3 tools/launch_floor.py --device cuda:0 --n 1000 100000 300000 1000000 10000000 --reps 100 \
      --graphs 3 --json "$OUT/${TAG:?}_lat.json" 2>&1 | grep -vE "^Module|^Warp" | tee "$OUT/${TAG}_lat.txt" ;;
seed) source "$(dirname "$0")/gpu_parts.sh"; W=/tmp/${TAG:?}_seed; mkdir -p "$W"
    seed "$W" warm_a "" | tee -a "$OUT/${TAG}_seed.txt"; seed "$W" warm_b "" | tee -a "$OUT/${TAG}_seed.txt"
    cp "$W"/*_results.json "$OUT/" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s52.sh" ;;
esac; done
