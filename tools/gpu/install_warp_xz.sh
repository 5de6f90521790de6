#!/usr/bin/env bash
# Run ON the GPU machine in the second call (call 1 copied .wx1/part.00 to /tmp/wx): joins the parts, checks the
# sha256, unpacks warp into /tmp/site with Python's lzma and tarfile (no xz binary needed) and imports it.
# Then: export PYTHONPATH=/tmp/site:$PWD   (see tools/gpu/stage_warp_xz.sh)
set -euo pipefail
mkdir -p /tmp/wx /tmp/site
cp .wx2/part.* /tmp/wx/
cat /tmp/wx/part.00 /tmp/wx/part.01 > /tmp/wx/warp.tar.xz
echo "$(cat .wx2/SHA256)  /tmp/wx/warp.tar.xz" | sha256sum -c -
python3 -c "import sys, tarfile; tarfile.open(sys.argv[1], 'r:xz').extractall(sys.argv[2], filter='data')" \
  /tmp/wx/warp.tar.xz /tmp/site
PYTHONPATH=/tmp/site python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, wp.get_cuda_device_count(), 'CUDA device(s)')"
