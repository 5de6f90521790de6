"""The launch-and-latency floor under a step at small N (issue 8's flat-cost target), measured on the device.

The flat-cost target asks the cost per particle-step at 1e5 discs to be within 20 % of 1e7's. Fitted as
t(N) = a + b N a step (``tools/plot_bench.py --flat``), the H100 allows a fixed cost a of about 4.6 us a step at
1e5 (session 57, from session 55's rows), and warpdem's step has 17.6 us. This tool measures what any design pays
whatever its work: a kernel's cost when it does almost nothing, and the cost of each *dependent* global load a
thread makes (a force pass's thread reads its slot, then the partner's index, then the partner's state: a chain).

One kernel, ``chain``: thread i follows a map k times (j = map[j], starting at j = i) and stores the j it reached.
k = 0 is a kernel that stores one int a thread (the launch floor); each further k adds one dependent load. Two maps:

  near    map[i] = i + a random offset in [-64, 64] (clipped): the partners of a cell-ordered row, mostly in cache
  random  a uniform random map over all N rows: each load a cache miss while the array is larger than L2

Each (N, map, k) is timed as R launches captured in one CUDA graph (what the bench's captured blocks do), the graph
launched G times between device syncs, best of three; on the CPU as R launches of one recorded launch (the host's
launch cost and Warp's per-thread loop: the CPU's own floor, not a GPU's). Per (N, map) it fits t(k) = t0 + k lat
(the launch floor t0 [us], the latency of a dependent load lat [ns]) and, over N at k = 0, t(N) = a + b N. Against
the allowed fixed cost (``--allowed-us``) it prints how many near-empty kernels a step could launch and how many
dependent loads one kernel a step could chain, at N = 1e5 (``--at``). lat is what one more dependent load a thread
adds to the kernel: the latency of a load where the threads fit in one wave (1e5 on an H100, which holds 270,336),
a throughput cost where they do not. Run:

    python tools/launch_floor.py --device cuda:0 --n 1000 100000 1000000 10000000 --json floor.json
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402


@wp.kernel
def chain(jmap: wp.array(dtype=wp.int32), k: int, out: wp.array(dtype=wp.int32)):
    """Thread i: j = i, then j = jmap[j] k times (each load needs the one before); out[i] = j."""
    i = wp.tid()
    j = i
    for _ in range(k):
        j = jmap[j]
    out[i] = j


MAPS = ("near", "random")
NEAR = 64  # the near map's largest offset [rows]: a cell-ordered row's partners lie a few cells' rows away


def make_map(kind: str, n: int, seed: int = 0) -> np.ndarray:
    """The map a chain follows over ``n`` rows (int32, shape (n,), values in [0, n))."""
    rng = np.random.default_rng(seed)
    if kind == "near":
        return np.clip(np.arange(n) + rng.integers(-NEAR, NEAR + 1, n), 0, n - 1).astype(np.int32)
    if kind == "random":
        return rng.integers(0, n, n).astype(np.int32)
    raise ValueError(f"map {kind!r}: allowed {', '.join(MAPS)}")


def follow(jmap: np.ndarray, k: int) -> np.ndarray:
    """What ``chain`` stores: the map applied k times to each row (numpy, the check)."""
    j = np.arange(jmap.size, dtype=np.int32)
    for _ in range(k):
        j = jmap[j]
    return j


def line_fit(x, y) -> tuple[float, float]:
    """Least squares y = p + q x; returns (p, q). Two or more points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    (p, q), *_ = np.linalg.lstsq(np.stack([np.ones_like(x), x], axis=1), y, rcond=None)
    return float(p), float(q)


def time_kernel(device, jmap, k: int, out, reps: int, graphs: int) -> float:
    """Seconds a launch of ``chain`` (best of three): R launches in one captured graph, launched G times between
    syncs, on CUDA; R launches of one recorded launch (``record_cmd``, as the engine's hot launches) between syncs
    on the CPU."""
    n = jmap.shape[0]
    launch = lambda: wp.launch(chain, dim=n, inputs=[jmap, k, out], device=device)  # noqa: E731
    launch()  # (compiles and loads the module outside the timing)
    wp.synchronize_device(device)
    if device.is_cuda:
        with wp.ScopedCapture(device=device) as cap:
            for _ in range(reps):
                launch()
        wp.capture_launch(cap.graph)
        wp.synchronize_device(device)
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            for _ in range(graphs):
                wp.capture_launch(cap.graph)
            wp.synchronize_device(device)
            best = min(best, (time.perf_counter() - t) / (graphs * reps))
        return best
    cmd = wp.launch(chain, dim=n, inputs=[jmap, k, out], device=device, record_cmd=True)  # (as the engine's)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(reps):
            cmd.launch()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t) / reps)
    return best


def measure(device, ns, maps, ks, reps: int, graphs: int, check: bool = True) -> dict:
    """Rows {n, map, k, us} and per (n, map) the fit t(k) = t0 + k lat; ``check``: each chain's stores equal
    :func:`follow`'s (so the loads were made and the walk is right)."""
    rows, fits = [], []
    for n in ns:
        out = wp.zeros(n, dtype=wp.int32, device=device)
        for m in maps:
            host = make_map(m, n)
            jmap = wp.array(host, dtype=wp.int32, device=device)
            us = []
            for k in ks:
                t = time_kernel(device, jmap, k, out, reps, graphs)
                if check and not np.array_equal(out.numpy(), follow(host, k)):
                    raise RuntimeError(f"chain on {device} (n={n}, map={m}, k={k}) did not store the map's walk")
                us.append(t * 1e6)
                rows.append({"n": int(n), "map": m, "k": int(k), "us": t * 1e6})
            if len(ks) >= 2:
                t0, lat = line_fit(ks, us)
                fits.append({"n": int(n), "map": m, "t0_us": t0, "load_ns": lat * 1e3})
    return {"rows": rows, "fits": fits}


