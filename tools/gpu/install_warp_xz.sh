#!/usr/bin/env bash
# Run ON the GPU machine in the second call (call 1 copied .wx1/part.00 to /tmp/wx): joins the parts, checks the
# sha256, unpacks warp into /tmp/site with Python's lzma and tarfile (no xz binary needed) and imports it.
# Then: export PYTHONPATH=/tmp/site:$PWD   (see tools/gpu/stage_warp_xz.sh; WX_DIR and SITE_DIR override the two
# folders, for tests/unit/test_gpu_wheel_xz.py)
set -euo pipefail
wx="${WX_DIR:-/tmp/wx}" site="${SITE_DIR:-/tmp/site}"
mkdir -p "$wx" "$site"
cp .wx2/part.* "$wx/"
cat "$wx/part.00" "$wx/part.01" > "$wx/warp.tar.xz"
echo "$(cat .wx2/SHA256)  $wx/warp.tar.xz" | sha256sum -c -
python3 -c "import sys, tarfile; tarfile.open(sys.argv[1], 'r:xz').extractall(sys.argv[2], filter='data')" \
  "$wx/warp.tar.xz" "$site"
PYTHONPATH="$site" python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, wp.get_cuda_device_count(), 'CUDA device(s)')"
