"""Where a hopper run's wall time goes: host time in the neighbour rebuilds, in the per-step
launches and flag reads, and (CUDA) GPU busy time per kernel.

Runs ``warpdem run`` in-process on a scene (default: the seed hopper) with Warp's CUDA activity
timer on (CUDA only) and the Simulation's ``_rebuild``, ``_integrate``, ``_forces`` and
``_read_flag`` wrapped in host timers, and prints one table. The host timers measure the
Python side of each call (on CUDA the launches are asynchronous: a call's time is the host's,
except where it syncs, when it includes waiting for the GPU). Meant for the launch-bound small
scenes (issue 8: "small N must not be launch-bound").

    python tools/profile_run.py --device cuda:0 --set run.discharge_max_s=1.0 --json prof_run.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections import defaultdict

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

#: a kernel's key less its factories' prefixes (``build_kernels__locals__make_pair_search__locals__pair_search``:
#: ``pair_search``)
_FACTORY = re.compile(r"build_kernels__locals__|make_\w+?__locals__")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene", nargs="?", default=None, help="config file (default: the seed hopper)")
    p.add_argument("--device", default="auto", help="cpu, cuda:0 or auto (CUDA where present; default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="run directory (default: a temporary one)")
    p.add_argument("--no-gpu-timer", action="store_true", help="host timers only (the activity timer costs a little)")
    p.add_argument("--cprofile", type=int, default=0, metavar="N",
                   help="also run under cProfile and print the N functions of most own host time (the host timers "
                        "stay on; the run is slower under it)")
    p.add_argument("--json")
    a = p.parse_args(argv)

    import tempfile

    import warp as wp

    from warpdem.config import default_config_path, load_config
    from warpdem.engine.simulation import Simulation
    from warpdem.run import resolve_device, run

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    host: dict[str, list[float]] = defaultdict(lambda: [0, 0.0])

    def timed(name: str, fn):
        def wrapper(self, *args, **kw):
            t = time.perf_counter()
            try:
                return fn(self, *args, **kw)
            finally:
                h = host[name]
                h[0] += 1
                h[1] += time.perf_counter() - t

        return wrapper

    for name in ("_rebuild", "_integrate", "_forces", "_read_flag", "_read_status", "_run_block", "advance",
                 # queued blocks (queue_blocks): the loop, the wait for a block's read-back, the block's launches
                 "_run_queued", "_take", "_launch_block", "_settle", "_rebuild_deferred", "_rebuild_finish",
                 # inside the rebuild: its count and fill halves, list building, the CPU threads' plan, the
                 # removed particles' books, launches
                 "_rebuild_count", "_rebuild_fill", "_check_finite", "_build_list", "_plan_chunks", "_book_removed",
                 "_launch"):
        setattr(Simulation, name, timed(name, getattr(Simulation, name)))
    sort = wp.utils.radix_sort_pairs
    wp.utils.radix_sort_pairs = lambda *args, **kw: timed("radix_sort", lambda self: sort(*args, **kw))(None)

    if a.device == "auto":
        a.device = resolve_device("auto")
    out = a.out or tempfile.mkdtemp(prefix="warpdem_prof_")
    overrides = [
        *a.overrides,
        f"numerics.device={json.dumps(a.device)}",
        f"output.dir={json.dumps(out)}",
        "output.quiet=true",
    ]
    cfg = load_config(a.scene or default_config_path(), overrides)
    gpu = a.device.startswith("cuda") and not a.no_gpu_timer
    if gpu:
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    prof = None
    if a.cprofile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    t0 = time.perf_counter()
    res = run(cfg)
    wall = time.perf_counter() - t0
    if prof is not None:
        import io
        import pstats

        prof.disable()
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(a.cprofile)
        print("\n".join(line for line in buf.getvalue().splitlines() if line.strip())[-12000:])
    rows = []
    if gpu:
        agg: dict[str, list[float]] = defaultdict(lambda: [0, 0.0])
        for r in wp.timing_end():
            name = _FACTORY.sub("", (r.name.split("(")[0] if r.name else "?").replace("forward kernel ", ""))
            g = agg[f"{r.filter}:{name}"]
            g[0] += 1
            g[1] += r.elapsed
        rows = sorted(({"name": k, "calls": c, "ms": ms} for k, (c, ms) in agg.items()), key=lambda d: -d["ms"])
    steps = res.steps
    report = {
        "scene": str(a.scene or default_config_path()),
        "device": a.device,
        "overrides": a.overrides,
        "status": res.status,
        "steps": steps,
        "particles_at_start": res.particles,
        "process_run_s": wall,
        "run_wall_s": res.wall_s,
        "gpu_busy_ms": sum(r["ms"] for r in rows) if gpu else None,
        "host": {k: {"calls": c, "s": s, "us_per_call": 1e6 * s / max(c, 1)} for k, (c, s) in host.items()},
        # the host's flag read-backs and the steps launched for nothing (a deferred block's steps after
        # the one that trips the rebuild flag), per neighbour rebuild
        "flag_reads": host["_read_status"][0] + host["_take"][0],
        "empty_steps": host["_integrate"][0] - steps,
        "rebuilds": host["_rebuild"][0] + host["_rebuild_deferred"][0],
        "gpu_rows": rows,
    }
    print(
        f"{report['scene']} on {a.device}: {res.status}, {steps} steps, run {wall:.2f} s "
        f"({1e6 * wall / max(steps, 1):.1f} us/step)"
    )
    nrb = max(report["rebuilds"], 1)
    print(f"per rebuild: {report['flag_reads'] / nrb:.2f} flag reads, {report['empty_steps'] / nrb:.2f} empty steps "
          f"({report['rebuilds']} rebuilds)")
    print(f"{'host call':<14} {'calls':>8} {'s':>8} {'us/call':>9} {'% run':>6}")
    for k, v in sorted(report["host"].items(), key=lambda kv: -kv[1]["s"]):
        print(f"{k:<14} {v['calls']:>8} {v['s']:>8.2f} {v['us_per_call']:>9.1f} {100 * v['s'] / wall:>6.1f}")
    if gpu:
        print(f"GPU busy {report['gpu_busy_ms'] / 1e3:.2f} s of {wall:.2f} s")
        print(f"{'GPU':<48} {'calls':>8} {'ms':>9} {'us/call':>8}")
        for r in rows[:20]:
            print(f"{r['name'][:48]:<48} {r['calls']:>8} {r['ms']:>9.1f} {1e3 * r['ms'] / r['calls']:>8.1f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(report, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