def budget(res: dict, ns, allowed_us: float, at: int = 100_000) -> dict:
    """At N = ``at`` (the flat-cost target's smallest N; else the smallest measured N): the k = 0 kernel's cost,
    how many such kernels fit in ``allowed_us`` a step, and how many dependent loads (the slower map's latency)
    one kernel a step can chain within it; over N at k = 0 the fit t(N) = a + b N [us, ns a row]."""
    n0 = at if at in ns else min(ns)
    k0 = {r["map"]: r["us"] for r in res["rows"] if r["n"] == n0 and r["k"] == 0}
    out = {"allowed_us": allowed_us, "n": int(n0)}
    if k0:
        t0 = min(k0.values())
        out["empty_kernel_us"] = t0
        out["kernels_in_allowed"] = allowed_us / t0
        lats = [f["load_ns"] for f in res["fits"] if f["n"] == n0]
        if lats:
            lat = max(lats)
            out["load_ns"] = lat
            out["loads_in_one_kernel"] = max(0.0, (allowed_us - t0) * 1e3 / lat) if lat > 0 else None
    by_n = {}
    for r in res["rows"]:
        if r["k"] == 0:
            by_n[r["n"]] = min(by_n.get(r["n"], np.inf), r["us"])
    if len(by_n) >= 2:
        a, b = line_fit(sorted(by_n), [by_n[n] for n in sorted(by_n)])
        out["empty_fit"] = {"a_us": a, "b_ns_per_row": b * 1e3}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default=None, help="cpu or cuda:0 (default: cuda:0 where present)")
    p.add_argument("--n", type=float, nargs="+", default=[1e3, 1e5, 1e6, 1e7], help="threads (rows) a kernel")
    p.add_argument("--maps", nargs="+", default=list(MAPS), choices=MAPS)
    p.add_argument("--k", type=int, nargs="+", default=[0, 1, 2, 4, 8, 16], help="dependent loads a thread")
    p.add_argument("--reps", type=int, default=200, help="launches in one captured graph (CPU: between syncs)")
    p.add_argument("--graphs", type=int, default=5, help="graph launches between syncs (CUDA)")
    p.add_argument("--allowed-us", type=float, default=4.6,
                   help="the fixed cost a step the flat-cost target allows at the smallest N [us] "
                        "(4.6: the H100's, tools/plot_bench.py --flat on session 55's rows)")
    p.add_argument("--at", type=float, default=1e5, help="the N the budget is read at (default 1e5)")
    p.add_argument("--json", help="write the rows, fits and budget here")
    a = p.parse_args(argv)
    ns = sorted({int(x) for x in a.n})
    if ns[0] < 1 or any(k < 0 for k in a.k) or a.reps < 1 or a.graphs < 1:
        p.error("--n, --reps and --graphs must be >= 1 and --k >= 0")
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = wp.get_device(a.device or ("cuda:0" if wp.get_cuda_device_count() else "cpu"))
    res = measure(device, ns, a.maps, sorted(set(a.k)), a.reps, a.graphs)
    res["budget"] = budget(res, ns, a.allowed_us, int(a.at))
    res["device"] = f"{device.alias} ({device.name})"
    res["graphs"] = bool(device.is_cuda)
    print(f"# {res['device']}: us a launch of `chain` ({'in a captured graph' if device.is_cuda else 'recorded'})")
    print(f"{'N':>10} {'map':>7} " + " ".join(f"{'k=' + str(k):>9}" for k in sorted(set(a.k))))
    for n in ns:
        for m in a.maps:
            us = [r["us"] for r in res["rows"] if r["n"] == n and r["map"] == m]
            print(f"{n:>10} {m:>7} " + " ".join(f"{u:9.2f}" for u in us))
    if res["fits"]:
        print(f"\n{'N':>10} {'map':>7} {'t0 us':>9} {'load ns':>9}   (t(k) = t0 + k lat)")
        for f in res["fits"]:
            print(f"{f['n']:>10} {f['map']:>7} {f['t0_us']:9.2f} {f['load_ns']:9.1f}")
    b = res["budget"]
    if "empty_kernel_us" in b:
        print(f"\nat N = {b['n']}: a k = 0 kernel {b['empty_kernel_us']:.2f} us; {b['allowed_us']:.1f} us allowed "
              f"a step holds {b['kernels_in_allowed']:.1f} such kernels", end="")
        if b.get("loads_in_one_kernel") is not None:
            print(f", or one kernel chaining {b['loads_in_one_kernel']:.1f} dependent loads "
                  f"({b['load_ns']:.0f} ns each)")
        else:
            print()
    if "empty_fit" in b:
        print(f"k = 0 over N: t(N) = {b['empty_fit']['a_us']:.2f} us + {b['empty_fit']['b_ns_per_row']:.4f} ns x N")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
