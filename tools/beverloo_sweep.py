"""The Beverloo sweep of ``tests/integration/test_beverloo_scaling.py`` with other silo widths or contact laws.

The validation test runs four 2D silos (D/d = 6, 9, 13, 19, the CI scene's 4 mm discs, W = 3 D + 10 d, fill
1.2 W held by reinjection) and fits Q = C phi (D - k d)^beta. This script runs the same points with config
overrides (``--set``, e.g. stiffer contacts) or another width factor, prints one row per point, and then the
same fit, so a change of the set-up can be compared with the test's own:

    python3 tools/beverloo_sweep.py --set contact.kn_N_m=1e6 --set contact.kt_N_m=1e6 --json kn1e6.json
    python3 tools/beverloo_sweep.py --width-m 0.268 --fill-m 0.32 --json one_silo.json   # one silo, one fill

The test's points sit at floor pressures that grow with W (docs/results.md, "What the CI silo's rate follows");
``--width-m`` and ``--fill-m`` give every aperture the same silo and fill, so the same floor pressure.

The time step follows the stiffness (``numerics.dt_fraction`` of the contact time), so a 10x stiffer law takes
~3.2x the steps. On the 2-core VM: the four points take ~4 min at kn = 1e5 N/m, ~7 min at 1e6 and ~21 min at
1e7 (one thread each).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    from tests.integration import test_beverloo_scaling as bev
    from tests.integration.validation_log import run_point

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ratios", type=float, nargs="+", default=list(bev.D_OVER_D), help="apertures D/d")
    p.add_argument("--width-factor", type=float, default=3.0, help="silo width W = F D + 10 d (the test's: 3)")
    p.add_argument("--width-m", type=float, help="one silo width W [m] for every point (instead of --width-factor)")
    p.add_argument("--fill-m", type=float, help="one fill height H [m] for every point (instead of the test's 1.2 W)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override (repeatable)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", metavar="FILE")
    a = p.parse_args(argv)
    if len(a.ratios) < 3:
        p.error(f"--ratios: the fit has three parameters, so it needs at least 3 apertures, got {len(a.ratios)}")
    d = bev.D_GRAIN
    for key, v in (("--width-m", a.width_m), ("--fill-m", a.fill_m)):
        if v is not None and not v > 0:
            p.error(f"{key} must be > 0 m, got {v}")
    if a.width_m is not None and a.width_m < max(a.ratios) * d + 2 * d:
        p.error(f"--width-m {a.width_m} m leaves no floor beside the largest slot ({max(a.ratios) * d:.4g} m)")
    rows = []
    print(f"{'D/d':>5} {'W/d':>6} {'discs':>6} {'status':>11} {'Q m^2/s':>11} {'+-':>9} {'porosity':>8} {'wall s':>7}")
    for ratio in a.ratios:
        width = a.width_m if a.width_m is not None else a.width_factor * ratio * d + 10 * d
        fill = a.fill_m if a.fill_m is not None else 1.2 * width
        n = int(round(bev.PACKING * width * fill / (math.pi * (d / 2) ** 2)))
        ov = [o for o in bev.point_overrides(ratio) if not o.startswith(("geometry.width_m", "particles.count"))]
        ov += [f"geometry.width_m={width}", f"particles.count={n}", *a.set]
        with tempfile.TemporaryDirectory(prefix=f"beverloo_{ratio:g}_") as out:
            res = run_point("configs/hopper2d_ci.toml", ov, Path(out), a.device)
            r = res.to_dict()
        fr = r["flow_rate"] or {}
        row = {"D_over_d": ratio, "W_over_d": width / d, "particles": n, "status": res.status,
               "Q_m2_s": fr.get("solid_rate"), "Q_stderr_m2_s": (fr.get("stderr") or {}).get("solid_rate"),
               "porosity": r["model"].get("porosity"), "wall_s": res.wall_s}
        rows.append(row)
        q, e = row["Q_m2_s"] or float("nan"), row["Q_stderr_m2_s"] or float("nan")
        print(f"{ratio:>5g} {width / d:>6.1f} {n:>6} {res.status:>11} {q:>11.4e} {e:>9.2e} "
              f"{row['porosity'] or float('nan'):>8.3f} {res.wall_s:>7.0f}", flush=True)
    ok = [r for r in rows if r["Q_m2_s"] and r["Q_stderr_m2_s"]]
    fit = fit_raw = None
    if len(ok) >= 3:
        import numpy as np

        D = np.array([r["D_over_d"] for r in ok]) * d
        Q = np.array([r["Q_m2_s"] for r in ok])
        err = np.array([r["Q_stderr_m2_s"] for r in ok])
        fit = bev.fit_beverloo(D, Q, err, d, np.array([1.0 - r["porosity"] for r in ok]))
        fit_raw = bev.fit_beverloo(D, Q, err, d)
        print(f"fit with phi: beta = {fit['beta']:.3f} +- {fit['beta_stderr']:.3f}, k = {fit['k']:.2f} +- "
              f"{fit['k_stderr']:.2f}; raw Q: beta = {fit_raw['beta']:.3f} +- {fit_raw['beta_stderr']:.3f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"width_factor": a.width_factor, "width_m": a.width_m, "fill_m": a.fill_m, "overrides": a.set,
                       "device": a.device, "points": rows,
                       "fit": fit, "fit_raw": fit_raw}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
