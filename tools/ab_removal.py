"""The flow rate with a leaving particle removed at once or at the next rebuild, paired by seed.

Change 80 (issue 8; docs/performance.md) lets a particle that leaves the domain wait, frozen and out of every
contact, for the next rebuild instead of forcing one of its own. Physically nothing changes: the particle stops
interacting at the same step either way. Session 12 tried the same change (change 32) and saw the CI silo's low-fill
flow rate under reinjection drop by about 4 %. This script is the check: for each seed it runs the same scene twice,
with ``WARPDEM_REMOVE_AT_ONCE=1`` (the old rule) and without (change 80). It prints the paired difference of the
steady rates with its standard error over the seeds (the seeds are independent, and each pair shares its initial
packing).

    python3 tools/ab_removal.py --n 300 --seeds 1-12 --json ab.json      # the fill-height test's low fill
    python3 tools/ab_removal.py --n 600 --seeds 1-8                      # its high fill

Each run is ``configs/hopper2d_ci.toml`` with ``run.reinject``, ``--seconds`` of discharge, 8 steady batches and one
CPU thread (so that two of these can share the 2-core VM). About 8 s a run on this CPU at 300 discs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time

MODES = ("at_once", "deferred")  # WARPDEM_REMOVE_AT_ONCE=1, then change 80


def parse_seeds(text: str) -> list[int]:
    """'1-4,7' -> [1, 2, 3, 4, 7]."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def paired(rows: list[dict]) -> dict:
    """The paired difference deferred - at once of the rates ``Q`` [m^2/s] over the seeds that have both modes, each
    run to the time limit (a run that clogged has its rate over a shorter window: its seed is left out and counted
    in ``left_out``): mean, its standard error (sample standard deviation / sqrt(seeds); None with fewer than two
    seeds), the mean rate at once and the mean rebuild counts."""
    by: dict[int, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(r["seed"], {})[r["mode"]] = r
    paired_ = [m for m in by.values() if all(k in m for k in MODES)]
    both = [m for m in paired_ if all(m[k].get("status", "time_limit") == "time_limit" for k in MODES)]
    d = [m["deferred"]["Q_m2_s"] - m["at_once"]["Q_m2_s"] for m in both]
    out = {"seeds": len(d), "left_out": len(paired_) - len(both), "diff_m2_s": statistics.fmean(d) if d else None,
           "diff_stderr_m2_s": None}
    if len(d) > 1:
        out["diff_stderr_m2_s"] = statistics.stdev(d) / math.sqrt(len(d))
    if d:
        out["q_at_once_m2_s"] = statistics.fmean(m["at_once"]["Q_m2_s"] for m in both)
        for k in MODES:
            out[f"rebuilds_{k}"] = statistics.fmean(m[k]["rebuilds"] for m in both)
    return out


def run_one(n: int, seed: int, mode: str, seconds: float, sets: list[str] = ()) -> dict:
    from warpdem.config import load_config
    from warpdem.run import run

    if mode == "at_once":
        os.environ["WARPDEM_REMOVE_AT_ONCE"] = "1"  # (read when the Simulation is made)
    else:
        os.environ.pop("WARPDEM_REMOVE_AT_ONCE", None)
    with tempfile.TemporaryDirectory() as d:
        cfg = load_config("configs/hopper2d_ci.toml", [
            f"particles.count={n}", f"run.discharge_max_s={seconds}", "run.reinject=true", "run.steady_batches=8",
            f"scene.seed={seed}", "numerics.cpu_threads=1", f'output.dir="{d}"', "output.quiet=true", *sets,
        ])
        t0 = time.perf_counter()
        res = run(cfg, device="cpu", quiet=True)
    fl = res.flow
    return {"seed": seed, "mode": mode, "n": n, "status": res.status, "Q_m2_s": fl.q_m2_s, "Q_err_m2_s": fl.q_err_m2_s,
            "rebuilds": res.rebuilds, "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300, help="discs held in the silo (300: the low fill, 600: the high)")
    ap.add_argument("--seeds", default="1-12", help="scene seeds, e.g. 1-12 or 1,3,5")
    ap.add_argument("--seconds", type=float, default=1.6, help="discharge time per run [s] (the fill-height test's)")
    ap.add_argument("--json", metavar="FILE", help="write every run and the summary here (after each run)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every run, e.g. contact.kn_N_m=1e6 (repeatable)")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES),
                    help="the removal rules to run per seed (one alone: a plain seed sweep of the scene)")
    a = ap.parse_args(argv)
    if a.n < 1 or a.seconds <= 0:
        ap.error(f"--n must be >= 1 and --seconds > 0, got {a.n} and {a.seconds}")
    seeds = parse_seeds(a.seeds)
    rows: list[dict] = []
    print(f"{'seed':>5} {'mode':>9} {'Q [1e-3 m^2/s]':>18} {'rebuilds':>9} {'wall s':>7}")
    for k, seed in enumerate(seeds):
        for mode in a.modes:
            r = run_one(a.n, seed, mode, a.seconds, a.set)
            rows.append(r)
            print(f"{seed:5d} {mode:>9} {r['Q_m2_s'] * 1e3:9.4f} +- {r['Q_err_m2_s'] * 1e3:.4f} {r['rebuilds']:9d} "
                  f"{r['wall_s']:7.1f}   [{k + 1}/{len(seeds)}]", flush=True)
            if a.json:
                with open(a.json, "w") as fh:
                    json.dump({"n": a.n, "seconds": a.seconds, "set": a.set, "runs": rows, "summary": paired(rows)}, fh,
                              indent=1)
    s = paired(rows)
    ok = [r["Q_m2_s"] for r in rows if r["status"] == "time_limit"]
    if len(ok) > 1:
        print(f"Q over {len(ok)} runs to the time limit: {statistics.fmean(ok) * 1e3:.4f} +- "
              f"{statistics.stdev(ok) / math.sqrt(len(ok)) * 1e3:.4f} e-3 m^2/s (SD of one run "
              f"{statistics.stdev(ok) * 1e3:.4f})")
    if s["diff_stderr_m2_s"]:
        print(f"deferred - at once over {s['seeds']} seeds ({s['left_out']} left out: not to the time limit): "
              f"{s['diff_m2_s'] * 1e3:+.4f} +- "
              f"{s['diff_stderr_m2_s'] * 1e3:.4f} e-3 m^2/s ({100 * s['diff_m2_s'] / s['q_at_once_m2_s']:+.2f} % of "
              f"{s['q_at_once_m2_s'] * 1e3:.4f}; {s['diff_m2_s'] / s['diff_stderr_m2_s']:+.2f} sigma); rebuilds "
              f"{s['rebuilds_at_once']:.0f} -> {s['rebuilds_deferred']:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
