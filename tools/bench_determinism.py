"""Cost of Warp's deterministic mode on CUDA: the DEM step timed with ``Simulation(deterministic=...)``
off and on, captured step blocks off and on, on the benchmark packing of ``warpdem bench`` (a dense
lattice on a floor, periodic horizontally, linear contacts with friction; neighbour rebuilds forced
every ``--rebuild-every`` steps, diagnostics stored every ``--output-every`` steps).

For each case it also reruns the timed segment from a checkpoint taken before it and compares every
device array and host book bit for bit (``bit_identical_rerun``): expected True with the mode on,
usually False without it on CUDA (float atomics), always True on CPU.

Runs on a GPU machine without network (needs only warpdem, numpy, warp). Writes
``$OUT/bench_determinism.json`` when ``OUT`` is set, and ``--json FILE`` if given; prints a table.

    python3 tools/bench_determinism.py --device cuda:0 --dim 2 --n 12000 100000 1000000 --steps 200
    python3 tools/bench_determinism.py --device cuda:0 --dim 3 --n 12000 1000000 --steps 200

(one call per dimension keeps each under 10 minutes: new kernel variants compile, and a 1e6-sphere
checkpoint is about 0.8 GB, written twice per case.)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def build(dim: int, n: int, device: str, graphs: bool, deterministic: bool, graph_block: int = 16):
    """The packing of :func:`warpdem.bench.build`, with the deterministic option."""
    from warpdem.bench import build as bench_build

    return bench_build(dim, n, device, "float32", graphs, graph_block, deterministic=deterministic)


def _segment(sim, steps: int, rebuild_every: int, output_every: int) -> None:
    done = 0
    while done < steps:
        block = min(rebuild_every if rebuild_every > 0 else output_every, steps - done)
        store = (done + block) % output_every == 0 or done + block == steps
        sim.advance(block, store=store)
        if store:
            sim.diagnostics()
        done += block
        if rebuild_every > 0:
            sim._flags.fill_(1)  # force a neighbour rebuild at the next step, as a flowing hopper does


def _state_bytes(sim, path: str) -> dict[str, bytes]:
    from warpdem.engine import checkpoint

    checkpoint.save(sim, path)
    with np.load(path) as z:
        out = {k: z[k].tobytes() for k in z.files if k != "meta.json"}
    meta = checkpoint.read_meta(path)
    out["host_values"] = json.dumps(meta["host_values"], sort_keys=True).encode()
    os.unlink(path)
    return out


def bench_case(dim: int, n: int, device: str, graphs: bool, det: bool, a: argparse.Namespace, tmp: str) -> dict:
    import warp as wp

    from warpdem.engine import Simulation

    row: dict = {"dim": dim, "n_requested": n, "device": device, "graphs": graphs, "deterministic": det}
    t0 = time.perf_counter()
    try:
        sim = build(dim, n, device, graphs, det, a.graph_block)
        _segment(sim, a.warmup, a.rebuild_every, a.output_every)  # compile, capture, first allocations
        wp.synchronize_device(device)
        row["setup_and_compile_s"] = time.perf_counter() - t0
        start = os.path.join(tmp, f"start_{dim}_{n}_{int(graphs)}_{int(det)}.npz")
        sim.checkpoint(start)
        t0 = time.perf_counter()
        _segment(sim, a.steps, a.rebuild_every, a.output_every)
        wp.synchronize_device(device)
        wall = time.perf_counter() - t0
        first = _state_bytes(sim, start + ".end1.npz")
        again = Simulation.from_checkpoint(
            start, device=device, graphs=graphs, graph_block=a.graph_block, deterministic=det
        )
        _segment(again, a.steps, a.rebuild_every, a.output_every)
        second = _state_bytes(again, start + ".end2.npz")
        os.unlink(start)
        differ = sorted(k for k in first if first[k] != second.get(k))
        row.update(
            n=sim.n,
            steps=a.steps,
            wall_s=wall,
            ms_per_step=1e3 * wall / a.steps,
            particle_steps_per_s=sim.n * a.steps / wall,
            contacts_per_particle=sim.diagnostics()["contacts"] / max(sim.n, 1),
            rebuilds=a.steps // a.rebuild_every if a.rebuild_every > 0 else None,
            bit_identical_rerun=not differ,
            differing_entries=differ[:12],
            graph_captures=sim.graph_captures,
        )
    except Exception as e:  # noqa: BLE001  (a failing case is a result: record it, go on)
        row["error"] = f"{type(e).__name__}: {e}"[:2000]
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--dim", type=int, nargs="+", choices=(2, 3), default=[2, 3])
    p.add_argument("--n", type=int, nargs="+", default=[12000, 100000, 1000000])
    p.add_argument("--steps", type=int, default=200, help="timed steps per case")
    p.add_argument("--warmup", type=int, default=40, help="untimed steps first (compile, graph capture)")
    p.add_argument("--rebuild-every", type=int, default=20)
    p.add_argument("--output-every", type=int, default=100)
    p.add_argument("--graphs", nargs="+", choices=("off", "on"), default=["off", "on"])
    p.add_argument(
        "--graph-block", type=int, default=16, help="steps per captured block (< --rebuild-every, or no block fills)"
    )
    p.add_argument("--json", metavar="FILE", help="also write the results here")
    a = p.parse_args(argv)

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    rows = []
    print(f"{'dim':>3} {'n':>9} {'graphs':>6} {'det':>4} {'ms/step':>9} {'p-steps/s':>11} {'cost':>6} {'rerun==':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for dim in a.dim:
            for n in a.n:
                for g in a.graphs:
                    base = None
                    for det in (False, True):
                        row = bench_case(dim, n, a.device, g == "on", det, a, tmp)
                        if "error" in row:
                            print(f"{dim:>3} {n:>9} {g:>6} {det!s:>4} error: {row['error'][:300]}", flush=True)
                        else:
                            if det and base is not None:
                                row["cost_vs_off"] = row["ms_per_step"] / base
                            base = row["ms_per_step"] if not det else base
                            cost = f"{row['cost_vs_off']:.2f}x" if "cost_vs_off" in row else "-"
                            print(
                                f"{dim:>3} {row['n']:>9} {g:>6} {det!s:>4} {row['ms_per_step']:>9.3f} "
                                f"{row['particle_steps_per_s']:>11.4g} {cost:>6} {row['bit_identical_rerun']!s:>7}",
                                flush=True,
                            )
                        rows.append(row)
    meta = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "warp": wp.__version__,
        "device_name": wp.get_device(a.device).name,
        "args": vars(a),
    }
    doc = {"meta": meta, "results": rows}
    paths = [a.json] if a.json else []
    if os.environ.get("OUT"):
        os.makedirs(os.environ["OUT"], exist_ok=True)
        paths.append(os.path.join(os.environ["OUT"], "bench_determinism.json"))
    for path in paths:
        with open(path, "w") as fh:
            json.dump(doc, fh, indent=1)
        print(f"wrote {path}")
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
