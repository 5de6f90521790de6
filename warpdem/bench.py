"""Benchmark of the DEM step alone on a dense, settled-like packing (2D discs or 3D spheres).

The packing is a lattice (hexagonal in 2D, FCC in 3D) with 0.1 % overlap, resting on a
floor wall under gravity, periodic in the horizontal axes, with the seed scene's contact
law (linear, kn = kt = 1e5 N/m, zeta = 0.1, mu = 0.5, tangential history). Neighbour
rebuilds are forced at every ``--rebuild-every``-th step, 20 by default: more often than the seed hopper,
which with the 0.4 d skin rebuilds every ~34 steps in steady discharge and every ~42 over a whole run
(session 59, docs/performance.md; the test runs on the device, so a deferred-sync block stops there as a
run's does). Diagnostics are stored every ``--output-every`` steps, as a hopper run does. Prints a table;
``--json FILE`` writes one object per N.

Bandwidth bound: ``bytes_per_particle_step`` is the traffic a fully fused step cannot avoid
(:func:`min_bytes_per_particle_step`: each particle's state read and written once, its
constants and force accumulator, and per contact the partner index and the tangential
history read and written); ``bound_fraction`` = measured rate / (copy bandwidth of the device,
measured here by a large device-to-device copy / those bytes).

    warpdem bench --dim 2 --n 1000 10000 100000 --device cpu --steps 200
    python tools/bench_step.py ...        (the same)
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time

import numpy as np


def lattice(dim: int, n: int, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (n, dim) of a near-cubic lattice block of spacing 2 r (1 - 1e-3), and the
    periodic box [lo, hi) in the horizontal axes."""
    a = 2.0 * r * (1.0 - 1e-3)
    if dim == 2:
        nx = max(4, int(round(math.sqrt(n * math.sqrt(3) / 2))))
        nx += nx % 2
        ny = math.ceil(n / nx)
        j, i = np.divmod(np.arange(nx * ny), nx)
        x = (i + 0.5 * (j % 2)) * a
        y = r + j * a * math.sqrt(3) / 2
        pos = np.stack([x, y], 1)[:n]
        lo = np.array([-0.25 * a, -10 * r])
        hi = np.array([nx * a - 0.25 * a, (ny + 10) * a])
    else:
        m = max(3, int(round((n / 4) ** (1 / 3))))
        cells = np.stack(np.meshgrid(np.arange(m), np.arange(m), np.arange(4 * m), indexing="ij"), -1).reshape(-1, 3)
        basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
        c = a * math.sqrt(2)
        pts = ((cells[:, None, :] + basis[None]) * c).reshape(-1, 3)
        pts = pts[np.lexsort((pts[:, 1], pts[:, 0], pts[:, 2]))][:n]
        pts[:, 2] += r
        pos = pts
        lo = np.array([-0.25 * c, -0.25 * c, -10 * r])
        hi = np.array([m * c - 0.25 * c, m * c - 0.25 * c, pts[:, 2].max() + 10 * r])
    return pos, lo, hi


def build(
    dim: int,
    n: int,
    device: str,
    precision: str,
    graphs: bool | None = None,
    graph_block: int = 32,
    track_energy: bool = True,
    deterministic: bool = False,
    force_pass: str | None = None,
    cpu_threads: int = 1,
    books: str | None = None,
    sync_every: int = 1,
    list_lanes: int | None = None,
    rebuild_every: int = 0,
):
    from warpdem.engine import LinearContact, Scene, Simulation
    from warpdem.walls import Domain, Plane, Segment

    r = 0.001135
    pos, lo, hi = lattice(dim, n, r)
    n = len(pos)
    if dim == 2:
        walls = (Segment([lo[0] - 1.0, 0.0], [hi[0] + 1.0, 0.0], name="floor"),)
        periodic = (True, False)
    else:
        walls = (Plane([0, 0, 0], [0, 0, 1], name="floor"),)
        periodic = (True, True, False)
    scene = Scene(
        dim=dim,
        radius=np.full(n, r),
        density=2580.0,
        contact=LinearContact(kn=1e5, kt=1e5, damping_ratio=0.1, friction=0.5),
        domain=Domain(lo=lo, hi=hi, periodic=periodic),
        walls=walls,
    )
    rng = np.random.default_rng(1)
    vel = rng.normal(0, 1e-3, pos.shape)
    from warpdem.config import NumericsConfig

    if force_pass == "auto":  # the pass a run takes (None: the Simulation's default, scatter)
        from warpdem.run import auto_force_pass

        force_pass = auto_force_pass(scene, device, precision, track_energy, cpu_threads)

    return Simulation(
        scene,
        pos,
        vel,
        skin=NumericsConfig.skin_fraction * 2.0 * r,  # a run's Verlet skin (numerics.skin_fraction x d)
        device=device,
        precision=precision,
        graphs=graphs,
        graph_block=graph_block,
        track_energy=track_energy,
        deterministic=deterministic,
        force_pass=force_pass,
        cpu_threads=cpu_threads,
        books=books,
        sync_every=sync_every,
        list_lanes=list_lanes,
        rebuild_every=rebuild_every,
    )


