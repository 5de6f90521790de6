"""Time of one neighbour rebuild, split by kernel (the bench's packing): host wall time on the CPU, GPU time on CUDA.

Builds ``warpdem bench``'s dense packing, runs 200 steps of its schedule, then times ``repeat``
rebuilds (``Simulation._rebuild``) and, within them, each kernel launch, the radix sort and the
scans. On the CPU every launch returns when its kernel is done, so a launch's wall time is its
kernel's time; the rest of the rebuild (``other``) is the host's own work (argument packing, numpy
read-backs, the CPU threads' plans). The pair and wall searches run twice a rebuild, count (#0)
then fill (#1).

    python tools/time_rebuild.py --dim 2 3 --n 12000 [--repeat 30] [--json rebuild.json]

On CUDA (``--device cuda:0``) the times are the GPU's, from CUDA events around each launch, with a spin
kernel queued ahead of each part so that the host is ahead of the device and no launch waits for the host.
Besides the split of the eager rebuild it times the rebuild as the bench runs it (``Simulation._rebuild_deferred``:
the captured count graph, the captured tail and the rebuild step's force pass; the force pass alone is timed too,
so the rebuild's own cost is their difference), the captured count part on its own, and one step (integrate and
force pass). Set against the bench's wall time with and without forced rebuilds, it says whether a rebuild's cost
is the GPU's work or the GPU waiting (docs/performance.md, session 41).

    python tools/time_rebuild.py --device cuda:0 --dim 2 --n 100000 1000000 --json rebuild_gpu.json

Run it under two trees to compare them (``PYTHONPATH=_ab/<commit> python tools/time_rebuild.py``
after ``tools/ab_trees.py prepare <commit>``); docs/performance.md, change 69.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections import defaultdict

# (appended: a PYTHONPATH tree, such as _ab/<commit>, comes first)
sys.path.append(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

#: a kernel's key less its factories' prefixes (``build_kernels__locals__make_pair_search__locals__pair_search``:
#: ``pair_search``)
_FACTORY = re.compile(r"build_kernels__locals__|make_\w+?__locals__")


def time_rebuild(dim: int, n: int, repeat: int = 30, cpu_threads: int = 1) -> dict:
    """Per-kernel host time [us per rebuild] of ``repeat`` rebuilds of the bench packing on the CPU."""
    import warp as wp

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
            name = label or _FACTORY.sub("", getattr(a[0], "key", str(a[0])))
            if "_search" in name and label is None:  # count, then fill
                k = seen[name]
                seen[name] = k + 1
                name = f"{name}#{k % 2}"
            acc[name] += dt
            best[name] = min(best.get(name, dt), dt)
            calls[name] += 1
            return out

        return wrapper

    # (every serial kernel of the rebuild goes through Simulation._launch, named by its first argument: a plain
    # wp.launch or, since change 113, a pooled direct call on the CPU too. On the CPU threads the searches' blocks
    # run in _run_parallel, named here by the search whose blocks _search_call made (count #0, fill #1), and the
    # gather and list_span in _launch_split (change 111), named by their kernel)
    saved = (wp.utils.radix_sort_pairs, wp.utils.array_scan)
    sim._launch = timed(sim._launch)
    wp.utils.radix_sort_pairs = timed(saved[0], "radix_sort")
    wp.utils.array_scan = timed(saved[1], "scan")
    made: list[str] = []  # the searches whose blocks were made since the last parallel run
    search_call, run_parallel, launch_split = sim._search_call, sim._run_parallel, sim._launch_split
    split = [False]  # (inside _launch_split: its own parallel run is its time)

    def on_search_call(name, key, inputs, dim):
        kernel, _, rest = key.partition("@")
        made.append(f"{_FACTORY.sub('', kernel)}#{rest.split('.')[0]} (threads)")
        return search_call(name, key, inputs, dim)

    def on_run_parallel(calls):
        label = made[-1] if made and not split[0] else None
        made.clear()
        return (timed(run_parallel, label) if label else run_parallel)(calls)

    def on_launch_split(name, *a, **k):
        if sim._pool is None:  # (one thread: a plain launch, which _launch times)
            return launch_split(name, *a, **k)
        split[0] = True
        try:
            return timed(launch_split, f"{name} (threads)")(name, *a, **k)
        finally:
            split[0] = False

    sim._search_call = on_search_call
    sim._run_parallel = on_run_parallel
    sim._launch_split = on_launch_split
    try:
        walls = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            sim._rebuild()
            walls.append(time.perf_counter() - t0)
        total = sum(walls) / repeat
    finally:
        wp.utils.radix_sort_pairs, wp.utils.array_scan = saved
        del sim._launch, sim._search_call, sim._run_parallel, sim._launch_split
    parts = {k: acc[k] / repeat * 1e6 for k in sorted(acc, key=lambda k: -acc[k])}
    parts["other"] = total * 1e6 - sum(parts.values())
    return {"dim": dim, "n": n, "cpu_threads": cpu_threads, "repeat": repeat, "rebuild_us": total * 1e6,
            "rebuild_min_us": min(walls) * 1e6, "parts_us": parts,
            "parts_min_us": {k: best[k] * 1e6 * calls[k] / repeat for k in parts if k in best},
            "calls_per_rebuild": {k: calls[k] / repeat for k in calls}}


def _spin_kernel():
    global wp  # (the kernel's annotations are read from the module's globals: from __future__ import annotations)
    import warp as wp

    @wp.kernel
    def spin(iters: int, out: wp.array(dtype=wp.float32)):
        # one thread's chain of dependent multiply-adds (~2 ns each): keeps the device busy while the host queues
        x = float(0.0)
        for _ in range(iters):
            x = x * 0.999 + 1.0
        out[0] = x

    return spin


def _eager_parts(sim, device, ev, ahead, ms) -> tuple[float, dict[str, float]]:
    """One eager rebuild (``capture_rebuild`` off) with an event pair around every launch, sort and scan:
    (its GPU time [ms], {part: GPU time [ms]}); ``other``: the copies, memsets and gaps between them."""
    import warp as wp

    import warpdem.engine.simulation as S

    sort0, scan0, sync0, launch1 = wp.utils.radix_sort_pairs, wp.utils.array_scan, S.wp.synchronize_device, sim._launch
    seen: dict[str, int] = defaultdict(int)
    marks: list = []

    def timed(fn, label=None):  # (a rebuild's kernels go through Simulation._launch: its first argument names them)
        def wrapper(*args, **kw):
            e0 = ev()
            out = fn(*args, **kw)
            e1 = ev()
            name = label or str(args[0])
            if "_search" in name:  # count, then fill
                c = seen[name]
                seen[name] = c + 1
                name = f"{name}#{c % 2}"
            marks.append((name, e0, e1))
            return out

        return wrapper

    def sync(*args, **kw):  # the rebuild's one host sync: the count part ends here, the fill is queued after a spin
        marks.append(("|sync", ev(), None))
        sync0(*args, **kw)
        ahead()
        marks.append(("|fill", ev(), None))

    capture = sim.capture_rebuild
    sim.capture_rebuild = False
    sim._launch = timed(launch1)
    wp.utils.radix_sort_pairs, wp.utils.array_scan = timed(sort0, "radix_sort"), timed(scan0, "scan")
    S.wp.synchronize_device = sync
    try:
        ahead()
        e_start = ev()
        sim._rebuild()
        e_end = ev()
    finally:
        del sim._launch
        wp.utils.radix_sort_pairs, wp.utils.array_scan = sort0, scan0
        S.wp.synchronize_device = sync0
        sim.capture_rebuild = capture
    sync0(device)
    e_sync = next(m[1] for m in marks if m[0] == "|sync")
    e_fill = next(m[1] for m in marks if m[0] == "|fill")
    total = ms(e_start, e_sync) + ms(e_fill, e_end)
    this: dict[str, float] = defaultdict(float)
    for name, e0, e1 in marks:
        if e1 is not None:
            this[name] += ms(e0, e1)
    this["other (copies, memsets, gaps)"] = total - sum(this.values())
    return total, this


def time_rebuild_gpu(dim: int, n: int, device: str = "cuda:0", repeat: int = 30, spin_iters: int = 1 << 20) -> dict:
    """GPU time [us] of the bench packing's neighbour rebuild on CUDA: split by kernel (eager), whole as the
    bench runs it (deferred and captured), and one step for scale. Medians over ``repeat``."""
    import numpy as np
    import warp as wp

    from warpdem.bench import build, run_sync_every, step_loop

    sim = build(dim, n, device, "float32", sync_every=run_sync_every(device, 0), rebuild_every=20)
    step_loop(sim, 200, 100)  # (the bench's schedule: every graph captured, every kernel loaded)
    wp.synchronize_device(device)
    spin, spin_out = _spin_kernel(), wp.zeros(1, dtype=wp.float32, device=device)

    def ev():
        e = wp.Event(device, enable_timing=True)
        wp.record_event(e)
        return e

    def ahead():  # the host gets ahead of the device: what is queued next waits for the spin, not for the host
        wp.launch(spin, dim=1, inputs=[spin_iters, spin_out], device=device)

    def ms(a, b) -> float:
        return wp.get_event_elapsed_time(a, b, synchronize=True)

    modes = {
        "deferred": [],  # the bench's rebuild: captured count graph, captured tail + the rebuild step's force pass
        "forces": [],  # the force pass alone
        "step": [],  # integrate + force pass
        "captured_count": [],  # the count part as one captured graph (up to the host sync)
        "eager": [],  # the rebuild launched kernel by kernel (count, sync, fill)
    }
    parts: dict[str, list[float]] = defaultdict(list)
    for _ in range(repeat):
        ahead(); e0 = ev(); sim._forces(); e1 = ev(); modes["forces"].append(ms(e0, e1))  # noqa: E702
        ahead(); e0 = ev(); sim._integrate(); sim._forces(); e1 = ev(); modes["step"].append(ms(e0, e1))  # noqa: E702
        ahead(); e0 = ev(); sim._rebuild_deferred(); e1 = ev(); modes["deferred"].append(ms(e0, e1))  # noqa: E702
        sim._rebuild_finish()
        ahead(); e0 = ev(); fills = sim._rebuild_launch_count(); e1 = ev()  # noqa: E702
        modes["captured_count"].append(ms(e0, e1))
        wp.copy(sim._rb_host, sim._rb_status)
        wp.synchronize_device(device)
        sim._rebuild_fill(sim.n, [int(v) for v in sim._rb_host.numpy()], *fills)
        sim._forces()
        total, this = _eager_parts(sim, device, ev, ahead, ms)
        modes["eager"].append(total)
        for name, t in this.items():
            parts[name].append(t)
        sim._forces()  # (the rebuild step's force pass, as after any rebuild)
    wp.synchronize_device(device)

    def med(v: list[float]) -> float:
        return float(np.median(v)) * 1e3

    out = {k: med(v) for k, v in modes.items()}
    out["deferred_less_forces"] = out["deferred"] - out["forces"]
    return {"dim": dim, "n": sim.n, "device": str(wp.get_device(device)), "repeat": repeat,
            "gpu_us": out, "eager_parts_us": {k: med(v) for k, v in sorted(parts.items(), key=lambda kv: -med(kv[1]))},
            "settings": {k: bool(getattr(sim, k)) for k in ("capture_rebuild", "queue_blocks", "defer_rebuild",
                                                           "capture_tail", "speculate_rebuild", "capture_blocks")}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", default=[2])
    p.add_argument("--n", type=int, nargs="+", default=[12000])
    p.add_argument("--repeat", type=int, default=30, help="rebuilds timed")
    p.add_argument("--threads", type=int, default=1, help="numerics.cpu_threads (CPU)")
    p.add_argument("--device", default="cpu", help="cpu (host wall time) or a CUDA device (GPU time)")
    p.add_argument("--json")
    a = p.parse_args(argv)
    if a.repeat < 1:
        p.error(f"--repeat must be >= 1, got {a.repeat}")
    import warp as wp

    wp.config.quiet = True
    rows = []
    for dim in a.dim:
        for n in a.n:
            if a.device != "cpu":
                r = time_rebuild_gpu(dim, n, a.device, a.repeat)
                g = r["gpu_us"]
                print(f"dim {dim}  n {r['n']}  {r['device']}  GPU us (median of {a.repeat}): "
                      + "  ".join(f"{k} {v:.1f}" for k, v in g.items()))
                print(f"  settings: {r['settings']}")
                print(f"  {'eager rebuild part':32s} {'GPU us':>8} {'%':>6}")
                for k, us in r["eager_parts_us"].items():
                    print(f"  {k:32s} {us:8.1f} {100 * us / g['eager']:6.1f}")
            else:
                r = time_rebuild(dim, n, a.repeat, a.threads)
                print(f"dim {dim}  n {n}  threads {a.threads}: {r['rebuild_us']:.0f} us per rebuild (mean; "
                      f"fastest {r['rebuild_min_us']:.0f} us)")
                print(f"  {'part':28s} {'mean us':>9} {'% mean':>6} {'fastest us':>10}")
                for k, us in r["parts_us"].items():
                    fast = r["parts_min_us"].get(k)
                    tail = "" if fast is None else f"{fast:10.0f}"
                    print(f"  {k:28s} {us:9.0f} {100 * us / r['rebuild_us']:6.1f} {tail}")
            rows.append(r)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"results": rows}, fh, indent=1)
        print(f"wrote {a.json}")
    return 0

if __name__ == "__main__":
    sys.exit(main())
