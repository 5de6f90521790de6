"""Experiment (session 33, docs/results.md): the CI silo held by reinjection, with the reinjection band at a fixed
height above the pile (1.5-4.5 d_max above its 98th-percentile height) instead of under the domain's top.

    python3 docs/cpu_s33/fill_band.py 300 1,2,3,4,5,6 band300.json
"""

import json
import math
import statistics
import sys
import tempfile

import numpy as np

import warpdem.fill as fill
from warpdem.config import load_config
from warpdem.run import run

_orig = fill.reinject_positions


def _above_the_pile(geom, radii_new, positions, radii, rng, *, band=None, attempts=64):
    pos = np.asarray(positions, float).reshape(-1, geom.fill.dim)
    ax, d = geom.fill.dim - 1, geom.fill.d_max_m
    inside = pos[:, ax] > geom.fill.floor_m
    surf = float(np.quantile(pos[inside, ax], 0.98)) if inside.any() else geom.fill.floor_m
    lo, top = surf + 1.5 * d, geom.fill.top_m - 0.5 * d
    band = (lo, min(lo + 3 * d, top)) if lo + 0.5 * d < top else None
    return _orig(geom, radii_new, positions, radii, rng, band=band, attempts=attempts)


def main() -> None:
    fill.reinject_positions = _above_the_pile  # (warpdem.run imports it at each call)
    n, seeds, out = int(sys.argv[1]), [int(a) for a in sys.argv[2].split(",")], sys.argv[3]
    rows = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as dd:
            cfg = load_config("configs/hopper2d_ci.toml", [
                f"particles.count={n}", "run.discharge_max_s=1.6", "run.reinject=true", "run.steady_batches=8",
                f"scene.seed={seed}", "numerics.cpu_threads=1", f'output.dir="{dd}"', "output.quiet=true",
            ])
            res = run(cfg, device="cpu", quiet=True)
        rows.append({"n": n, "seed": seed, "status": res.status, "Q_m2_s": res.flow.q_m2_s,
                     "Q_err_m2_s": res.flow.q_err_m2_s})
        print(json.dumps(rows[-1]), flush=True)
    with open(out, "w") as fh:
        json.dump(rows, fh, indent=1)
    q = [r["Q_m2_s"] for r in rows if r["status"] == "time_limit"]
    if len(q) > 1:
        print(n, f"Q {statistics.fmean(q) * 1e3:.4f} +- {statistics.stdev(q) / math.sqrt(len(q)) * 1e3:.4f} e-3 m^2/s")


if __name__ == "__main__":
    main()