def min_bytes_per_particle_step(
    dim: int, precision: str, contacts_per_particle: float, force_pass: str = "scatter"
) -> float:
    """Minimum memory traffic of one step per particle [bytes] (see the module docstring):
    state x, v, spin read + written 2 (2 d + q) s; radius, 1/m, 1/I read 3 s; force and torque
    accumulated and read back 2 (d + q) s; list offset 4; per contact (half list) index 4 and
    history read + written 2 d s. s = 4 or 8 bytes, q = 1 spin component in 2D, 3 in 3D.
    2D float32 with 3 contacts: 140 B; 3D float32 with 6 contacts: 304 B.
    The gather pass (``force_pass="gather"``) also reads its reverse row: offset 4 and per
    contact the slot and owner indices 8 and the history d s: 192 B per disc, 428 B per sphere.
    The pair-parallel pass (``"pairs"``) reads each slot's owner index too: 4 B per contact
    (152 B per disc, 328 B per sphere). The records pass (``"records"``) writes the partner's
    force and torque per slot and reads them back over the reverse rows: offset 4 and per contact
    the slot index 4 and 2 (d + q) s (228 B per disc, 620 B per sphere; the books' records come on
    top, as the books do everywhere here). The full list (``"full"``) holds each pair twice, index and
    springs' copy in both rows, and the owned count per row: 4 + per contact 2 (4 + 2 d s) (204 B per
    disc, 476 B per sphere). The lane pass (``"lanes"``) writes each particle's two records of eight
    floats (2D: the second for the dashpots; 3D: the second for the spins and the dashpots, a third for the
    tangential dashpot, which the bench has not) and reads them back: 4 x 8 s more per particle (268 B per disc,
    432 B per sphere)."""
    s = 8 if precision == "float64" else 4
    q = 1 if dim == 2 else 3
    per_particle = 2 * (2 * dim + q) * s + 3 * s + 2 * (dim + q) * s + 4
    per_contact = 4 + 2 * dim * s
    if force_pass == "gather":
        per_particle += 4
        per_contact += 8 + dim * s
    elif force_pass == "pairs":
        per_contact += 4
    elif force_pass == "records":  # the reverse row's offset, per contact its slot and the records (f, tq) w + r
        per_particle += 4
        per_contact += 4 + 2 * (dim + q) * s
    elif force_pass == "full":  # each pair in both rows: its index and its springs' copy read + written twice
        per_particle += 4
        per_contact *= 2
    elif force_pass == "lanes":  # the records A and B (8 floats each) written, then read back
        per_particle += 4 * 8 * s
    return per_particle + contacts_per_particle * per_contact


def device_bytes(sim) -> int:
    """Bytes of every Warp array the simulation holds (particles, both list buffers, stores; a view
    of another array counts as nothing)."""
    import warp as wp

    seen, total = set(), 0
    views = {name for name, _, _ in sim._acc_fields()}  # (strided views of the packed accumulators, _acc)
    views |= set(sim._state_fields())  # (and of the packed state's records, _xs, _vs: change 89)
    if getattr(sim, "cell_sort", "") == "count":
        views.add("_cell_end")  # (the counting sort's cell ends: a view of its offsets, _cell_off)
    for name, a in vars(sim).items():
        if name in views:
            continue
        arrs = a.values() if isinstance(a, dict) else [a]
        for b in arrs:
            if isinstance(b, wp.array) and b.ptr is not None and b.ptr not in seen:
                seen.add(b.ptr)
                total += b.capacity
    return total


