#!/usr/bin/env bash
# GPU cost of recording force chains at the rate of a 60 fps replay (issue 5), MCAP only.
#
# Run ON THE GPU MACHINE from the repo root, after `bash tools/gpu/stage-recording-deps.sh` here and
# with .recdeps carried (run(carry=[".recdeps"])):
#     PYTHONPATH=/tmp/site:$PWD/.recdeps:$PWD bash tools/gpu/gpu_recording.sh
# About 3 minutes (hard limit 230 s for the benchmarks). What it does:
#   1. the seed scene (configs/hopper2d_seed.toml, 12,000 discs) shortened to
#      run.discharge_max_s = DISCHARGE_S [0.8] (settling ~0.94 s + 0.8 s of discharge), run with no
#      recorder and with MCAP recording every 1/60 s of simulated time (a real-time 60 fps
#      replay: all streams, unthinned), interleaved, best of 2, after a short warm-up run;
#   2. if time is left: the same at every 1/600 s (60 fps in 10x slow motion), best of 1 (after
#      its own warm-up: a fresh process's first run is slower, which would flatter the recorder).
# Results under $OUT: gpu_recording.log (the tables), bench_recording_60fps.json,
# bench_recording_600fps.json (every run's wall time, frames, MB, write/copy/read ms per frame).
# The number for docs/recording.md is the "overhead %" of the mcap row at 60 fps (target < 20 %).
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
log="$OUT/gpu_recording.log"
DISCHARGE_S=${DISCHARGE_S:-0.8}
DEVICE=${DEVICE:-cuda:0}                       # DEVICE=cpu SCENE=configs/hopper2d_ci.toml DISCHARGE_S=0.15:
SCENE=${SCENE:-configs/hopper2d_seed.toml}     # a dry run of this script on any machine
export XDG_CONFIG_HOME=/tmp/warpdem_xdg XDG_DATA_HOME=/tmp/warpdem_xdg
{
  date -u
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
  python3 - <<'PY'
import sys
import mcap, zstandard, warp
print("python", sys.version.split()[0], "| mcap", mcap.__version__, "| zstandard", zstandard.__version__,
      "| warp", warp.__version__)
PY
} 2>&1 | tee "$log"
start=$SECONDS
timeout 170 python3 tools/bench_recording.py "$SCENE" --device "$DEVICE" \
  --set "run.discharge_max_s=$DISCHARGE_S" --modes none mcap --repeat 2 \
  --json "$OUT/bench_recording_60fps.json" 2>&1 | grep -v "RuntimeWarning\|diag = sim" | tee -a "$log"
left=$((230 - (SECONDS - start)))
if (( left > 70 )); then
  timeout "$left" python3 tools/bench_recording.py "$SCENE" --device "$DEVICE" \
    --set "run.discharge_max_s=$DISCHARGE_S" --modes none mcap --repeat 1 --speed 0.1 \
    --json "$OUT/bench_recording_600fps.json" 2>&1 | grep -v "RuntimeWarning\|diag = sim" | tee -a "$log"
else
  echo "skipped the 1/600 s rate: $left s left" | tee -a "$log"
fi
echo "total $((SECONDS - start)) s" | tee -a "$log"
