#!/usr/bin/env bash
# Session-2 closing GPU call: the CUDA tests (engine, contact models, restart, determinism,
# stability), the seed hopper end to end, the determinism cost. Results in $OUT.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
timeout 210 python3 -m pytest -q -k cuda tests/verification tests/stability -p no:cacheprovider -x 2>&1 | tail -25 > "$OUT/pytest_cuda.txt"
cat "$OUT/pytest_cuda.txt" | tail -8
( time timeout 170 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) > "$OUT/seed.txt" 2>&1
python3 - "$OUT/seed/results.json" <<'PY' 2>&1 | tee -a "$OUT/seed.txt"
import json, sys
d = json.load(open(sys.argv[1]))
print({k: d.get(k) for k in ("status", "steps", "wall_s", "t_open_s", "t_end_s")})
for k in ("flow_rate", "arch", "model", "perf", "books", "comparison", "energy"):
    print(k, json.dumps(d.get(k))[:1400])
PY
rm -f "$OUT/seed/crossings.csv"
timeout 60 python3 tools/bench_determinism.py --device cuda:0 --dim 2 --n 12000 1000000 --steps 200 2>&1 | tail -8 > "$OUT/determinism.txt"
cat "$OUT/determinism.txt"
