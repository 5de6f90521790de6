#!/usr/bin/env bash
# Stage the warp-lang wheel for the GPU machine in TWO calls instead of three (run here, from the repository root).
#
# ../shared/gpu/stage-warp.sh splits the wheel (149 MB, zip-deflated) into three ~50 MB parts, one per call. Packed
# as tar.xz (xz -9e) the same files are ~101 MB (warp.so 285 MB -> 78 MB, warp-clang.so 66 MB -> 19 MB), so two
# parts of ~51 MB fit with the working tree (~10 MB) under a call's 64 MiB: one call fewer in which a machine can be
# taken back, and the work can start in the second call. Packing takes ~4-5 min of this machine's two cores.
#
# usage: bash tools/gpu/stage_warp_xz.sh        (after ../shared/gpu/stage-warp.sh has filled .wc1 .wc2 .wc3)
# then:  call 1, carry [".wx1"]:  mkdir -p /tmp/wx && cp .wx1/part.* /tmp/wx/
#        call 2, carry [".wx2"]:  bash .wx2/install_warp_xz.sh && export PYTHONPATH=/tmp/site:$PWD && <GPU work>
set -euo pipefail
root="$(git rev-parse --show-toplevel)"
cd "$root"
name="$(cat .wc3/WHEEL_NAME)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
cat .wc1/part.* .wc2/part.* .wc3/part.* > "$tmp/$name"
echo "$(cat .wc3/SHA256)  $tmp/$name" | sha256sum -c - >/dev/null
mkdir "$tmp/site"
python3 -c "import sys, zipfile; zipfile.ZipFile(sys.argv[1]).extractall(sys.argv[2])" "$tmp/$name" "$tmp/site"
# (the examples' and tests' assets are not needed to run warp)
rm -rf "$tmp/site/warp/examples/assets" "$tmp/site/warp/tests/assets"
tar -C "$tmp/site" -cf - . | xz -T2 -9e > "$tmp/warp.tar.xz"
for d in .wx1 .wx2; do
  grep -qxF "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >> .git/info/exclude
  rm -rf "$d"; mkdir -p "$d"
done
half=$(( ($(stat -c %s "$tmp/warp.tar.xz") + 1) / 2 ))
( cd "$tmp" && split -b "$half" -d warp.tar.xz part. )
mv "$tmp"/part.00 .wx1/; mv "$tmp"/part.01 .wx2/
sha256sum "$tmp/warp.tar.xz" | cut -d' ' -f1 > .wx2/SHA256
echo "$name" > .wx2/WHEEL_NAME
cp tools/gpu/install_warp_xz.sh .wx2/
du -b .wx1/part.00 .wx2/part.01
echo "staged $name as tar.xz in .wx1 .wx2 (sha256 $(cat .wx2/SHA256))"
