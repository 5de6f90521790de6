#!/usr/bin/env bash
# Stage the MCAP recorder's packages for the GPU machine (no network there, no mcap installed).
#
# HERE (with network), from the repo root:   bash tools/gpu/stage-recording-deps.sh [DIR]
#   pip-installs, for the GPU machine's Python (PY_VERSION, default 3.12, x86-64 manylinux
#   wheels only, no compiling), into DIR [.recdeps] (git-ignored):
#     mcap 1.6.0 (pure Python) + what it imports: zstandard 0.26.0 (zstd chunks, the default)
#     and lz4 4.4.5 (lz4 chunks): about 25 MB unpacked.
#   rerun-sdk is NOT staged: its wheel (viewer binary + bindings, ~500 MB installed here) is far
#   over the ~50 MB a carried folder may take, so the GPU measurement is MCAP only.
# THERE: carry DIR (run(carry=[".recdeps"])) and put it on PYTHONPATH:
#   PYTHONPATH=/tmp/site:$PWD/.recdeps:$PWD bash tools/gpu/gpu_recording.sh
set -euo pipefail
dir="${1:-.recdeps}"
py="${PY_VERSION:-3.12}"
rm -rf "$dir"
python3 -m pip install -q --no-deps --only-binary=:all: --python-version "$py" --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  --no-compile --target "$dir" "mcap==1.6.0" "zstandard==0.26.0" "lz4==4.4.5"
find "$dir" -depth \( -name tests -o -name __pycache__ \) -type d -exec rm -rf {} +
du -sh "$dir"
ls "$dir"
