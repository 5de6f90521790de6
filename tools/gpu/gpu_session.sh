#!/usr/bin/env bash
# One GPU session's work (run on the device machine after warp is installed, see
# ../shared/gpu/README.md): the test suite on cuda:0 and the step benchmark. Results in $OUT.
# usage: bash tools/gpu/gpu_session.sh [quick]
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
python3 -m pytest -q -x tests/verification tests/unit -p no:cacheprovider 2>&1 | tail -40 | tee "$OUT/pytest_cuda.txt"
if [ "${1:-}" = quick ]; then
  python3 tools/bench_step.py --device cuda:0 --dim 2 --n 10000 100000 1000000 --steps 200 --json "$OUT/bench2d.json"
  python3 tools/bench_step.py --device cuda:0 --dim 3 --n 10000 100000 1000000 --steps 200 --json "$OUT/bench3d.json"
else
  python3 tools/bench_step.py --device cuda:0 --dim 2 --n 10000 100000 1000000 10000000 --steps 400 --json "$OUT/bench2d.json"
  python3 tools/bench_step.py --device cuda:0 --dim 3 --n 10000 100000 1000000 4000000 --steps 400 --json "$OUT/bench3d.json"
fi
# the seed hopper (12,000 discs, full discharge) on the GPU: wall time to result
timeout 300 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet; echo "seed run rc=$?"
python3 - "$OUT/seed/results.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
print({k: d[k] for k in ("status", "device", "particles", "steps", "wall_s", "t_open_s", "t_end_s")})
print("flow", d["flow_rate"]); print("arch", d["arch"]); print("model", d["model"])
PY
rm -f "$OUT/seed/crossings.csv"
