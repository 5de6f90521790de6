"""Host wall time of one neighbour rebuild on the CPU, split by kernel (the bench's packing).

Builds ``warpdem bench``'s dense packing, runs 200 steps of its schedule, then times ``repeat``
rebuilds (``Simulation._rebuild``) and, within them, each kernel launch, the radix sort and the
scans. On the CPU every launch returns when its kernel is done, so a launch's wall time is its
kernel's time; the rest of the rebuild (``other``) is the host's own work (argument packing, numpy
read-backs, the CPU threads' plans). The pair and wall searches run twice a rebuild, count (#0)
then fill (#1).

    python tools/time_rebuild.py --dim 2 3 --n 12000 [--repeat 30] [--json rebuild.json]

Run it under two trees to compare them (``PYTHONPATH=_ab/<commit> python tools/time_rebuild.py``
after ``tools/ab_trees.py prepare <commit>``); docs/performance.md, change 69.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict

# (appended: a PYTHONPATH tree, such as _ab/<commit>, comes first)
sys.path.append(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def time_rebuild(dim: int, n: int, repeat: int = 30, cpu_threads: int = 1) -> dict:
    """Per-kernel host time [us per rebuild] of ``repeat`` rebuilds of the bench packing on the CPU."""
    import warp as wp

    import warpdem.engine.simulation as S
    from warpdem.bench import build, step_loop

    sim = build(dim, n, "cpu", "float32", rebuild_every=20, cpu_threads=cpu_threads)
    step_loop(sim, 200, 100)
    sim._rebuild()  # (every kernel of the rebuild made and loaded)
    acc: dict[str, float] = defaultdict(float)
    best: dict[str, float] = {}  # the fastest call of each (min of ``repeat``: robust to a noisy VM)
    calls: dict[str, int] = defaultdict(int)
    seen: dict[str, int] = defaultdict(int)

    def timed(fn, label=None):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            dt = time.perf_counter() - t0
            name = label or getattr(a[0], "key", str(a[0])).replace("build_kernels__locals__", "")
            if "_search" in name:  # count, then fill
                k = seen[name]
                seen[name] = k + 1
                name = f"{name}#{k % 2}"
            acc[name] += dt
            best[name] = min(best.get(name, dt), dt)
            calls[name] += 1
            return out

        return wrapper

    saved = (S.wp.launch, wp.utils.radix_sort_pairs, wp.utils.array_scan)
    S.wp.launch = timed(saved[0])
    wp.utils.radix_sort_pairs = timed(saved[1], "radix_sort")
    wp.utils.array_scan = timed(saved[2], "scan")
    try:
        walls = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            sim._rebuild()
            walls.append(time.perf_counter() - t0)
        total = sum(walls) / repeat
    finally:
        S.wp.launch, wp.utils.radix_sort_pairs, wp.utils.array_scan = saved
    parts = {k: acc[k] / repeat * 1e6 for k in sorted(acc, key=lambda k: -acc[k])}
    parts["other"] = total * 1e6 - sum(parts.values())
    return {"dim": dim, "n": n, "cpu_threads": cpu_threads, "repeat": repeat, "rebuild_us": total * 1e6,
            "rebuild_min_us": min(walls) * 1e6, "parts_us": parts,
            "parts_min_us": {k: best[k] * 1e6 * calls[k] / repeat for k in parts if k in best},
            "calls_per_rebuild": {k: calls[k] / repeat for k in calls}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", default=[2])
    p.add_argument("--n", type=int, nargs="+", default=[12000])
    p.add_argument("--repeat", type=int, default=30, help="rebuilds timed")
    p.add_argument("--threads", type=int, default=1, help="numerics.cpu_threads")
    p.add_argument("--json")
    a = p.parse_args(argv)
    if a.repeat < 1:
        p.error(f"--repeat must be >= 1, got {a.repeat}")
    import warp as wp

    wp.config.quiet = True
    rows = []
    for dim in a.dim:
        for n in a.n:
            r = time_rebuild(dim, n, a.repeat, a.threads)
            rows.append(r)
            print(f"dim {dim}  n {n}  threads {a.threads}: {r['rebuild_us']:.0f} us per rebuild (mean; "
                  f"fastest {r['rebuild_min_us']:.0f} us)")
            print(f"  {'part':28s} {'mean us':>9} {'% mean':>6} {'fastest us':>10}")
            for k, us in r["parts_us"].items():
                fast = r["parts_min_us"].get(k)
                tail = "" if fast is None else f"{fast:10.0f}"
                print(f"  {k:28s} {us:9.0f} {100 * us / r['rebuild_us']:6.1f} {tail}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"results": rows}, fh, indent=1)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
