#!/usr/bin/env bash
# The arch-vs-DEM study (configs/sweeps/arch_vs_dem.toml, issue 9) on the GPU machine, resumable.
#
# Two modes:
#
#   tools/gpu/gpu_sweep.sh --stage [DIR]     HERE (with network), from the repo root: build a pip
#       --target directory DIR [.dask_site] with dask[distributed] for the GPU machine's Python
#       (3.12, x86-64; it lacks dask and has no network), about 11 MiB, and DIR.tar.xz of it,
#       about 2 MiB; both are added to .git/info/exclude. Carry one to the GPU machine: the
#       tarball fits beside .wc3 in the warp install's third call (unpack it there with
#       `tar xJf .dask_site.tar.xz -C /tmp` and use /tmp/.dask_site in PYTHONPATH).
#
#   tools/gpu/gpu_sweep.sh                   ON THE GPU MACHINE, from the repo root, with PYTHONPATH
#       as given by the caller: warp (/tmp/site, see ../shared/gpu/README.md), the staged dask
#       directory and the checkout, e.g.
#           PYTHONPATH=/tmp/site:$PWD/.dask_site:$PWD bash tools/gpu/gpu_sweep.sh
#       Everything it keeps goes under $OUT (at most 8 files come back, so the run directories
#       travel as one tarball):
#           $OUT/sweep.log                 the sweep's progress and summary
#           $OUT/arch_vs_dem.tar.gz        the sweep directory (results, sweep_point/task.json,
#                                          config.toml, series.csv of every run; no PNGs, no
#                                          crossings.csv): unpack and rerun to resume
#           $OUT/sweep.csv                 the combined table, one row per run
#           $OUT/report.md, $OUT/flow_rate.png, $OUT/arch_height.png, $OUT/model_error.png
#
# Settings (environment): SWEEP [configs/sweeps/arch_vs_dem.toml]; WORKERS_PER_GPU [1]: Dask
# workers sharing each GPU. Measured on the H100 (session 3): 6 workers (plus a pytest process)
# ran 710 steps/s each, 4.3e3 steps/s together, below the 5.7e3 steps/s of ONE seed-scene process
# alone: processes on one GPU time-slice its contexts (no MPS here), so a launch-bound 20,000-disc
# run does not overlap with another; more than 1 only with MPS. BUDGET_S [420]: the
# sweep stops cleanly after this many seconds (finished runs kept; the 10-minute call limit
# leaves room for the warm-up, report and tarball); RESUME_TAR: a tarball from an earlier call
# (carry it, e.g. as .sweep_resume/arch_vs_dem.tar.gz) to continue where that call stopped.
set -uo pipefail

if [[ "${1:-}" == "--stage" ]]; then
  dir="${2:-.dask_site}"
  root="$(git rev-parse --show-toplevel)"
  grep -qxF "/${dir#./}/" "$root/.git/info/exclude" 2>/dev/null || echo "/${dir#./}/" >> "$root/.git/info/exclude"
  rm -rf "$dir"
  # the GPU image has cloudpickle, msgpack, psutil, pyyaml, toolz, click, jinja2, sortedcontainers,
  # fsspec, packaging; what distributed needs beyond those:
  python3 -m pip install -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
    --no-compile --target "$dir" "dask==2026.11.0" "distributed==2026.11.0" "partd>=1.4" "locket>=1.0" \
    "tblib>=3.2.2" "tornado>=6.2" "zict>=3.0" "cloudpickle>=3.0" || exit 1
  find "$dir" -depth \( -name tests -o -name __pycache__ \) -type d -exec rm -rf {} +
  tar cJf "$dir.tar.xz" "$dir"
  grep -qxF "/${dir#./}.tar.xz" "$root/.git/info/exclude" || echo "/${dir#./}.tar.xz" >> "$root/.git/info/exclude"
  du -sh "$dir" "$dir.tar.xz"
  exit 0
fi

export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
SWEEP=${SWEEP:-configs/sweeps/arch_vs_dem.toml}
WORKERS_PER_GPU=${WORKERS_PER_GPU:-1}
BUDGET_S=${BUDGET_S:-420}
name="$(basename "$SWEEP" .toml)"
work=/tmp/warpdem_sweep
dir="$work/$name"
log="$OUT/sweep.log"
mkdir -p "$work"
{
  echo "== $(date -u +%FT%TZ) gpu_sweep.sh: $SWEEP, $WORKERS_PER_GPU worker(s) per GPU, budget $BUDGET_S s"
  nvidia-smi -L
  python3 -c "import warp, dask, distributed; print('warp', warp.__version__, 'dask', dask.__version__, 'distributed', distributed.__version__)" \
    || { echo "warp or dask missing: set PYTHONPATH (see the top of this script)"; exit 2; }
} 2>&1 | tee "$log"
[[ ${PIPESTATUS[0]} -eq 0 ]] || exit 2

if [[ -n "${RESUME_TAR:-}" ]]; then
  echo "== resuming from $RESUME_TAR" | tee -a "$log"
  tar xzf "$RESUME_TAR" -C "$work" || exit 1
fi

# compile the kernels once (the CI scene has the study's feature set) so the workers load them
# from the cache instead of all compiling the same modules at start
( time python3 -m warpdem run configs/hopper2d_ci.toml --device cuda:0 --quiet \
    --set run.discharge_max_s=0.2 --out /tmp/warpdem_warmup ) 2>&1 | tail -5 | tee -a "$log"

python3 -m warpdem sweep --dry-run "$SWEEP" --out "$dir" > "$work/dry_run.txt"
{ head -1 "$work/dry_run.txt"; echo "runs to do: $(grep -c ' to do ' "$work/dry_run.txt")"; } | tee -a "$log"
( time python3 -m warpdem sweep "$SWEEP" --out "$dir" --workers-per-gpu "$WORKERS_PER_GPU" \
    --time-limit-s "$BUDGET_S" --report ) 2>&1 | grep -v "^Module \|RuntimeWarning\|diag = sim" | tee -a "$log"
rc=${PIPESTATUS[0]}
echo "== sweep exit status $rc (0 all done, 1 some failed, 130 stopped by the budget: resume with RESUME_TAR)" | tee -a "$log"

# throughput, for sizing the next call
python3 - "$dir/sweep.csv" <<'PY' 2>&1 | tee -a "$log"
import sys
from warpdem.sweep.table import finite, read_table
rows = read_table(sys.argv[1])
done = [r for r in rows if r["status"] in ("drained", "clogged", "time_limit")]
print(f"{len(done)}/{len(rows)} runs with a result; statuses:", sorted({r['status'] for r in rows}))
if done:
    w = [r["wall_s"] for r in done if finite(r["wall_s"])]
    steps = [r["steps"] for r in done if finite(r["steps"])]
    print(f"run wall time: mean {sum(w) / len(w):.1f} s, min {min(w):.1f}, max {max(w):.1f}; "
          f"mean steps {sum(steps) / len(steps):.0f}; steps/s per run {sum(steps) / sum(w):.0f}")
PY

tar czf "$OUT/$name.tar.gz" -C "$work" --exclude='*.png' --exclude='crossings.csv' --exclude='*.mcap' "$name"
for f in sweep.csv report.md flow_rate.png arch_height.png model_error.png; do
  [[ -f "$dir/$f" ]] && cp "$dir/$f" "$OUT/"
done
ls -la "$OUT" | tee -a "$log"
exit "$rc"
