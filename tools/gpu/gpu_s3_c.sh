#!/usr/bin/env bash
# Session-3 GPU call C (after warp is installed in /tmp/site): the CUDA tests of this session's code
# (rotating drum, gather force pass, EPSD rebuild test in deterministic mode, wall books, engine
# contracts), the gather-vs-scatter force pass side by side at 1e6 (issue 8), then the accuracy
# study on the seed scene (issue 6) until the call's budget is spent, then (if time is left) the
# device axis on the reduced scene. Under $OUT (7 files): pytest_cuda.txt, bench_gather.txt, startup_cuda.json,
# bench_gather.json, acc/results.jsonl, acc/report.md, acc/accuracy.png.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT/acc"
T_END=$(( SECONDS + ${CALL_BUDGET_S:-420} ))
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; git rev-parse --short HEAD 2>/dev/null; } > "$OUT/pytest_cuda.txt"
timeout "${TEST_LIMIT_S:-150}" python3 -m pytest -q -k cuda -p no:cacheprovider -W ignore::RuntimeWarning \
  tests/verification/test_rotating_drum.py tests/verification/test_force_pass.py \
  tests/verification/test_rolling_resistance.py tests/verification/test_engine_contracts.py \
  tests/stability/test_stability_polydisperse.py tests/stability/test_stability_chatter.py ${EXTRA_TESTS:-} >> "$OUT/pytest_cuda.txt" 2>&1
echo "pytest exit status $?" >> "$OUT/pytest_cuda.txt"
tail -6 "$OUT/pytest_cuda.txt"
timeout 100 python3 -m warpdem bench --device cuda:0 --dim 2 3 --n 1000000 --steps 200 --rebuild-every 0 \
  --output-every 200 --force-pass scatter gather --repeat 1 --json "$OUT/bench_gather.json" > "$OUT/bench_gather.txt" 2>&1
tail -12 "$OUT/bench_gather.txt"
timeout 60 python3 tools/bench_startup.py --device cuda:0 --repeat 1 --json "$OUT/startup_cuda.json" 2>&1 | tail -4
left=$(( T_END - SECONDS - 45 ))
echo "accuracy study: $left s"
python3 -W ignore::RuntimeWarning -m warpdem study accuracy configs/hopper2d_seed.toml --device cuda:0 \
  --out "$OUT/acc" --quiet --set run.discharge_max_s=1.3 --dt-fraction 0.1 0.05 --stiffness 1 0.1 \
  --precision float32 float64 --window-s 1.0 --seeds 7 8 \
  --experiment-q 6.22e-3 --experiment-inputs 0.00227 0.025 25.3 0.35 --budget-s "$left" 2>&1 | tail -25
rm -rf "$OUT/acc/runs"
