#!/usr/bin/env bash
# Session-3 GPU call A (nothing in it is timed): the CUDA half of the verification and stability
# suites, side by side with the arch-vs-DEM sweep (issue 9) on 6 Dask workers sharing the GPU.
# On the GPU machine, from a checkout, after warp (/tmp/site) and dask (/tmp/.dask_site) are there:
#     bash tools/gpu/gpu_s3_a.sh
# Under $OUT: pytest_cuda.txt, and the sweep's files (see tools/gpu/gpu_sweep.sh), 8 files at most.
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; date -u; } > "$OUT/pytest_cuda.txt"
( PYTHONPATH=/tmp/site:$PWD timeout "${TEST_LIMIT_S:-420}" python3 -m pytest -q -k cuda -p no:cacheprovider \
    -W ignore::RuntimeWarning tests/verification tests/stability >> "$OUT/pytest_cuda.txt" 2>&1
  echo "pytest exit status $?" >> "$OUT/pytest_cuda.txt" ) &
tests=$!
PYTHONPATH=/tmp/site:/tmp/.dask_site:$PWD BUDGET_S=${SWEEP_BUDGET_S:-470} WORKERS_PER_GPU=${WORKERS_PER_GPU:-1} \
  bash tools/gpu/gpu_sweep.sh > /dev/null 2>&1
echo "sweep exit status $?"
wait "$tests"
tail -25 "$OUT/pytest_cuda.txt"
tail -30 "$OUT/sweep.log"
