"""Experiment (session 34, docs/results.md): which part of the CI silo makes its rate rise with the fill.

Runs ``configs/hopper2d_ci.toml`` held by reinjection (1.6 s, 8 steady batches, one CPU thread) at one particle
count over several seeds, with extra ``--set`` style overrides, and prints one JSON row per run and the mean rate
with its standard error over the seeds.

    python3 docs/cpu_s34/fill_cause.py 300 1-6 out.json contact.wall.friction=0.0
    python3 docs/cpu_s34/fill_cause.py 300 1-6 out.json --poly 0.2     # uniform d in [0.8, 1.2] x 4 mm
"""

import json
import math
import os
import statistics
import sys
import tempfile
import tomllib
from pathlib import Path

from warpdem.config import load_config
from warpdem.run import run

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
from ab_removal import parse_seeds  # noqa: E402


def main() -> None:
    n, seeds, out, *sets = sys.argv[1:]
    poly = None
    if "--poly" in sets:
        i = sets.index("--poly")
        poly = float(sets[i + 1])
        del sets[i:i + 2]
    base = "configs/hopper2d_ci.toml"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if poly is not None:  # the CI scene with a uniform size distribution of the same mean diameter
            text = Path(base).read_text().replace(
                "diameter_m = 4.0e-3\nthickness_m = 1.0",
                f"thickness_m = 1.0\n\n[particles.distribution]\nkind = \"uniform\"\n"
                f"d_min_m = {4e-3 * (1 - poly)}\nd_max_m = {4e-3 * (1 + poly)}",
            )
            tomllib.loads(text)
            base = str(Path(tmp) / "ci_poly.toml")
            Path(base).write_text(text)
        for seed in parse_seeds(seeds):
            with tempfile.TemporaryDirectory() as dd:
                cfg = load_config(base, [
                    f"particles.count={n}", "run.discharge_max_s=1.6", "run.reinject=true", "run.steady_batches=8",
                    f"scene.seed={seed}", "numerics.cpu_threads=1", f'output.dir="{dd}"', "output.quiet=true",
                    *sets,
                ])
                res = run(cfg, device="cpu", quiet=True)
            rows.append({"n": n, "seed": seed, "sets": sets, "poly": poly, "status": res.status,
                         "fill_height_m": res.config.fill_height_m,
                         "Q_m2_s": res.flow.q_m2_s, "Q_err_m2_s": res.flow.q_err_m2_s})
            print(json.dumps(rows[-1]), flush=True)
            Path(out).write_text(json.dumps(rows, indent=1))
    q = [r["Q_m2_s"] for r in rows if r["status"] == "time_limit"]
    if len(q) > 1:
        print(n, sets, poly, f"Q {statistics.fmean(q) * 1e3:.4f} +- {statistics.stdev(q) / math.sqrt(len(q)) * 1e3:.4f}"
              f" e-3 m^2/s over {len(q)} runs")


if __name__ == "__main__":
    main()
