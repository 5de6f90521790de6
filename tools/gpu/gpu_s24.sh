#!/usr/bin/env bash
# Session 24 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md); each part packs its results
# into $OUT as it goes (calls may be cut short). PART takes several parts, run in order:
#   PART=q:    the CUDA tests of change 64 (the books in integrate): packed records, the feature books, the force
#              passes, warp_book                                                                          (~2 min)
#   PART=env:  this tree's knobs, interleaved, R rounds: 2D 1e6 (400 steps) default / BOOKS_IN_INTEGRATE=0 (change
#              64 off) / blocks of 128 / blocks of 64; 3D 1e6 (200 steps) default / change 64 off          (~3 min)
#   PART=env2: change 65, the force passes in blocks of 128: 2D 1e6 default / FORCES_BLOCK_DIM=0 (256) / 96 / 160 / both
#              changes off; 3D 1e6 default / 256; R rounds; then 2D 1e7 default / 256                   (~5 min)
#   PART=ab:   small N against the session-22 tree (_ab/d8c2d30, tools/ab_trees.py): 2D 1e5 (200 steps), 3 rounds;
#              then the seed hopper to drained, this tree and _ab/d8c2d30 one after the other            (~3 min)
#   PART=cuda: the whole suite's CUDA cases (pytest -k cuda; CT seconds)                                  (~5 min)
#   PART=t:    the closing table on the defaults (tools/gpu/gpu_s19.sh PART=t)                                (~2.5 min)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
seed() {  # seed <label> <PYTHONPATH head>: the seed hopper to drained, one summary line
  local W=$1 L=$2 H=$3
  PYTHONPATH=$H:/tmp/site:$PWD timeout 150 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed_$L" \
    configs/hopper2d_seed.toml > "$W/seed_$L.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$L/results.json')); f=d['flow_rate'] or {}; \
print('seed $L', d['status'], d['steps'], round(d['wall_s'], 2), round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', \
f.get('particles_per_s'), f.get('particles_per_s_err'), d.get('energy', {}).get('residual_relative'))"
  cp "$W/seed_$L/results.json" "$W/seed_${L}_results.json"; rm -rf "$W/seed_$L"
}
bench_row() {  # bench_row <dir> "<VAR=VALUE ...>" <dim> <n> <steps> <suffix>: one bench row, labelled by its knobs
  local W=$1 cfg=$2 D=$3 N=$4 S=$5 X=$6
  env $cfg timeout 90 python3 -m warpdem bench --device cuda:0 --dim "$D" --n "$N" --steps "$S" \
    --json "$W/b${D}_${cfg//[= ]/_}$X.json" 2>&1 | grep -E "^ +$D " | sed "s/^/$cfg: /"
}
for P in ${PART:?set PART}; do case "$P" in
q)
  W=/tmp/s24_q; mkdir -p "$W"
  timeout ${QT:-200} python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_packed_acc.py \
    tests/verification/test_feature_energy_books.py tests/unit/test_warp_book.py tests/verification/test_force_pass.py \
    > "$W/t_q.txt" 2>&1
  tail -8 "$W/t_q.txt"; tar czf "$OUT/s24_q.tgz" -C "$W" . ;;
env)
  W=/tmp/s24_e; mkdir -p "$W"
  for r in $(seq ${R:-2}); do
    for cfg in X=0 WARPDEM_BOOKS_IN_INTEGRATE=0 WARPDEM_BLOCK_DIM=128 WARPDEM_BLOCK_DIM=64; do
      bench_row "$W" "$cfg" 2 1000000 400 "_$r"; done
    for cfg in X=0 WARPDEM_BOOKS_IN_INTEGRATE=0; do bench_row "$W" "$cfg" 3 1000000 200 "_$r"; done
    tar czf "$OUT/s24_e.tgz" -C "$W" .
  done ;;
env2)  # change 65: the force passes' own block size (default 128), against 256 and others; 2D 1e7 and 3D 1e6 too
  W=/tmp/s24_e2; mkdir -p "$W"
  for r in $(seq ${R:-2}); do
    for cfg in X=0 WARPDEM_FORCES_BLOCK_DIM=0 WARPDEM_FORCES_BLOCK_DIM=96 WARPDEM_FORCES_BLOCK_DIM=160 \
        "WARPDEM_BOOKS_IN_INTEGRATE=0 WARPDEM_FORCES_BLOCK_DIM=0"; do bench_row "$W" "$cfg" 2 1000000 400 "_$r"; done
    for cfg in X=0 WARPDEM_FORCES_BLOCK_DIM=0; do bench_row "$W" "$cfg" 3 1000000 200 "_$r"; done
    tar czf "$OUT/s24_e2.tgz" -C "$W" .
  done
  for cfg in X=0 WARPDEM_FORCES_BLOCK_DIM=0; do bench_row "$W" "$cfg" 2 10000000 200 e7; done
  tar czf "$OUT/s24_e2.tgz" -C "$W" . ;;
ab)
  W=/tmp/s24_ab; mkdir -p "$W"
  timeout 200 python3 tools/ab_trees.py run --rounds ${AB_ROUNDS:-3} --json "$W/ab2d_1e5.json" -- --device cuda:0 \
    --dim 2 --n 100000 --steps 200 2>&1 | grep -v "^Module" | tail -6
  tar czf "$OUT/s24_ab.tgz" -C "$W" .
  seed "$W" this "$PWD"; tar czf "$OUT/s24_ab.tgz" -C "$W" .
  seed "$W" d8c2d30 "$PWD/_ab/d8c2d30"; tar czf "$OUT/s24_ab.tgz" -C "$W" . ;;
cuda)
  W=/tmp/s24_c; mkdir -p "$W"
  timeout ${CT:-420} python3 -m pytest -q -p no:cacheprovider --tb=short -rf -o faulthandler_timeout=300 -k cuda \
    ${CFILES:-tests} > "$W/t_cuda.txt" 2>&1
  tail -15 "$W/t_cuda.txt"; tar czf "$OUT/s24_c.tgz" -C "$W" . ;;
t)
  PART=t bash tools/gpu/gpu_s19.sh
  cp /tmp/s19_t/*.json "$OUT/" 2>/dev/null; tar czf "$OUT/s24_t.tgz" -C /tmp/s19_t . ;;
esac; done
