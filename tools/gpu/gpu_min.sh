#!/usr/bin/env bash
# Short closing GPU call (little device time left): the CUDA cases of the tests changed or added
# in session 2, then the seed hopper. Results in $OUT (partial results come back if cut short).
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
cd tests/verification
timeout 140 python3 -m pytest -q -k cuda -p no:cacheprovider --rootdir=../.. test_normal_impact.py \
  test_restart.py test_cuda_determinism.py test_hertz_impact.py test_local_damping.py \
  test_rolling_resistance.py test_moving_walls.py test_feature_energy_books.py test_graph_blocks.py \
  > "$OUT/pytest_cuda.txt" 2>&1
cd ../..
tail -12 "$OUT/pytest_cuda.txt"
( time timeout 150 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) > "$OUT/seed.txt" 2>&1
rm -f "$OUT/seed/crossings.csv"
tail -3 "$OUT/seed.txt"
