#!/usr/bin/env bash
# Issue 7 (contact models) on the GPU machine (no network): the new verification tests on cuda:0
# (the device fixture runs each test on cpu and cuda:0; -k cuda keeps the GPU half), i.e.
# Hertz-Mindlin impacts (Chung-Ooi, restitution), local damping, rolling resistance (models A and
# C, rolling springs across rebuilds), moving walls, the energy books of each feature and the
# feature-pruning contract; then the seed scene's bit-for-bit graph test (moving walls switch the
# step graphs off, everything else must keep them). Results under $OUT.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
timeout 500 python3 -m pytest -q -p no:cacheprovider -k "cuda" \
    tests/verification/test_hertz_impact.py tests/verification/test_local_damping.py \
    tests/verification/test_rolling_resistance.py tests/verification/test_moving_walls.py \
    tests/verification/test_feature_energy_books.py tests/verification/test_engine_contracts.py \
    tests/verification/test_graph_blocks.py 2>&1 | tail -15 | tee "$OUT/pytest_cuda_contact_models.txt"
