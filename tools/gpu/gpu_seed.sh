#!/usr/bin/env bash
# GPU session, part 2: the seed hopper to the end and the step benchmark at large N.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
( time timeout 420 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) 2>&1 | grep -v "RuntimeWarning\|diag = sim" | tail -5
python3 - "$OUT/seed/results.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
print({k: d[k] for k in ("status", "device", "particles", "steps", "wall_s", "t_open_s", "t_end_s", "note")})
print("flow", d["flow_rate"]); print("arch", d["arch"]); print("model", d["model"])
PY
rm -f "$OUT/seed/crossings.csv" "$OUT/seed/config.toml"
python3 tools/bench_step.py --device cuda:0 --dim 2 3 --n 12000 1000000 --steps 400 --json "$OUT/bench_after.json"
