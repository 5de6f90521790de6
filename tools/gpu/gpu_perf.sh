#!/usr/bin/env bash
# GPU session B (performance issue): CUDA tests, the step benchmark with captured blocks on/off
# side by side, a per-kernel profile, and the seed hopper's wall time. Results in $OUT.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
B="python3 -m warpdem bench --device cuda:0"
for g in off on; do
  $B --dim 2 --n 12000 100000 1000000 --steps 400 --rebuild-every 0 --output-every 400 --graphs $g --json "$OUT/b2n_$g.json" 2>&1 | tee -a "$OUT/bench.txt"
  $B --dim 2 --n 12000 1000000 --steps 400 --rebuild-every 20 --graphs $g --json "$OUT/b2f_$g.json" 2>&1 | tee -a "$OUT/bench.txt"
done
$B --dim 2 3 --n 1000000 --steps 400 --rebuild-every 0 --output-every 400 --energy off --json "$OUT/b_noenergy.json" 2>&1 | tee -a "$OUT/bench.txt"
$B --dim 2 --n 12000 --steps 2000 --rebuild-every 0 --output-every 2000 --graph-block 64 --json "$OUT/b_blk64.json" 2>&1 | tee -a "$OUT/bench.txt"
$B --dim 2 --n 10000000 --steps 200 --rebuild-every 0 --output-every 200 --json "$OUT/b2_1e7.json" 2>&1 | tee -a "$OUT/bench.txt"
$B --dim 3 --n 12000 1000000 4000000 --steps 200 --rebuild-every 0 --output-every 200 --json "$OUT/b3n.json" 2>&1 | tee -a "$OUT/bench.txt"
python3 tools/profile_step.py --dim 2 3 --n 1000000 --steps 200 --rebuild-every 0 --output-every 200 --json "$OUT/prof_nat.json" 2>&1 | tee "$OUT/prof.txt"
timeout 200 python3 -m pytest -q -k cuda tests/verification tests/stability -p no:cacheprovider 2>&1 | tail -15 | tee "$OUT/pytest_cuda.txt"
( time timeout 240 python3 -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) 2>&1 | tail -5 | tee "$OUT/seed.txt"
python3 - "$OUT/seed/results.json" <<'PY' 2>&1 | tee -a "$OUT/seed.txt"
import json, sys
d = json.load(open(sys.argv[1]))
print({k: d.get(k) for k in ("status", "device", "particles", "steps", "wall_s", "t_open_s", "t_end_s")})
for k in ("flow_rate", "arch", "model", "perf", "comparison"):
    print(k, json.dumps(d.get(k))[:1500])
PY
rm -f "$OUT/seed/crossings.csv" "$OUT/seed/series.csv"
