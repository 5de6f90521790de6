"""Experiment: the reinjection band at a fixed height above the pile (not the domain's top)."""
import json, sys, tempfile, statistics, math
import numpy as np
import warpdem.fill as F
orig = F.reinject_positions
def patched(geom, radii_new, positions, radii, rng, *, band=None, attempts=64):
    pos = np.asarray(positions, float).reshape(-1, geom.fill.dim)
    ax = geom.fill.dim - 1
    d = geom.fill.d_max_m
    inside = pos[:, ax] > geom.fill.floor_m
    surf = float(np.quantile(pos[inside, ax], 0.98)) if inside.any() else geom.fill.floor_m
    lo = surf + 1.5 * d
    band = (lo, min(lo + 3 * d, geom.fill.top_m - 0.5 * d)) if lo + 0.5 * d < geom.fill.top_m - 0.5 * d else None
    return orig(geom, radii_new, positions, radii, rng, band=band, attempts=attempts)
F.reinject_positions = patched
from warpdem.config import load_config
from warpdem.run import run
n = int(sys.argv[1]); seeds = [int(a) for a in sys.argv[2].split(",")]
rows = []
for seed in seeds:
    with tempfile.TemporaryDirectory() as dd:
        cfg = load_config("configs/hopper2d_ci.toml", [f"particles.count={n}", "run.discharge_max_s=1.6", "run.reinject=true",
            "run.steady_batches=8", f"scene.seed={seed}", "numerics.cpu_threads=1", f'output.dir="{dd}"', "output.quiet=true"])
        res = run(cfg, device="cpu", quiet=True)
    rows.append({"n": n, "seed": seed, "status": res.status, "Q_m2_s": res.flow.q_m2_s, "Q_err_m2_s": res.flow.q_err_m2_s})
    print(json.dumps(rows[-1]), flush=True)
json.dump(rows, open(sys.argv[3], "w"), indent=1)
q = [r["Q_m2_s"] for r in rows if r["status"] == "time_limit"]
print(n, "Q %.4f +- %.4f" % (statistics.fmean(q) * 1e3, statistics.stdev(q) / math.sqrt(len(q)) * 1e3))
