#!/usr/bin/env bash
# Session 27 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md); each part packs its results
# into $OUT as it goes (calls may be cut short). PART takes several parts, run in order:
#   PART=v1 / v2 / v3: the CUDA cases of tests/verification in three parts, test_[c-f]* / test_[g-n]* /
#              test_[o-z]* (the whole directory takes more than one call; session 26 ran part of it)  (~3 min each)
#   PART=c2b:  the CUDA cases of tests/study tests/sweep tests/unit                                   (~1 min)
#   PART=c1:   the CUDA cases of tests/integration tests/model tests/recording tests/stability        (~1 min)
#   PART=w:    the bench's warm-up (session 26): 2D 1e5 over 200 and 1,000 steps, 12k over 2,000; the
#              JSON's captures_timed must be 0                                                        (~1 min)
#   PART=x3:   3D scatter (the default since change 68) against full at 1e5, 1e6, 4e6 on this card   (~2 min)
#   PART=x2:   2D scatter against full at 1e5 ... 1e6 (whether 2D has a crossover too)               (~1 min)
#   PART=books: the energy books on / off side by side, 2D and 3D at 1e6, R rounds interleaved       (~2 min)
#   PART=prof: per-kernel GPU time at 2D and 3D 1e6 (tools/profile_step.py, 200 steps)              (~1 min)
#   PART=hprof: the host's Python time (cProfile) of the bench at 2D 12k, 4,000 steps               (~1 min)
#   PART=seed: the seed hopper to drained on this tree (and with SEEDENV's knobs, if set)              (~1 min each)
#   PART=t:    the closing table on the defaults (tools/gpu_s19.sh PART=t)                             (~2.5 min)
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
cuda() {  # cuda <label> <dirs>: the CUDA cases of those test directories
  local W=/tmp/s27_$1; mkdir -p "$W"
  timeout ${CT:-540} python3 -m pytest -v -p no:cacheprovider --tb=short -rfs -o faulthandler_timeout=300 -k cuda \
    $2 > "$W/t_cuda.txt" 2>&1  # (-v: a cut run still names every test it finished)
  echo "pytest rc $?"; grep -c PASSED "$W/t_cuda.txt"; grep -E "FAILED|ERROR" "$W/t_cuda.txt" | head; tail -12 "$W/t_cuda.txt"
  cp "$W/t_cuda.txt" "$OUT/t_cuda_$1.txt"
}
for P in ${PART:?set PART}; do case "$P" in
c1) cuda c1 "tests/integration tests/model tests/recording tests/stability" ;;
v1) cuda v1 "$(ls tests/verification/test_[c-f]*.py | tr '\n' ' ')" ;;
v2) cuda v2 "$(ls tests/verification/test_[g-n]*.py | tr '\n' ' ')" ;;
v3) cuda v3 "$(ls tests/verification/test_[o-z]*.py | tr '\n' ' ')" ;;
c2b) cuda c2b "tests/study tests/sweep tests/unit" ;;
w)
  W=/tmp/s27_w; mkdir -p "$W"
  for a in "100000 --steps 200" "100000 --steps 1000" "12000 --steps 2000"; do
    timeout 120 python3 -m warpdem bench --device cuda:0 --dim 2 --n $a --json "$W/w_${a// /_}.json" 2>&1 | grep -E "^ +2 "
  done
  python3 -c "import json, glob; [print(f, r['steps'], r['warmup_steps'], r['captures_timed']) for f in sorted(glob.glob('$W/*.json')) \
for r in json.load(open(f))['results']]"; tar czf "$OUT/s27_w.tgz" -C "$W" . ;;
x3)
  W=/tmp/s27_x3; mkdir -p "$W"
  for n in 100000 1000000 4000000; do
    timeout 150 python3 -m warpdem bench --device cuda:0 --dim 3 --n $n --steps 200 \
      --force-pass scatter full --repeat 2 --json "$W/x3_$n.json" 2>&1 | grep -E "^ +3 "
    tar czf "$OUT/s27_x3.tgz" -C "$W" .
  done ;;
x2)
  W=/tmp/s27_x2; mkdir -p "$W"
  timeout 150 python3 -m warpdem bench --device cuda:0 --dim 2 --n 100000 300000 1000000 --steps 400 \
    --force-pass scatter full --repeat 2 --json "$W/x2.json" 2>&1 | grep -E "^ +2 "
  tar czf "$OUT/s27_x2.tgz" -C "$W" . ;;
books)
  W=/tmp/s27_b; mkdir -p "$W"
  for r in $(seq ${R:-2}); do
    for d in 2 3; do
      for e in on off; do
        timeout 120 python3 -m warpdem bench --device cuda:0 --dim $d --n 1000000 --steps 400 --energy $e \
          --json "$W/b${d}_${e}_$r.json" 2>&1 | grep -E "^ +$d " | sed "s/^/energy $e: /"
      done
    done
    tar czf "$OUT/s27_b.tgz" -C "$W" .
  done ;;
prof)
  W=/tmp/s27_p; mkdir -p "$W"
  for d in 2 3; do
    timeout 200 python3 tools/profile_step.py --dim $d --n 1000000 --device cuda:0 --steps 200 \
      --json "$W/prof${d}d.json" > "$W/prof${d}d.txt" 2>&1; grep -v "^Module" "$W/prof${d}d.txt" | head -40
    tar czf "$OUT/s27_p.tgz" -C "$W" .
  done ;;
hprof)
  W=/tmp/s27_h; mkdir -p "$W"
  timeout 150 python3 -m cProfile -o "$W/h12k.prof" -m warpdem bench --device cuda:0 --dim 2 --n 12000 --steps 4000 \
    2>&1 | grep -E "^ +2 "
  python3 -c "import pstats; s = pstats.Stats('$W/h12k.prof'); s.sort_stats('tottime').print_stats(30); \
s.sort_stats('cumulative').print_stats('simulation.py', 30)" > "$W/h12k.txt" 2>&1
  grep -v "^ *$" "$W/h12k.txt" | cut -c1-150 | head -75; tar czf "$OUT/s27_h.tgz" -C "$W" . ;;
seed)
  W=/tmp/s27_s; mkdir -p "$W"
  seed "$W" this "$PWD"; tar czf "$OUT/s27_s.tgz" -C "$W" .
  if [ -n "${SEEDENV:-}" ]; then seed "$W" knobs "$PWD" $SEEDENV; tar czf "$OUT/s27_s.tgz" -C "$W" .; fi ;;
t)
  PART=t bash tools/gpu_s19.sh
  cp /tmp/s19_t/*.json "$OUT/" 2>/dev/null; tar czf "$OUT/s27_t.tgz" -C /tmp/s19_t . ;;
esac; done