def copy_bandwidth(device: str, nbytes: int = 1 << 28, repeats: int = 5) -> float:
    """Device-to-device copy bandwidth [bytes/s] (bytes read + written), best of ``repeats``."""
    import warp as wp

    n = nbytes // 4
    a = wp.zeros(n, dtype=wp.float32, device=device)
    b = wp.zeros(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    wp.synchronize_device(device)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        wp.copy(b, a)
        wp.synchronize_device(device)
        best = min(best, time.perf_counter() - t0)
    return 2 * n * 4 / best


def step_loop(sim, steps: int, output_every: int) -> None:
    """The benchmark's schedule: ``steps`` steps, diagnostics stored every ``output_every``; the
    neighbour rebuilds are the Simulation's (its ``rebuild_every``, forced on the device where the
    step falls in a block, as a flowing hopper's displacement test trips)."""
    done = 0
    while done < steps:
        block = min(output_every - done % output_every, steps - done)
        store = (done + block) % output_every == 0
        sim.advance(block, store=store)
        if store:
            sim.diagnostics()
        done += block


#: the most warm-up cycles (each ``output_every`` steps on the timed loop's schedule) the bench runs before
#: it times: it stops at the first cycle that captured no new graph
WARMUP_CYCLES = 4


def captures(sim) -> int:
    """Graphs the simulation has captured so far (deferred blocks, rebuilds and rebuild tails, queued outputs; 0 on
    the CPU)."""
    return sim.graph_captures + sim.rebuild_captures + sim.output_captures


def warm_up(sim, output_every: int, cycles: int = WARMUP_CYCLES) -> int:
    """Run the timed loop's schedule (:func:`step_loop`) for whole cycles of ``output_every`` steps
    until a cycle captures no new graph (at most ``cycles``), so that the timed loop measures the
    steady step and not the first capture of each block size and buffer set (each a few ms on
    CUDA: at 1e5 discs they cost about a fifth of a 200-step loop, docs/performance.md, session 26).
    Whole cycles keep the timed loop's phase against the output and the forced rebuilds. Returns
    the steps run."""
    steps = 0
    for _ in range(max(1, cycles)):
        before = captures(sim)
        step_loop(sim, output_every, output_every)
        steps += output_every
        if captures(sim) == before:
            break
    return steps


def run_sync_every(device: str, sync_every: int) -> int:
    """Steps per host flag read: ``sync_every``, or for 0 (auto) what a run does on ``device``
    (``numerics.sync_every = 0``: :data:`warpdem.run.CUDA_SYNC_EVERY` on CUDA, 1 on the CPU)."""
    if sync_every != 0:
        return sync_every
    from warpdem.run import CUDA_SYNC_EVERY

    return CUDA_SYNC_EVERY if str(device).startswith("cuda") else 1


def bench_one(
    dim: int,
    n: int,
    device: str,
    steps: int,
    rebuild_every: int,
    output_every: int,
    precision: str,
    graphs: bool | None = None,
    graph_block: int = 32,
    track_energy: bool = True,
    force_pass: str | None = None,
    cpu_threads: int = 1,
    books: str | None = None,
    sync_every: int = 1,
) -> dict:
    import warp as wp

    sync_every = run_sync_every(device, sync_every)
    t0 = time.perf_counter()
    sim = build(
        dim, n, device, precision, graphs, graph_block, track_energy, force_pass=force_pass, cpu_threads=cpu_threads,
        books=books, sync_every=sync_every, rebuild_every=rebuild_every,
    )
    # warm-up: two of the blocks the timed loop runs (kernels are made on first use, and a deferred
    # block's or a graph's launches only come with a block)
    sim.advance(max(2, 2 * (sim.graph_block if sim.graphs else sim.sync_every)), store=True)
    wp.synchronize_device(device)
    setup_s = time.perf_counter() - t0
    # then the timed loop's schedule until it captures nothing new (kept out of compile_s: not a compile)
    warm = warm_up(sim, output_every)
    wp.synchronize_device(device)
    contacts = sim.diagnostics()["contacts"] / max(sim.n, 1)
    r0, c0, s0, q0 = sim.rebuild_count, captures(sim), sim.speculated_rebuilds, sim.queued_outputs
    t0 = time.perf_counter()
    step_loop(sim, steps, output_every)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    return {
        "dim": dim,
        "n": sim.n,
        "device": str(device),
        "precision": precision,
        "steps": steps,
        "wall_s": wall,
        "particle_steps_per_s": sim.n * steps / wall,
        "bytes_per_particle_step": min_bytes_per_particle_step(dim, precision, contacts, sim.force_pass),
        "force_pass": sim.force_pass,
        # how the partner's half of the energy books was kept: per contact, by float atomics, in the gather pass
        "books": "off" if not track_energy else "contact" if sim.features.contact_books else
        "gather" if sim.force_pass == "gather" else "atomic",
        "cpu_threads": sim.cpu_threads,
        "memory_bytes_per_particle": device_bytes(sim) / max(sim.n, 1),
        "steps_per_s": steps / wall,
        "contacts_per_particle": contacts,
        "rebuilds": sim.rebuild_count - r0,
        # of those, run from the graph queued behind the block before the host read it (WARPDEM_SPECULATE_REBUILD)
        "speculated_rebuilds": sim.speculated_rebuilds - s0,
        # output steps whose last step and output came back by one wait (WARPDEM_QUEUE_OUTPUT; change 91)
        "queue_output": sim.queue_output,
        "queued_outputs": sim.queued_outputs - q0,
        "warmup_steps": warm,  # steps of the timed loop's schedule run before it (warm_up)
        "captures_timed": captures(sim) - c0,  # graphs first captured inside the timed loop (0: steady)
        "graphs": sim.graphs,
        "track_energy": track_energy,
        "graph_block": sim.graph_block,
        "sync_every": sim.sync_every,
        "list_lanes": sim.list_lanes,  # rows per slice of the pair list (1: CSR; WARPDEM_LIST_LANES)
        "packed_acc": sim.packed_acc,  # f, fd, fdt, tq in one record (the CUDA default; WARPDEM_PACKED_ACC)
        # the plain force pass's CUDA register cap (0: the compiler's choice; WARPDEM_WAVE_FIT, change 101)
        "forces_cap": sim.features.forces_cap,
        "setup_and_compile_s": setup_s,
        "compile_s": setup_s,  # setup of the packing + kernel compile (cold or warm cache: run twice to see)
    }


def _options(p: argparse.ArgumentParser) -> None:
    from warpdem.cli import int_at_least

    p.add_argument("--dim", type=int, choices=(2, 3), nargs="+", default=[2])
    p.add_argument("--n", type=int_at_least(1), nargs="+", default=[1000, 10000, 100000], help="particles")
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int_at_least(1), default=200, help="steps timed")
    p.add_argument(
        "--rebuild-every", type=int_at_least(0), default=20,
        help="force a neighbour rebuild at every K-th step, on the device (0: only when needed)",
    )
    p.add_argument("--output-every", type=int_at_least(1), default=100, help="steps between diagnostics")
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument(
        "--graphs", choices=("auto", "on", "off"), default="auto", help="captured step blocks (auto: on for CUDA)"
    )
    p.add_argument("--graph-block", type=int_at_least(1), default=32, help="steps per captured block")
    p.add_argument(
        "--energy", choices=("on", "off"), default="on", help="energy books (dissipation by damping and friction)"
    )
    p.add_argument(
        "--force-pass",
        nargs="+",
        choices=("auto", "scatter", "gather", "pairs", "records", "full", "lanes"),
        default=["auto"],
        help="force pass(es) to time (default auto: the pass a run takes, numerics.force_pass = \"auto\": the lane "
        "pass on the CPU, the scatter pass on CUDA; several: side by side)",
    )
    p.add_argument(
        "--threads",
        type=int_at_least(0),
        nargs="+",
        default=[1],
        help="CPU threads of the force pass (numerics.cpu_threads; 0: one per core); several: side by side",
    )
    p.add_argument(
        "--books",
        nargs="+",
        choices=("contact", "atomic"),
        default=[None],
        help="how the scatter pass books the partner's half of the energy books (default: the Simulation's, "
        "atomic); several: side by side",
    )
    p.add_argument(
        "--sync-every",
        type=int_at_least(0),
        nargs="+",
        default=[0],
        help="steps per host sync without graphs (numerics.sync_every: the rebuild test read back once per "
        "block of K steps; 0, the default: as a run does, 16 on CUDA and 1 on the CPU); several: side by side",
    )
    p.add_argument("--repeat", type=int_at_least(1), default=1,
                   help="time each case K times, interleaved, and keep the fastest")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="time the DEM step on a dense packing", description=__doc__.split("\n\n")[0])
    _options(p)
    p.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _options(p)
    return run(p.parse_args(argv))


