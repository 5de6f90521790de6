#!/usr/bin/env bash
# Session-3 GPU call B (timed: nothing else runs on the GPU): the seed hopper to the end (issue 4;
# its wall time for issue 8), the cost of deterministic mode (issue 7), and the cost of MCAP
# recording at 60 fps of simulated time (issue 5). On the GPU machine, from a checkout, with warp
# in /tmp/site and the recorder's packages in /tmp/.recdeps:   bash tools/gpu/gpu_s3_b.sh
# Under $OUT: seed/{results.json,profile.png,forcechains.png,...}, seed.txt, determinism.txt,
# gpu_recording.log, bench_recording_60fps.json, bench_recording_600fps.json.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/seed.txt"
( time timeout 200 python3 -W ignore::RuntimeWarning -m warpdem run --device cuda:0 --out "$OUT/seed" --quiet ) >> "$OUT/seed.txt" 2>&1
python3 - "$OUT/seed/results.json" <<'PY' 2>&1 | tee -a "$OUT/seed.txt"
import json, sys
d = json.load(open(sys.argv[1]))
print({k: d.get(k) for k in ("status", "device", "particles", "steps", "wall_s", "t_open_s", "t_end_s")})
for k in ("flow_rate", "arch", "model", "perf", "books", "comparison", "energy", "profile"):
    print(k, json.dumps(d.get(k))[:1500])
PY
rm -f "$OUT/seed/crossings.csv" "$OUT/seed/series.csv" "$OUT/seed/config.toml"
timeout 120 python3 tools/bench_determinism.py --device cuda:0 --dim 2 3 --n 12000 1000000 --steps 200 --graphs off > "$OUT/determinism.txt" 2>&1
tail -8 "$OUT/determinism.txt"
PYTHONPATH=/tmp/site:/tmp/.recdeps:$PWD bash tools/gpu/gpu_recording.sh > /dev/null 2>&1
tail -30 "$OUT/gpu_recording.log"
