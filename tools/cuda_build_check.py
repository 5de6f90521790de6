"""Build the CUDA kernels of the engine's CUDA feature sets ahead of time, on a machine without a GPU.

Warp's wheel carries NVRTC, which compiles CUDA code for a given architecture without a driver
(``wp.compile_aot_module``). This tool takes the bench scene's feature sets as they are on CUDA (2D and 3D,
float32: the packed accumulators, the warp hand-over, 3D's sliced list; ``--disp-bound`` adds change 97's
displacement bound), builds them on the CPU and compiles the named kernels' CUDA code for ``--arch`` (sm_90:
the H100 and H200). It catches what only a GPU session found before: a native CUDA snippet that does not
compile (session 43: change 97's ``__builtin_huge_valf``, which NVRTC lacks). It does not run anything.

    python tools/cuda_build_check.py [--dim 2 3] [--arch 90] [--disp-bound] [--deterministic] [--kernels ...]
        [--lanes] [--config configs/hopper2d_seed.toml ...] [--json FILE]

``--deterministic``: the kernels as Warp's deterministic mode builds them (``Simulation(deterministic=True)``: no
packed accumulators; a kernel that uses an atomic's return runs in two phases there; the counting sort's kernels are
left out, as that mode sorts by radix).

``--lanes``: the lane pass's kernels too (``forces_lanes``, ``pack_lanes`` and ``integrate``), in the feature set a CUDA
Simulation with ``force_pass="lanes"`` makes: the sliced list of 8 lanes with its rows sorted by count, no packed
accumulators, none of the CPU's lane records or wall rows. The CUDA branch of its lane ops (loops over the lanes,
not clang's vector types) and its partner sums by atomics (session 55) are compiled for ``--arch``.

``--config``: the feature sets of those hopper (or drum) configs too (their walls, gauge, contact law, precision), made
as on CUDA the same way.

Prints a table (kernel, feature set, result, seconds) and exits 1 if any kernel failed to compile.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

#: the kernels of the default CUDA step, rebuild and output (every one with a native CUDA snippet among them)
KERNELS = ("integrate", "forces", "forces_store", "pair_search", "pair_count", "wall_search", "wall_count",
           "reorder",
           "cell_keys_count", "cell_scatter", "cell_order", "particle_energy", "reduce_rows", "first_nonfinite",
           "keep_good", "guard_lists", "cut_books", "kick")


#: the lane pass's kernels (``--lanes``)
LANE_KERNELS = ("forces_lanes", "pack_lanes", "integrate")

#: the counting sort's kernels, which the deterministic mode does not run (it sorts the cells by radix)
_COUNT_SORT = ("cell_keys_count", "cell_scatter", "cell_order")


def as_on_cuda(f, disp_bound: bool):
    """CPU-built Features ``f`` as a CUDA Simulation of the same scene makes them: the packed accumulators and the
    warp hand-over where the scatter pass takes them (float32, no rolling resistance, no contact books), 3D's
    32-lane sliced list, the displacement bound as asked, and none of the CPU lane pass's features."""
    from warpdem.engine.scene import acc_layout

    packs = f.precision == "float32" and not f.rolling and not f.contact_books and not f.full_list
    return dataclasses.replace(
        f, packed=acc_layout(f.dim, f.track_energy and not f.contact_books, f.friction)[1] if packs else 0,
        warp_merge=packs, list_lanes=32 if f.dim == 3 and not f.full_list else 1, disp_bound=disp_bound,
        list_sort=0, lane_pack=False, wall_rows=False,  # (the CPU lane pass's: off on CUDA, changes 103, 108-109)
    )


def cuda_features(dim: int, disp_bound: bool):
    """The bench scene's Features as a CUDA Simulation makes them (see :func:`as_on_cuda`)."""
    from warpdem.bench import build

    return as_on_cuda(build(dim, 500, "cpu", "float32").features, disp_bound)


def lane_features(dim: int, disp_bound: bool):
    """The bench scene's Features as a CUDA Simulation with ``force_pass="lanes"`` makes them: the CPU-built set
    (8 lanes, rows sorted by count) less the CPU's lane records and wall rows (changes 108-109), unpacked."""
    from warpdem.bench import build

    f = build(dim, 500, "cpu", "float32", force_pass="lanes").features
    return dataclasses.replace(f, packed=0, warp_merge=False, lane_pack=False, wall_rows=False, disp_bound=disp_bound)


