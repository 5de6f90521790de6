#!/usr/bin/env bash
# The hopper validation runs on a GPU machine (no network): fill-height independence, 2D Beverloo
# scaling over D/d = 6-19 and the arch height against D (tests/integration/test_fill_height.py,
# test_beverloo_scaling.py), on cuda:0 (the CPU variants skip themselves where a GPU is present).
# The measured numbers go to $OUT/validation.json and $OUT/validation.md, the pytest log to
# $OUT/validation_pytest.txt. Run from the repository root:  OUT=/some/dir bash tools/gpu/gpu_validation.sh
set -uo pipefail
export PYTHONPATH="/tmp/site:$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
OUT="${OUT:-out}"
mkdir -p "$OUT"
export WARPDEM_VALIDATION_OUT="$OUT/validation.json"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$OUT/gpu.txt" 2>&1 || true
timeout 570 python3 -m pytest -m validation tests/integration -k 'beverloo or arch_vs_d or fill_height' -q -p no:cacheprovider \
    2>&1 | tee "$OUT/validation_pytest.txt"
rc=${PIPESTATUS[0]}
ls -l "$OUT"
exit "$rc"
