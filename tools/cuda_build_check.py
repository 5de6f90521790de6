"""Build the CUDA kernels of the engine's CUDA feature sets ahead of time, on a machine without a GPU.

Warp's wheel carries NVRTC, which compiles CUDA code for a given architecture without a driver
(``wp.compile_aot_module``). This tool takes the bench scene's feature sets as they are on CUDA (2D and 3D,
float32: the packed accumulators, the warp hand-over, 3D's sliced list; ``--disp-bound`` adds change 97's
displacement bound), builds them on the CPU and compiles the named kernels' CUDA code for ``--arch`` (sm_90:
the H100 and H200). It catches what only a GPU session found before: a native CUDA snippet that does not
compile (session 43: change 97's ``__builtin_huge_valf``, which NVRTC lacks). It does not run anything.

    python tools/cuda_build_check.py [--dim 2 3] [--arch 90] [--disp-bound] [--kernels integrate forces ...]
        [--json FILE]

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
KERNELS = ("integrate", "forces", "forces_store", "pair_search", "wall_search", "reorder", "cell_keys_count",
           "cell_scatter", "cell_order", "particle_energy", "reduce_rows", "first_nonfinite", "keep_good",
           "guard_lists", "cut_books", "kick")


def cuda_features(dim: int, disp_bound: bool):
    """The bench scene's Features as a CUDA Simulation makes them (built on the CPU: the packed accumulators and
    the warp hand-over asked for, 3D's 32-lane sliced list set)."""
    from warpdem.bench import build
    from warpdem.engine.scene import acc_layout

    sim = build(dim, 500, "cpu", "float32")
    f = sim.features
    return dataclasses.replace(
        f, packed=acc_layout(dim, f.track_energy and not f.contact_books, f.friction)[1], warp_merge=True,
        list_lanes=32 if dim == 3 else 1, disp_bound=disp_bound,
    )


def check(dims, arch: int, disp_bound: bool, kernels) -> list[dict]:
    import warp as wp

    from warpdem.engine.kernels import build_kernels

    wp.config.quiet = True
    wp.init()
    rows = []
    with tempfile.TemporaryDirectory() as out:
        for dim in dims:
            feat = cuda_features(dim, disp_bound)
            k = build_kernels(feat)
            for name in kernels:
                t0 = time.perf_counter()
                try:
                    wp.compile_aot_module(getattr(k, name).module, arch=arch, module_dir=os.path.join(out, name))
                    ok, err = True, ""
                except Exception as e:  # (NVRTC's message is printed by Warp above the table)
                    ok, err = False, f"{type(e).__name__}: {e}"
                rows.append({"kernel": name, "dim": dim, "disp_bound": disp_bound, "arch": arch, "ok": ok,
                             "error": err, "seconds": time.perf_counter() - t0})
                print(f"{name:>18} {dim}D sm_{arch} {'ok' if ok else 'FAILED':>7} {rows[-1]['seconds']:7.1f} s "
                      f"{err[:80]}", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", choices=(2, 3), default=[2, 3])
    p.add_argument("--arch", type=int, default=90, help="CUDA architecture (90: H100, H200)")
    p.add_argument("--disp-bound", action="store_true", help="with change 97's displacement bound")
    p.add_argument("--kernels", nargs="+", default=list(KERNELS))
    p.add_argument("--json", help="write the rows as JSON to FILE")
    a = p.parse_args(argv)
    rows = check(a.dim, a.arch, a.disp_bound, a.kernels)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    failed = [r for r in rows if not r["ok"]]
    print(f"{len(rows) - len(failed)} of {len(rows)} kernels compiled for sm_{a.arch}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
