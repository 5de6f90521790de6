"""The CI silo's discharge rate at several fills, in warpdem and in LAMMPS, from the same settled beds.

Held by reinjection, warpdem's CI silo (``configs/hopper2d_ci.toml``) discharges faster the deeper its fill
(docs/results.md, "Over seeds the CI silo's rate does depend on its fill"). This script asks whether that is
the physics of the scene's parameters or something of warpdem's. For each fill and seed, warpdem fills and
settles the silo and opens its gate (``tools/compare_lammps.flowing_state``). LAMMPS (``gran/hooke/history``,
the silo of ``compare_lammps.py --scene hopper``: same discs, laws, walls, time step and skin) and warpdem then
discharge that same bed for ``--seconds`` with no reinjection. A run's rate is the least-squares slope of the
grains left against time over [``--skip``, ``--seconds``], from the counts every ``--every`` steps, in m^2/s
(grains/s x pi r^2, the 2D volume of a disc). Each code's rate is the mean over the seeds, with the standard
error of that mean (the seeds are independent beds).

    python3 tools/fill_lammps.py --n 600 2400 --seeds 1-4 --json fill_lammps.json

Two differences between the codes, as in compare_lammps.py: warpdem clips the normal force at zero (the CI
config's ``clip_normal``) and LAMMPS' Hookean pair does not; both start with every tangential spring at zero.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_lammps as cl  # noqa: E402
from ab_removal import parse_seeds  # noqa: E402

CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "configs", "hopper2d_ci.toml")


def rate_m2_s(counts: list[list[int]], dt_s: float, radius_m: float, skip_s: float) -> float:
    """Discharge rate [m^2/s] from ``counts`` ([step, grains] rows): minus the least-squares slope of grains
    against time over the rows at t >= ``skip_s``, times the disc area pi r^2."""
    c = np.asarray(counts, float)
    t, n = c[:, 0] * dt_s, c[:, 1]
    keep = t >= skip_s - 0.5 * dt_s
    if keep.sum() < 3:
        raise ValueError(f"only {int(keep.sum())} counts after --skip {skip_s} s: lengthen --seconds")
    slope = np.polyfit(t[keep], n[keep], 1)[0]
    return float(-slope * math.pi * radius_m**2)


def summary(q: list[float]) -> tuple[float, float | None]:
    """(mean, standard error of the mean over the seeds; None for one seed)."""
    return statistics.fmean(q), (statistics.stdev(q) / math.sqrt(len(q)) if len(q) > 1 else None)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, nargs="+", default=[600, 2400], help="grain counts (fills) [%(default)s]")
    p.add_argument("--seeds", default="1-4", help="scene seeds, e.g. 1-4,7 [%(default)s]")
    p.add_argument("--seconds", type=float, default=0.6, help="discharge time after the gate opens [s] [%(default)s]")
    p.add_argument("--skip", type=float, default=0.1, help="start of the rate's window [s] [%(default)s]")
    p.add_argument("--every", type=int, default=100, help="steps between grain counts [%(default)s]")
    p.add_argument("--threads", type=int, default=2, help="warpdem's CPU threads [%(default)s]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, repeatable")
    p.add_argument("--json", metavar="FILE")
    a = p.parse_args(argv)
    if not 0 <= a.skip < a.seconds:
        p.error(f"need 0 <= --skip < --seconds, got --skip {a.skip} --seconds {a.seconds}")
    if a.every < 1:
        p.error(f"--every must be >= 1, got {a.every}")
    seeds = parse_seeds(a.seeds)
    rows = []
    t0 = time.perf_counter()
    for n in a.n:
        for seed in seeds:
            st = cl.flowing_state(CONFIG, [f"particles.count={n}", f"scene.seed={seed}", *a.set], 0.0)
            dt, r = float(st["dt_s"]), float(st["radius"].mean())
            steps = int(round(a.seconds / dt))
            row = {"n": n, "seed": seed, "dt_s": dt, "steps": steps}
            for res in (cl.run_lammps_hopper(st, steps, 1, a.every),
                        cl.run_warpdem_hopper(st, steps, a.threads, False, a.every)):
                counts = res["counts"]
                row[res["code"]] = {"Q_m2_s": rate_m2_s(counts, dt, r, a.skip), "n_end": res["n_end"],
                                    "loop_s": res["loop_s"], "counts": counts}
            rows.append(row)
            print(f"n {n:>5} seed {seed:>3}: LAMMPS Q {row['LAMMPS']['Q_m2_s'] * 1e3:.3f}e-3, warpdem "
                  f"{row['warpdem']['Q_m2_s'] * 1e3:.3f}e-3 m^2/s ({time.perf_counter() - t0:.0f} s)", flush=True)
            if a.json:  # after every run: nothing lost if a later one fails
                with open(a.json, "w") as fh:
                    json.dump({"config": CONFIG, "sets": a.set, "seconds": a.seconds, "skip_s": a.skip,
                               "rows": rows}, fh, indent=1)
    print(f"\n{'grains':>7} {'seeds':>5} {'LAMMPS Q (1e-3 m^2/s)':>22} {'warpdem Q (1e-3 m^2/s)':>23}"
          f" {'warpdem/LAMMPS':>15}")
    table = {}
    for n in a.n:
        got = [r for r in rows if r["n"] == n]
        q = {c: summary([r[c]["Q_m2_s"] for r in got]) for c in ("LAMMPS", "warpdem")}
        ratio = statistics.fmean(r["warpdem"]["Q_m2_s"] / r["LAMMPS"]["Q_m2_s"] for r in got)
        table[n] = q
        cell = {c: f"{m * 1e3:.3f} +- {e * 1e3:.3f}" if e is not None else f"{m * 1e3:.3f}" for c, (m, e) in q.items()}
        print(f"{n:>7} {len(got):>5} {cell['LAMMPS']:>22} {cell['warpdem']:>23} {ratio:>15.3f}")
    lo, hi = min(a.n), max(a.n)
    for c in ("LAMMPS", "warpdem"):
        print(f"{c}: rate at {hi} grains over {lo}: {table[hi][c][0] / table[lo][c][0]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
