#!/usr/bin/env bash
# The GPU rounds shared by tools/gpu/gpu_s26.sh and later session scripts (sourced, with TAG set to the session's
# tag, e.g. s27): the seed hopper, A/B bench and CUDA-test helpers, and the parts every session may run:
#   x2:    2D scatter against full at 1e5, 3e5, 1e6                                                  (~1 min)
#   books: the energy books on / off side by side, 2D and 3D at 1e6, R rounds interleaved            (~2 min)
#   prof:  per-kernel GPU time at 2D and 3D 1e6 (tools/profile_step.py, 200 steps)                   (~1 min)
#   hprof: the host's Python time (cProfile) of the bench at 2D 12k, 4,000 steps                     (~1 min)
#   seed:  the seed hopper to drained on this tree (and with SEEDENV's knobs, if set)                 (~1 min each)
#   t:     the closing table on the defaults (tools/gpu/gpu_s19.sh PART=t)                                (~2.5 min)
# A session script runs its own parts first and hands any other to common_part, which fails on an unknown one.
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
seed() {  # seed <dir> <label> <PYTHONPATH head> [VAR=VALUE ...]: the seed hopper to drained, one summary line
  local W=$1 L=$2 H=$3; shift 3
  env "$@" PYTHONPATH=$H:/tmp/site:$PWD timeout 150 python3 -m warpdem run --device cuda:0 --quiet --out "$W/seed_$L" \
    configs/hopper2d_seed.toml > "$W/seed_$L.txt" 2>&1
  python3 -c "import json; d=json.load(open('$W/seed_$L/results.json')); f=d['flow_rate'] or {}; \
print('seed $L', d['status'], d['steps'], round(d['wall_s'], 2), round(1e6 * d['wall_s'] / d['steps'], 1), 'us/step', \
f.get('particles_per_s'), f.get('particles_per_s_err'), d.get('energy', {}).get('residual_relative'))"
  cp "$W/seed_$L/results.json" "$W/seed_${L}_results.json"; rm -rf "$W/seed_$L"
}
ab() {  # ab <label> <VAR> "<values>" <dim> "<N ...>" <steps>: the bench with VAR at each value, 2 rounds interleaved
  local L=$1 V=$2 VALS=$3 D=$4 NS=$5 S=$6 W=/tmp/${TAG:?}_$1; mkdir -p "$W"
  for r in 1 2; do
    for e in $VALS; do
      env "$V=$e" timeout 200 python3 -m warpdem bench --device cuda:0 --dim "$D" --n $NS --steps "$S" \
        --json "$W/${L}${D}_${e}_$r.json" 2>&1 | grep -E "^ +$D " | sed "s/^/$V=$e: /"
    done
    tar czf "$OUT/${TAG}_$L.tgz" -C "$W" .
  done
  python3 -c "import json, glob; [print(f, r['n'], '%.4g' % r['particle_steps_per_s'], r['rebuilds'], \
r.get('speculated_rebuilds'), r['captures_timed']) for f in sorted(glob.glob('$W/${L}${D}_*.json')) \
for r in json.load(open(f))['results']]"
}
cuda() {  # cuda <label> <dirs>: the CUDA cases of those test directories
  local W=/tmp/${TAG:?}_$1; mkdir -p "$W"
  timeout ${CT:-540} python3 -m pytest -v -p no:cacheprovider --tb=short -rfs -o faulthandler_timeout=300 -k cuda \
    $2 > "$W/t_cuda.txt" 2>&1  # (-v: a cut run still names every test it finished)
  echo "pytest rc $?"; grep -c PASSED "$W/t_cuda.txt"; grep -E "FAILED|ERROR" "$W/t_cuda.txt" | head; tail -12 "$W/t_cuda.txt"
  cp "$W/t_cuda.txt" "$OUT/t_cuda_$1.txt"
}
common_part() {  # common_part <part>: one of the parts above
  case "$1" in
  c1) cuda c1 "tests/integration tests/model tests/recording tests/stability" ;;
  c2) cuda c2 "tests/study tests/sweep tests/unit tests/verification" ;;
  c2a) cuda c2a "tests/verification" ;;
  q25) cuda q25 "tests/verification/test_force_pass.py tests/verification/test_friction_kinematics.py \
    tests/verification/test_oblique_corner.py tests/verification/test_packed_acc.py tests/verification/test_normal_impact.py" ;;
  c2b) cuda c2b "tests/study tests/sweep tests/unit" ;;
  x2)
    W=/tmp/${TAG}_x2; mkdir -p "$W"
    timeout 150 python3 -m warpdem bench --device cuda:0 --dim 2 --n 100000 300000 1000000 --steps 400 \
      --force-pass scatter full --repeat 2 --json "$W/x2.json" 2>&1 | grep -E "^ +2 "
    tar czf "$OUT/${TAG}_x2.tgz" -C "$W" . ;;
  books)
    W=/tmp/${TAG}_b; mkdir -p "$W"
    for r in $(seq ${R:-2}); do
      for d in 2 3; do
        for e in on off; do
          timeout 120 python3 -m warpdem bench --device cuda:0 --dim $d --n 1000000 --steps 400 --energy $e \
            --json "$W/b${d}_${e}_$r.json" 2>&1 | grep -E "^ +$d " | sed "s/^/energy $e: /"
        done
      done
      tar czf "$OUT/${TAG}_b.tgz" -C "$W" .
    done ;;
  prof)
    W=/tmp/${TAG}_p; mkdir -p "$W"
    for d in 2 3; do
      timeout 200 python3 tools/profile_step.py --dim $d --n 1000000 --device cuda:0 --steps 200 \
        --json "$W/prof${d}d.json" > "$W/prof${d}d.txt" 2>&1; grep -v "^Module" "$W/prof${d}d.txt" | head -40
      tar czf "$OUT/${TAG}_p.tgz" -C "$W" .
    done ;;
  hprof)
    W=/tmp/${TAG}_h; mkdir -p "$W"
    timeout 150 python3 -m cProfile -o "$W/h12k.prof" -m warpdem bench --device cuda:0 --dim 2 --n 12000 --steps 4000 \
      2>&1 | grep -E "^ +2 "
    python3 -c "import pstats; s = pstats.Stats('$W/h12k.prof'); s.sort_stats('tottime').print_stats(30); \
  s.sort_stats('cumulative').print_stats('simulation.py', 30)" > "$W/h12k.txt" 2>&1
    grep -v "^ *$" "$W/h12k.txt" | cut -c1-150 | head -75; tar czf "$OUT/${TAG}_h.tgz" -C "$W" . ;;
  seed)
    W=/tmp/${TAG}_s; mkdir -p "$W"
    seed "$W" this "$PWD"; tar czf "$OUT/${TAG}_s.tgz" -C "$W" .
    if [ -n "${SEEDENV:-}" ]; then seed "$W" knobs "$PWD" $SEEDENV; tar czf "$OUT/${TAG}_s.tgz" -C "$W" .; fi ;;
  t)
    PART=t bash tools/gpu/gpu_s19.sh
    cp /tmp/s19_t/*.json "$OUT/" 2>/dev/null; tar czf "$OUT/${TAG}_t.tgz" -C /tmp/s19_t . ;;
  *) echo "unknown part $1" >&2; return 1 ;;
  esac
}