def run(a: argparse.Namespace) -> int:
    import warp as wp

    from warpdem.engine.scene import SceneError

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    rows = []
    bw = copy_bandwidth(a.device, nbytes=(1 << 28) if a.device != "cpu" else (1 << 26))
    print(f"copy bandwidth on {a.device}: {bw / 1e9:.1f} GB/s (read + write)")
    print(
        f"{'dim':>3} {'n':>10} {'device':>8} {'steps':>6} {'wall s':>8} {'particle-steps/s':>17} "
        f"{'contacts/p':>10} {'rebuilds':>8} {'graphs':>6} {'B/p-step':>8} {'of bound':>8} {'mem B/p':>8} "
        f"{'pass':>7} {'thr':>3} {'books':>7} {'sync':>4} {'acc':>6}"
    )
    for dim in a.dim:
        for n in a.n:
            graphs = None if a.graphs == "auto" else a.graphs == "on"
            best: dict = {}
            skipped: set = set()
            for _ in range(max(1, a.repeat)):  # interleaved: the passes see the same machine load
                cases = [(fp, nt, bk, se) for fp in a.force_pass for nt in a.threads for bk in a.books
                         for se in a.sync_every]
                for case in cases:
                    if case in skipped:
                        continue
                    fp, nt, bk, se = case
                    try:
                        r = bench_one(dim, n, a.device, a.steps, a.rebuild_every, a.output_every, a.precision, graphs,
                                      a.graph_block, a.energy == "on", force_pass=fp, cpu_threads=nt, books=bk,
                                      sync_every=se)
                    except SceneError as e:  # a combination the engine refuses: say so, time the others
                        skipped.add(case)
                        print(f"skipped: dim {dim}, n {n}, force pass {fp or 'default'}, threads {nt}, books "
                              f"{bk or 'default'}, sync_every {se}: {e}", flush=True)
                        continue
                    if case not in best or r["wall_s"] < best[case]["wall_s"]:
                        best[case] = r
            for row in best.values():
                _report(row, bw, rows)
    if a.json:
        meta = {"python": sys.version.split()[0], "platform": platform.platform(), "warp": wp.__version__}
        with open(a.json, "w") as fh:
            json.dump({"meta": meta, "results": rows}, fh, indent=1)
    return 0


def _report(row: dict, bw: float, rows: list) -> None:
    """Complete a timed row with the bandwidth bound, keep it and print it."""
    row["copy_bandwidth_B_s"] = bw
    row["bound_particle_steps_per_s"] = bw / row["bytes_per_particle_step"]
    row["bound_fraction"] = row["particle_steps_per_s"] / row["bound_particle_steps_per_s"]
    rows.append(row)
    print(
        f"{row['dim']:>3} {row['n']:>10} {row['device']:>8} {row['steps']:>6} {row['wall_s']:>8.3f} "
        f"{row['particle_steps_per_s']:>17.4g} {row['contacts_per_particle']:>10.2f} {row['rebuilds']:>8} "
        f"{row['graph_block'] if row['graphs'] else 'off':>6} {row['bytes_per_particle_step']:>8.0f} "
        f"{row['bound_fraction']:>8.1%} {row['memory_bytes_per_particle']:>8.0f} "
        f"{row['force_pass']:>7} {row['cpu_threads']:>3} {row['books']:>7} {row['sync_every']:>4} "
        f"{'packed' if row['packed_acc'] else 'apart':>6}",
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())
