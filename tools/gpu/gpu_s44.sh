#!/usr/bin/env bash
# Session 44 GPU rounds for issue 8 (after the warp install of ../shared/gpu/README.md; PYTHONPATH=/tmp/site:$PWD).
# Every line goes into $OUT as it ends (a machine taken back mid-call still returns what it finished).
# PART takes several parts, run in order:
#   PART=db:   change 97 as now (layout 4: a slot a warp, no shared slots; session 44 on an H200: layouts 1-3,
#              shared slots, lost 0.75x / 0.60x / 0.90x at 2D 1e6) against the test every step, WARPDEM_DISP_BOUND
#              1 and 0 interleaved: as tools/gpu/gpu_s43.sh PART=db (2D 1e6 x 3, 1e5, 1e7, 3D 1e6, 4e6, the seed
#              hopper with each)                                                                  (~2.5 min)
#   PART=db3:  the same, shorter (2D 1e6 x 2, 1e5, 3D 1e6, the seed hopper)                       (~1.5 min)
#   PART=dbp:  where change 97's cost is: tools/profile_step.py at 2D 1e6 with WARPDEM_DISP_BOUND 1 and 0 (each
#              kernel's GPU time; session 44: layout 3 0.90x at 2D 1e6 with the bound never passing skin/2 in the
#              bench, so no row read x_ref: its overhead, not its saving, set the step)                (~1 min)
#   (change 98's parts mfr, mfrt, both and session 45's mr are gone with it: it lost ~0.94x on an H200, session 45)
#   PART=dbt1: change 97's own CUDA tests (test_disp_bound.py)                                       (~1 min)
#   other parts: tools/gpu/gpu_s43.sh and the scripts it hands on to
set -u
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
source "$(dirname "$0")/gpu_parts.sh"
# abv <label> "<VAR ...>" <"dim n steps round" ...>: the bench with every VAR = 1 then every VAR = 0 at each, then
# the seed hopper with each
abv() {
  local L=$1 V=$2 W=/tmp/${TAG:?}_$1_seed e v; shift 2; mkdir -p "$W"
  envs() { for v in $V; do printf '%s=%s\n' "$v" "$1"; done; }
  for c in "$@"; do
    set -- $c
    for e in 1 0; do
      env $(envs $e) timeout 150 python3 -m warpdem bench --device cuda:0 --dim $1 --n $2 --steps $3 \
        --json "$OUT/${TAG}_${L}_$1_$2_${e}_$4.json" 2>&1 | grep -E "^ +[23] " \
        | sed "s/^/$L $e round $4: /" | tee -a "$OUT/${TAG}_${L}.txt"
    done
  done
  # (the seed hopper twice each, interleaved: a run's wall_s includes the compiles of the kernels it is the first to
  # load, so the first pair is cold where the two variants share kernels; session 45: the first run of each pair
  # was 11-24 % slower whichever ran first. The second pair, "w", is the warm comparison)
  [ -n "${NOSEED:-}" ] || for e in 1 0 1w 0w; do
    seed "$W" "$L$e" "" $(envs ${e%w}) | tee -a "$OUT/${TAG}_${L}.txt"
  done
}
for P in ${PART:?set PART}; do case "$P" in
db3) abv db WARPDEM_DISP_BOUND "2 1000000 400 1" "2 100000 1000 1" "2 1000000 400 2" "3 1000000 200 1" ;;
dbp) for c in "1 1" "0 1" "1 2" "0 2"; do
      set -- $c
      WARPDEM_DISP_BOUND=$1 timeout 120 python3 tools/profile_step.py --dim 2 --n 1000000 --steps 200 \
        --json "$OUT/${TAG:?}_dbp_$1_$2.json" 2>&1 | grep -vE "^Module|^Warp|^ +\"|Devices|Kernel cache" \
        | sed "s/^/disp_bound $1: /" | tee -a "$OUT/${TAG}_dbp.txt"
    done ;;
abv_rb) abv rb WARPDEM_REMAP_BREAK "2 1000000 400 1" "2 100000 1000 1" "2 1000000 400 2" "3 1000000 200 1" \
       "2 10000000 200 1" "2 1000000 400 3" ;;
abv_ss) abv ss WARPDEM_SPLIT_SEARCH "2 1000000 400 1" "2 100000 1000 1" "2 1000000 400 2" "3 1000000 200 1" \
       "2 1000000 400 3" ;;
abv_ssq) abv ss WARPDEM_SPLIT_SEARCH "2 1000000 400 1" "3 1000000 200 1" "2 1000000 400 2" ;;
dbt1) F=test_disp_bound
    timeout 300 python3 -m pytest -q -p no:cacheprovider -k cuda "tests/verification/$F.py" 2>&1 \
      | tail -6 | tee -a "$OUT/${TAG:?}_$P.txt" ;;
*) PART="$P" bash "$(dirname "$0")/gpu_s43.sh" ;;
esac; done
