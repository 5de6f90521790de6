"""Per-kernel GPU time of the DEM step on the benchmark packing (``warpdem bench``'s scene).

Runs the benchmark loop (forced rebuild every ``--rebuild-every`` steps, diagnostics every
``--output-every``) under Warp's CUDA activity timer and prints, per kernel / memcpy / memset,
the number of calls, the total GPU time and its share of the wall time, so that the wall time
not covered by GPU work (launch and host-sync overhead) is visible too, and the host's wall time
in the neighbour rebuilds and in the deferred blocks' flag reads. The kernel rows need CUDA; on
the CPU only the host rows are filled.

    python tools/profile_step.py --dim 2 --n 1000000 --steps 200 --json prof.json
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


def profile(
    dim: int,
    n: int,
    device: str,
    steps: int,
    rebuild_every: int,
    output_every: int,
    precision: str,
    force_pass: str | None = None,
    sync_every: int = 1,
    graphs: bool | None = None,
) -> dict:
    import warp as wp

    from warpdem.bench import build, run_sync_every, step_loop

    sync_every = run_sync_every(device, sync_every)
    sim = build(dim, n, device, precision, graphs=graphs, force_pass=force_pass, sync_every=sync_every,
                rebuild_every=rebuild_every)
    sim.advance(50, store=True)
    sim.diagnostics()
    wp.synchronize_device(device)
    # (_take: a queued block's read; _rebuild_deferred / _rebuild_finish: a rebuild read with the next block;
    # _adopt_rebuild: a speculative rebuild that ran on the device, queued behind its block)
    host = _host_timers(sim, ("_rebuild", "_rebuild_deferred", "_adopt_rebuild", "_rebuild_finish", "_read_status",
                              "_take"))
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    t0 = time.perf_counter()
    step_loop(sim, steps, output_every)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    results = wp.timing_end() if device != "cpu" else []
    agg: dict[str, list[float]] = defaultdict(lambda: [0, 0.0])
    for r in results:
        name = r.name.split("(")[0] if r.name else "?"
        name = _FACTORY.sub("", name)
        a = agg[f"{r.filter}:{name}"]
        a[0] += 1
        a[1] += r.elapsed
    rows = sorted(({"name": k, "calls": c, "ms": ms} for k, (c, ms) in agg.items()), key=lambda d: -d["ms"])
    gpu_ms = sum(r["ms"] for r in rows)
    return {
        "dim": dim,
        "n": sim.n,
        "steps": steps,
        "sync_every": sync_every,
        "wall_ms": wall * 1e3,
        "gpu_ms": gpu_ms,
        "particle_steps_per_s": sim.n * steps / wall,
        "gpu_bound_particle_steps_per_s": sim.n * steps / max(gpu_ms * 1e-3, 1e-12),
        "rows": rows,
        # host wall time in the rebuilds (each with its one host sync: on CUDA the GPU waits this out, less
        # the rebuild kernels' own time) and in the flag reads of the deferred blocks (each a sync) [ms]
        "host": {k.lstrip("_"): {"calls": c, "ms": 1e3 * t} for k, (c, t) in host.items()},
    }


def _host_timers(sim, names: tuple[str, ...]) -> dict[str, list]:
    """Wrap the Simulation's methods ``names`` (on the instance) in wall-clock timers: {name: [calls, s]}."""
    out: dict[str, list] = {}
    for name in names:
        fn = getattr(sim, name)
        acc = out[name] = [0, 0.0]

        def timed(*a, _fn=fn, _acc=acc, **kw):
            t0 = time.perf_counter()
            try:
                return _fn(*a, **kw)
            finally:
                _acc[0] += 1
                _acc[1] += time.perf_counter() - t0

        setattr(sim, name, timed)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", default=[2])
    p.add_argument("--n", type=int, nargs="+", default=[1_000_000])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--rebuild-every", type=int, default=20)
    p.add_argument("--output-every", type=int, default=100)
    p.add_argument("--precision", default="float32")
    p.add_argument(
        "--force-pass", choices=("scatter", "gather", "pairs", "records", "full"), default=None,
        help="default: the Simulation's",
    )
    p.add_argument("--sync-every", type=int, default=0, help="steps per host flag read (0: as a run, 16 on CUDA)")
    p.add_argument(
        "--graphs", choices=("on", "off"), default=None,
        help="left out (the default): the Simulation's schedule, the bench's (queued captured blocks, the rebuild "
        "speculated behind its block); on: the opt-in graphs=True path (one conditional graph a block, the rebuild "
        "on the host, no queued blocks; not what the bench runs); off also takes the captured rebuild and the "
        "queued blocks out (WARPDEM_CAPTURE_REBUILD=0, WARPDEM_CAPTURE_BLOCKS=0, WARPDEM_QUEUE_BLOCKS=0 unless "
        "set), so that every kernel shows on its own row",
    )
    p.add_argument("--json")
    a = p.parse_args(argv)
    graphs = None if a.graphs is None else a.graphs == "on"
    if graphs is False:  # (graphs=False alone leaves the rebuild captured and the speculated rebuild with it)
        for var in ("WARPDEM_CAPTURE_REBUILD", "WARPDEM_CAPTURE_BLOCKS", "WARPDEM_QUEUE_BLOCKS"):
            os.environ.setdefault(var, "0")
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    out = []
    for dim in a.dim:
        for n in a.n:
            r = profile(dim, n, a.device, a.steps, a.rebuild_every, a.output_every, a.precision, a.force_pass,
                        a.sync_every, graphs)
            out.append(r)
            print(
                f"\n== dim {dim}  n {r['n']}  steps {r['steps']}  wall {r['wall_ms']:.1f} ms  "
                f"GPU busy {r['gpu_ms']:.1f} ms  {r['particle_steps_per_s']:.3g} p-steps/s "
                f"(GPU-time bound {r['gpu_bound_particle_steps_per_s']:.3g})"
            )
            for k, h in r["host"].items():
                print(f"host {k}: {h['calls']} calls, {1e3 * h['ms'] / max(h['calls'], 1):.0f} us per call "
                      f"({100 * h['ms'] / r['wall_ms']:.1f} % of the wall time)")
            print(f"{'what':<48} {'calls':>6} {'ms':>9} {'us/call':>9} {'% wall':>7}")
            for row in r["rows"][:25]:
                print(
                    f"{row['name'][:48]:<48} {row['calls']:>6} {row['ms']:>9.3f} "
                    f"{1e3 * row['ms'] / row['calls']:>9.1f} {100 * row['ms'] / r['wall_ms']:>7.1f}"
                )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
