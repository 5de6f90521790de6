#!/usr/bin/env bash
# GPU session A: the CUDA tests of the engine and a per-kernel profile of the step. Results in $OUT.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
python3 tools/profile_step.py --dim 2 --n 12000 1000000 --steps 200 --json "$OUT/prof2d.json" 2>&1 | tee "$OUT/prof2d.txt"
python3 tools/profile_step.py --dim 3 --n 1000000 --steps 200 --json "$OUT/prof3d.json" 2>&1 | tee "$OUT/prof3d.txt"
python3 tools/profile_step.py --dim 2 --n 1000000 --steps 400 --rebuild-every 0 --output-every 400 --json "$OUT/prof2d_nat.json" 2>&1 | tee "$OUT/prof2d_nat.txt"
timeout 300 python3 -m pytest -q -k cuda tests/verification tests/stability tests/unit -p no:cacheprovider 2>&1 | tail -30 | tee "$OUT/pytest_cuda.txt"
