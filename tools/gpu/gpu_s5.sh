#!/usr/bin/env bash
# Session 5 on the GPU machine (issue 8), after the warp install of ../shared/gpu/README.md.
#   PART=pairs: the pair-parallel force pass against scatter (bench side by side, profile, CUDA tests).
#   PART=base: the energy books per contact against by atomics (side by side), per-kernel profile of the step (2D and 3D, 1e6, rebuild every 20 as a draining hopper does, and
#              natural), the bench table (2D 1e5-1e7, 3D 1e6-4e6), the CUDA tests of the kernels changed since
#              the last GPU run, the seed hopper's wall time.
# Results under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
B="python3 -m warpdem bench --device cuda:0"
case "${PART:-base}" in
base)
  nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv | tee "$OUT/gpu.txt"
  $B --dim 2 3 --n 1000000 --steps 200 --books contact atomic --repeat 2 --json "$OUT/b_books.json" 2>&1 | tee -a "$OUT/bench.txt"
  python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --rebuild-every 20 --output-every 100 \
    --json "$OUT/prof_r20.json" 2>&1 | tee "$OUT/prof_r20.txt"
  python3 tools/profile_step.py --dim 2 --n 1000000 --steps 200 --rebuild-every 0 --output-every 200 \
    --json "$OUT/prof_nat.json" 2>&1 | tee "$OUT/prof_nat.txt"
  $B --dim 2 --n 100000 1000000 10000000 --steps 200 --json "$OUT/b2.json" 2>&1 | tee -a "$OUT/bench.txt"
  $B --dim 3 --n 1000000 4000000 --steps 200 --json "$OUT/b3.json" 2>&1 | tee -a "$OUT/bench.txt"
  $B --dim 2 3 --n 1000000 --steps 200 --rebuild-every 0 --output-every 200 --json "$OUT/b_nat.json" 2>&1 | tee -a "$OUT/bench.txt"
  timeout 200 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k cuda \
    tests/verification/test_engine_contracts.py tests/verification/test_force_pass.py \
    tests/verification/test_graph_blocks.py tests/stability/test_stability_devices.py \
    tests/verification/test_feature_energy_books.py tests/verification/test_restart.py \
    "tests/verification/test_rolling_resistance.py::test_epsd_rolling_springs_survive_rebuilds_and_books_close" \
    > "$OUT/pytest_cuda.txt" 2>&1; tail -5 "$OUT/pytest_cuda.txt"
  ( time timeout 200 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) > "$OUT/seed.txt" 2>&1
  tail -4 "$OUT/seed.txt"
  python3 -c "import json,sys; d=json.load(open('$OUT/seed/results.json')); print({k: d.get(k) for k in ('status','steps','wall_s')}, d.get('perf'))" 2>&1 | tee -a "$OUT/seed.txt"
  rm -f "$OUT/seed/crossings.csv" "$OUT/seed/series.csv" ;;
pairs)
  # the pair-parallel force pass against the scatter pass, and the launch pool on/off, side by side on one
  # machine; results in one tarball (a call brings back only a few files); each part under its own timeout
  W=/tmp/o5; mkdir -p "$W"
  pack() { tar czf "$OUT/s5_pairs.tgz" -C "$W" . ; cp "$W/bench.txt" "$OUT/" 2>/dev/null; }  # after every part
  nvidia-smi --query-gpu=name --format=csv,noheader | tee "$W/gpu.txt"
  timeout 100 $B --dim 2 3 --n 1000000 --steps 200 --force-pass scatter pairs --repeat 2 --json "$W/p1e6.json" 2>&1 \
    | grep -v "^Module" | tee -a "$W/bench.txt"
  timeout 60 $B --dim 2 3 --n 1000000 --steps 200 --rebuild-every 0 --output-every 200 --force-pass scatter pairs \
    --repeat 2 --json "$W/p_nat.json" 2>&1 | grep -v "^Module" | tee -a "$W/bench.txt"; pack
  for pool in 0 4 0 4; do  # recorded launches kept across rebuilds (4) or re-recorded after each (0), in turn
    echo "WARPDEM_LAUNCH_POOL=$pool" | tee -a "$W/bench.txt"
    WARPDEM_LAUNCH_POOL=$pool timeout 40 $B --dim 2 --n 12000 100000 1000000 --steps 400 --json "$W/pool$pool.json" \
      2>&1 | grep -v "^Module" | tail -3 | tee -a "$W/bench.txt"
  done; pack
  timeout 150 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k "cuda and (pairs or books)" \
    tests/verification/test_force_pass.py tests/verification/test_engine_contracts.py > "$W/pytest_cuda.txt" 2>&1
  WARPDEM_FORCE_PASS=pairs timeout 100 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k cuda \
    tests/verification/test_graph_blocks.py tests/verification/test_restart.py >> "$W/pytest_cuda.txt" 2>&1
  grep -E "passed|failed|FAILED|Error" "$W/pytest_cuda.txt" | tail -12; pack
  timeout 100 $B --dim 2 --n 10000000 --steps 200 --force-pass scatter pairs --json "$W/p1e7.json" 2>&1 \
    | grep -v "^Module" | tail -2 | tee -a "$W/bench.txt"
  timeout 100 $B --dim 3 --n 4000000 --steps 200 --force-pass scatter pairs --json "$W/p4e6.json" 2>&1 \
    | grep -v "^Module" | tail -2 | tee -a "$W/bench.txt"
  timeout 60 python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --rebuild-every 20 --output-every 100 \
    --force-pass pairs > "$W/prof_pairs.txt" 2>&1; grep -v "^Module" "$W/prof_pairs.txt" | grep -A 6 "=="
  timeout 90 python3 tools/bench_startup.py --scene configs/hopper2d_ci.toml configs/hopper2d_seed.toml --device cuda:0 \
    --repeat 1 --json "$W/startup_cuda.json" 2>&1 | grep -v "^Module" | tail -6 | tee -a "$W/bench.txt"
  pack; cp "$W/pytest_cuda.txt" "$OUT/" ;;
esac
