#!/usr/bin/env bash
# Session 9 GPU rounds for issue 8 (run after the warp install of ../shared/gpu/README.md). Session 8's PART=a
# (the sliced list against CSR) is tools/gpu/gpu_s8.sh at commit b24db6e; its results are docs/gpu_s8/a/.
#   PART=b:  the full pair list (change 19): the bench scatter against full at 1e6 (3D on 32 lanes, 2D on CSR);
#            the ladder's full-list rung and warpdem's full pass over the sliced list, 1e6             (~4 min)
#   PART=b2: the CUDA verification suite (-k cuda) with the 3D defaults (full pass, 32 lanes)      (~9 min)
#   PART=b3: the CUDA stability suite (-k cuda)                                                    (~5 min)
#   PART=c:  the bench at 1e7 (2D), 4e6 (3D), 1e5 and 1e6 (the scaling rows)                          (~3 min)
#   PART=d:  the seed hopper to drained on the defaults, skin 0.2 d (the default) and 0.4 d             (~4 min)
#   PART=f:  tools/profile_run.py on the seed hopper (host time per rebuild, per step), warm start (~4 min)
#   PART=e:  the CUDA force-pass and determinism tests with tracebacks (run first)                (~3 min)
# Every part is short so that a machine taken back loses one part; each packs into one tarball under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
W=/tmp/s9_${PART}; mkdir -p "$W"
B="python3 -m warpdem bench --device cuda:0"
pack() { tar czf "$OUT/s9_${PART}.tgz" -C "$W" . ; cp "$W/log.txt" "$OUT/" 2>/dev/null; }
log() { grep -v "^Module" | tee -a "$W/log.txt"; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$W/gpu.txt"
case "${PART:?set PART to b, b2, b3, c, d, e or f}" in
b)
  echo "bench 1e6: scatter against full (3D default lanes 32, 2D 1)" | tee -a "$W/log.txt"
  timeout 80 $B --dim 3 2 --n 1000000 --steps 200 --force-pass scatter full --json "$W/bench_full_1e6.json" 2>&1 \
    | log | tail -5; pack
  echo "force floor: the full-list rung and warpdem's full pass over the sliced list, 1e6" | tee -a "$W/log.txt"
  timeout 150 python3 tools/force_floor.py --device cuda:0 --dim 3 2 --n 1000000 --reps 20 \
    --only full_ell_books "sliced list 32" "full pass, sliced list 32" --json "$W/floor_b.json" 2>&1 | log; pack ;;
b2)
  # (session 9: the first try printed only progress dots before its 240 s timeout; now a file with -rf)
  echo "CUDA verification suite (3D on the full pass and 32 lanes by default)" | tee -a "$W/log.txt"
  timeout 540 python3 -m pytest -q -p no:cacheprovider --tb=line -rf -W ignore::RuntimeWarning -k cuda \
    tests/verification > "$W/verification.txt" 2>&1; tail -25 "$W/verification.txt" | tee -a "$W/log.txt"; pack ;;
b3)
  echo "CUDA stability suite" | tee -a "$W/log.txt"
  timeout 540 python3 -m pytest -q -p no:cacheprovider --tb=line -rf -W ignore::RuntimeWarning -k cuda \
    tests/stability > "$W/stability.txt" 2>&1; tail -25 "$W/stability.txt" | tee -a "$W/log.txt"; pack ;;
c)
  # (PART=b: the full pass loses to scatter at 1e6 in 3D and ties in 2D; the scaling rows run scatter only)
  echo "bench 2D 1e7, 3D 4e6, 1e5 (scatter, the defaults)" | tee -a "$W/log.txt"
  timeout 70 $B --dim 2 --n 10000000 --steps 100 --json "$W/bench_2d1e7.json" 2>&1 | log | tail -2; pack
  timeout 70 $B --dim 3 --n 4000000 --steps 100 --json "$W/bench_3d4e6.json" 2>&1 | log | tail -2; pack
  timeout 60 $B --dim 2 3 --n 100000 1000000 --steps 400 --json "$W/bench_1e5.json" 2>&1 | log | tail -5; pack
  # the full pass with books takes 141 registers in 3D (12.5 % occupancy; scatter 128, 25 %): capped at 128
  # (ptxas: 20 B spill stores, 25 %), against scatter in the same call
  echo "bench 3D 1e6, WARPDEM_FORCES_MAXREG=128: scatter and full" | tee -a "$W/log.txt"
  WARPDEM_FORCES_MAXREG=128 timeout 80 $B --dim 3 --n 1000000 --steps 200 --force-pass scatter full \
    --json "$W/bench_cap128.json" 2>&1 | log | tail -3; pack ;;
d)
  # the rebuild cadence is the seed hopper's host cost (session 6: 1.77 ms per rebuild, one per 17.6 steps):
  # the default skin (0.2 d) against 0.4 d (on this CPU the CI scene: 2814 -> 1498 rebuilds, 1.3x faster)
  for SK in ${SKINS:-0.2 0.4}; do
    echo "seed hopper to drained, skin_fraction $SK" | tee -a "$W/log.txt"
    ( time timeout 200 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed_$SK" \
        --set numerics.skin_fraction=$SK ) > "$W/seed_$SK.txt" 2>&1
    python3 -c "import json; d=json.load(open('$W/seed_$SK/results.json')); p=d['perf']; f=d['flow_rate'] or {}; \
print('seed', '$SK', d['status'], d['steps'], round(d['wall_s'], 1), p.get('rebuilds'), f.get('particles_per_s'))" \
      2>&1 | tee -a "$W/log.txt"
    rm -rf "$W/seed_$SK/frames" "$W/seed_$SK"/*.mcap "$W/seed_$SK"/*.rrd 2>/dev/null; pack
  done ;;
e)
  # the force passes on CUDA with the new 3D default, and the checkpoint users (session 9's defect)
  timeout 200 python3 -m pytest -q -p no:cacheprovider --tb=short -rf -k cuda tests/verification/test_force_pass.py \
    tests/verification/test_cuda_determinism.py > "$W/e.txt" 2>&1; tail -30 "$W/e.txt" | tee -a "$W/log.txt"; pack ;;
f)
  # the rebuild's host time after change 22 (session 7, H100: 1.35-1.44 ms per rebuild)
  timeout 200 python3 tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 \
    --json "$W/prof_run.json" 2>&1 | log | tail -25; pack
  # the warm start after change 23 (kernels made on first use; session 7: 2.52 s warm on CUDA)
  timeout 120 python3 tools/bench_startup.py --device cuda:0 --repeat 3 --json "$W/startup.json" 2>&1 | log | tail -4
  pack ;;
esac
