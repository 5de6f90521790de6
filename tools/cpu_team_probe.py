"""The CPU threads' hand-off, timed: one parallel section of two direct kernel calls (each over
``--rows`` rows of a trivial kernel) through :class:`warpdem.engine.cpu_team.CpuTeam` (spinning,
and parked: ``park_s = 0``), through ``concurrent.futures.ThreadPoolExecutor`` (what the Simulation
used before session 21), and the two calls one after another on one thread.

    python3 tools/cpu_team_probe.py [--rounds 20000] [--rows 500] [--json FILE]

Prints one row per way, in µs per section (median of 5 batches), and writes them to ``--json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from warpdem.engine.cpu_team import CpuTeam  # noqa: E402
from warpdem.engine.simulation import _cpu_call  # noqa: E402


@wp.kernel
def _add(n: int, i0: int, a: wp.array(dtype=wp.float32), val: float):
    i = wp.tid() + i0
    a[i] = a[i] + val


def _time(section, rounds: int) -> float:
    section()
    batches = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(rounds // 5):
            section()
        batches.append((time.perf_counter() - t0) / (rounds // 5) * 1e6)
    return statistics.median(batches)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=20000)
    ap.add_argument("--rows", type=int, default=500, help="rows per call")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    a = wp.zeros(2 * args.rows, dtype=wp.float32, device="cpu")
    c0, c1 = (
        _cpu_call(wp.launch(_add, args.rows, inputs=[(k + 1) * args.rows, k * args.rows, a, 1.0], device="cpu",
                            record_cmd=True))
        for k in range(2)
    )
    rows = {}
    spin, parked = CpuTeam(1), CpuTeam(1, park_s=0.0)
    rows["CpuTeam, spinning"] = _time(lambda: spin.run([c0, c1]), args.rounds)
    rows["CpuTeam, parked (park_s = 0)"] = _time(lambda: parked.run([c0, c1]), max(5, args.rounds // 10))
    pool = ThreadPoolExecutor(1)

    def futures() -> None:
        fut = pool.submit(c1)
        c0()
        fut.result()

    rows["ThreadPoolExecutor"] = _time(futures, max(5, args.rounds // 10))
    rows["one thread, both calls"] = _time(lambda: (c0(), c1()), args.rounds)
    spin.close(), parked.close(), pool.shutdown()
    print(f"{'hand-off':>30}  µs per section ({args.rows} rows a call)")
    for name, us in rows.items():
        print(f"{name:>30}  {us:10.2f}")
    if args.json:
        args.json.write_text(json.dumps({"rows_per_call": args.rows, "us_per_section": rows}, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
