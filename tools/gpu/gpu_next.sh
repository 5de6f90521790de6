#!/usr/bin/env bash
# What sessions 3-4 left for the GPU machine, in priority order (each part fits one 10-minute call;
# run with PART=tests|sweep|accuracy|profile, after the warp install of ../shared/gpu/README.md).
#   tests:    the CUDA cases not yet run on the current code: the EPSD rebuild test in deterministic
#             mode (issue 7), the 1:10 packing at the packed step limit and the chatter test, the
#             CPU-CUDA agreement test (issue 6), the engine contracts, and the CUDA half of the whole
#             verification + stability suites after that (~200 s on a warm H100 kernel cache).
#   sweep:    (done: session 4 ran the last 12 runs of configs/sweeps/arch_vs_dem.toml on the CPU; kept
#             for reruns) resumes from docs/sweeps/arch_vs_dem/arch_vs_dem.tar.gz, ONE worker per GPU
#             (several time-slice the GPU and run slower together), needs /tmp/.dask_site (gpu_sweep.sh --stage).
#   accuracy: the 4 runs left of the seed-scene study (docs/accuracy/seed_gpu/results.jsonl).
#   profile:  the gather force pass per kernel (tools/profile_step.py --force-pass gather), 2D and 3D.
#   graphs:   (session 5, issue 8) captured blocks that survive a changing particle count: the seed hopper with
#             numerics.graph_block 0 and 32, and the bench at small N with graphs off/on (~5 min).
#   maxreg:   (session 5's next step, issue 8) the force kernel with its registers capped for occupancy
#             (WARPDEM_FORCES_MAXREG = 0 | 80 | 64, in turn; offline ptxas: docs/kernel_resources_sm90*.json).
# Results under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
case "${PART:-tests}" in
tests)
  nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/pytest_cuda.txt"
  timeout 250 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k cuda \
    "tests/verification/test_rolling_resistance.py::test_epsd_rolling_springs_survive_rebuilds_and_books_close" \
    tests/stability/test_stability_polydisperse.py tests/stability/test_stability_chatter.py \
    tests/verification/test_engine_contracts.py >> "$OUT/pytest_cuda.txt" 2>&1
  timeout 60 python3 -m pytest -q -p no:cacheprovider -rs tests/stability/test_stability_devices.py >> "$OUT/pytest_cuda.txt" 2>&1
  timeout 240 python3 -m pytest -q -p no:cacheprovider -W ignore::RuntimeWarning -k cuda tests/verification tests/stability \
    >> "$OUT/pytest_cuda.txt" 2>&1
  tail -20 "$OUT/pytest_cuda.txt" ;;
sweep)
  mkdir -p .sweep_resume && cp docs/sweeps/arch_vs_dem/arch_vs_dem.tar.gz .sweep_resume/
  PYTHONPATH=/tmp/site:/tmp/.dask_site:$PWD RESUME_TAR=.sweep_resume/arch_vs_dem.tar.gz WORKERS_PER_GPU=1 \
    BUDGET_S=${BUDGET_S:-480} bash tools/gpu/gpu_sweep.sh ;;
accuracy)
  mkdir -p "$OUT/acc" && cp docs/accuracy/seed_gpu/results.jsonl "$OUT/acc/"
  python3 -W ignore::RuntimeWarning -m warpdem study accuracy configs/hopper2d_seed.toml --device cuda:0 \
    --out "$OUT/acc" --quiet --set run.discharge_max_s=1.3 --dt-fraction 0.1 0.05 --stiffness 1 0.1 \
    --precision float32 float64 --window-s 1.0 --seeds 7 8 --experiment-q 6.22e-3 \
    --experiment-inputs 0.00227 0.025 25.3 0.35 --budget-s 420 2>&1 | tail -8
  rm -rf "$OUT/acc/runs" ;;
profile)
  python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --rebuild-every 0 --output-every 200 \
    --force-pass gather --json "$OUT/prof_gather.json" 2>&1 | tee "$OUT/prof_gather.txt"
  python3 -m warpdem bench --device cuda:0 --dim 2 3 --n 1000000 --steps 200 --rebuild-every 0 \
    --output-every 200 --force-pass scatter gather --repeat 2 --json "$OUT/bench_gather.json" 2>&1 | tail -6 ;;
graphs)
  for g in off on off on; do
    python3 -m warpdem bench --device cuda:0 --n 12000 100000 1000000 --steps 400 --graphs $g \
      --json "$OUT/graphs_bench_$g.json" 2>&1 | grep -v "^Module" | tail -3
  done
  for gb in 32 0; do
    ( time timeout 200 python3 -m warpdem run --device cuda:0 --quiet --set numerics.graph_block=$gb \
      --out "/tmp/seed_g$gb" ) > "$OUT/seed_g$gb.txt" 2>&1
    python3 -c "import json; d=json.load(open('/tmp/seed_g$gb/results.json')); print($gb, d.get('status'), d.get('steps'), d.get('wall_s'))" \
      | tee -a "$OUT/seed_g$gb.txt"
  done ;;
maxreg)
  for cap in 0 80 64 0 80 64; do
    echo "WARPDEM_FORCES_MAXREG=$cap" | tee -a "$OUT/maxreg.txt"
    WARPDEM_FORCES_MAXREG=$cap timeout 60 python3 -m warpdem bench --device cuda:0 --dim 2 3 --n 1000000 --steps 200 \
      --json "$OUT/maxreg_$cap.json" 2>&1 | grep -v "^Module" | tail -2 | tee -a "$OUT/maxreg.txt"
  done ;;
esac
