#!/usr/bin/env bash
# Final GPU check of a session: the engine's verification suite on cuda:0 (and cpu), then
# the seed hopper to the end. Results under $OUT.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
timeout 240 python3 -m pytest -q tests/verification -p no:cacheprovider -k "cuda" 2>&1 | tail -6 | tee "$OUT/pytest_cuda_final.txt"
( time timeout 280 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) 2>&1 | grep -v "RuntimeWarning\|diag = sim" | tail -4
python3 - "$OUT/seed/results.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
print({k: d[k] for k in ("status", "device", "particles", "steps", "wall_s", "t_open_s", "t_end_s")})
print("flow", d["flow_rate"]); print("arch", d["arch"]); print("model", d["model"])
PY
rm -f "$OUT/seed/crossings.csv" "$OUT/seed/config.toml" "$OUT/seed/series.csv"