def config_features(path: str, disp_bound: bool):
    """A hopper (or drum) config's Features as a CUDA Simulation makes them (the scene built on the CPU)."""
    import tomllib

    with open(path, "rb") as fh:
        is_drum = "drum" in tomllib.load(fh)
    if is_drum:  # (a drum config: warpdem.drum builds its Simulation)
        from warpdem.drum import build_drum, load_drum
        from warpdem.engine import Simulation

        cfg = load_drum(path)
        scene, x = build_drum(cfg)
        sim = Simulation(scene, x, device="cpu", precision=cfg.precision, dt_fraction=cfg.dt_fraction)
    else:
        from warpdem.config import load_config
        from warpdem.run import build_simulation

        sim, _ = build_simulation(load_config(path), device="cpu")
    return as_on_cuda(sim.features, disp_bound)


def check(dims, arch: int, disp_bound: bool, kernels, configs=(), deterministic: bool = False,
          lanes: bool = False) -> list[dict]:
    import warp as wp

    from warpdem.engine.checkpoint import deterministic_kernels, deterministic_max_records
    from warpdem.engine.kernels import build_kernels

    wp.config.quiet = True
    wp.init()
    rows = []
    sets = [(f"bench {d}D", lambda d=d: cuda_features(d, disp_bound), kernels) for d in dims]
    sets += [(os.path.basename(c), lambda c=c: config_features(c, disp_bound), kernels) for c in configs]
    if lanes:
        sets += [(f"bench {d}D lanes", lambda d=d: lane_features(d, disp_bound), LANE_KERNELS) for d in dims]
    with tempfile.TemporaryDirectory() as out:
        for label, make, names in sets:
            feat = make()
            dim = feat.dim
            if deterministic:  # (as Simulation(deterministic=True) on CUDA: no packed accumulators)
                feat = dataclasses.replace(feat, packed=0, warp_merge=False)
                k = deterministic_kernels(feat, wp.DeterministicMode.RUN_TO_RUN, deterministic_max_records(dim))
                label += " det"
            else:
                k = build_kernels(feat)
            for name in names:
                if deterministic and name in _COUNT_SORT:
                    continue  # (that mode sorts by radix: Simulation._pick_cell_sort)
                t0 = time.perf_counter()
                try:
                    wp.compile_aot_module(getattr(k, name).module, arch=arch, module_dir=os.path.join(out, name))
                    ok, err = True, ""
                except Exception as e:  # (NVRTC's message is printed by Warp above the table)
                    ok, err = False, f"{type(e).__name__}: {e}"
                rows.append({"kernel": name, "set": label, "dim": dim, "disp_bound": disp_bound, "arch": arch,
                             "ok": ok, "error": err, "seconds": time.perf_counter() - t0})
                print(f"{name:>18} {label:>24} sm_{arch} {'ok' if ok else 'FAILED':>7} {rows[-1]['seconds']:7.1f} s "
                      f"{err[:80]}", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", choices=(2, 3), default=[2, 3])
    p.add_argument("--arch", type=int, default=90, help="CUDA architecture (90: H100, H200)")
    p.add_argument("--disp-bound", action="store_true", help="with change 97's displacement bound")
    p.add_argument("--deterministic", action="store_true", help="as Warp's deterministic mode builds them")
    p.add_argument("--kernels", nargs="+", default=list(KERNELS))
    p.add_argument("--lanes", action="store_true", help="the lane pass's kernels too, as on CUDA")
    p.add_argument("--config", nargs="+", default=[], help="hopper or drum configs whose feature sets to check too")
    p.add_argument("--json", help="write the rows as JSON to FILE")
    a = p.parse_args(argv)
    rows = check(a.dim, a.arch, a.disp_bound, a.kernels, a.config, a.deterministic, a.lanes)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    failed = [r for r in rows if not r["ok"]]
    print(f"{len(rows) - len(failed)} of {len(rows)} kernels compiled for sm_{a.arch}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
