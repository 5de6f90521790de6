"""Registers, spills and occupancy of the step's CUDA kernels, compiled ahead of time on any machine.

Warp writes each kernel module's PTX for a chosen architecture (``wp.compile_aot_module``, no GPU
needed: NVRTC ships with Warp); ``ptxas -v`` then reports the registers per thread and the
spill bytes, and the occupancy follows from the register file (65,536 registers and at most
2,048 threads per SM on sm_80/sm_90, blocks of Warp's 256 threads). The kernels are those of
``warpdem bench``'s scene (2D discs / 3D spheres on a floor, linear law with damping, friction,
energy books on or off). ``WARPDEM_FORCES_MAXREG=N`` caps the force kernels' registers (see
warpdem.engine.kernels.FORCES_MAXREG). The scene is built on the CPU but with CUDA's feature set: the packed
accumulator records (``WARPDEM_PACKED_ACC=1``, CUDA's default; set it to 0 for the CPU's separate arrays). Until
session 38 the tool compiled the CPU's variant, whose 2D scatter pass has 10 registers fewer than CUDA's
(112 against 122 with the books, ptxas 12.9).

ptxas is not part of Warp: ``python3 -m pip download --no-deps nvidia-cuda-nvcc-cu12 -d /tmp/nvcc``
and unzip the wheel (``nvidia/cuda_nvcc/bin/ptxas``). A ptxas older than Warp's NVRTC refuses the
PTX version line; ``--ptx-version 8.8`` rewrites it (the kernels use nothing newer).

    python3 tools/kernel_resources.py --ptxas /tmp/nvcc/x/nvidia/cuda_nvcc/bin/ptxas --ptx-version 8.8 --json res.json

``--nvdisasm PATH`` also counts each kernel's global loads and stores by width (32, 64, 128 bits) in its SASS:
a vec2f or vec4f access that shows as 32-bit ones is split by component (change 86). pip's ``nvidia-cuda-nvdisasm``
has it (``nvidia/cu13/bin/nvdisasm``); it must match ptxas's major version (``nvidia-cuda-nvcc`` 13 for ptxas 13).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

KERNELS = ("forces", "forces_store", "integrate", "pair_search", "pair_count", "wall_search", "wall_count",
           "pair_forces", "reorder", "cell_keys_count", "cell_scatter")
REGS_PER_SM, THREADS_PER_SM, BLOCK, FORCES_BLOCK = 65536, 2048, 256, 128


def occupancy(regs: int, block: int = BLOCK) -> float:
    """Resident threads per SM over the maximum for blocks of ``block`` threads, as the register file limits it: a
    warp's registers are allocated in units of 256 (sm_80/sm_90), and only whole blocks are resident. The force
    passes run in blocks of 128 on CUDA (Simulation's WARPDEM_FORCES_BLOCK_DIM), the other kernels in Warp's 256."""
    per_warp = -(-max(regs, 1) * 32 // 256) * 256
    warps = REGS_PER_SM // per_warp
    blocks = min(warps // (block // 32), THREADS_PER_SM // block)
    return blocks * block / THREADS_PER_SM


def resources(kernel, ptxas: str, arch: int, ptx_version: str | None, work: str, nvdisasm: str | None = None) -> dict:
    import warp as wp

    paths = wp.compile_aot_module(kernel.module, device=None, arch=arch, module_dir=work, use_ptx=True)
    src = open(paths[0]).read().rstrip("\0")  # (NVRTC's PTX ends in a NUL byte: ptxas 13 reads it as a line)
    if ptx_version:
        src = re.sub(r"^\.version [0-9.]+", f".version {ptx_version}", src, count=1, flags=re.M)
    ptx = os.path.join(work, "k.ptx")
    with open(ptx, "w") as fh:
        fh.write(src)
    r = subprocess.run([ptxas, f"-arch=sm_{arch}", "-v", ptx, "-o", os.path.join(work, "k.cubin")],
                       capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"kernel_resources: ptxas failed:\n{r.stderr[-1500:]}")
    regs = int(re.search(r"Used (\d+) registers", r.stderr).group(1))
    spill_st = int(re.search(r"(\d+) bytes spill stores", r.stderr).group(1))
    spill_ld = int(re.search(r"(\d+) bytes spill loads", r.stderr).group(1))
    out = {"registers": regs, "spill_stores_B": spill_st, "spill_loads_B": spill_ld}
    if nvdisasm:
        out["global_access_widths"] = access_widths(nvdisasm, os.path.join(work, "k.cubin"))
    return out


def access_widths(nvdisasm: str, cubin: str) -> dict[str, int]:
    """The global loads and stores of a cubin's SASS by width: {"LDG.32": n, "LDG.64": n, "LDG.128": n, "STG...",
    "RED": n} (static instruction counts, not executed ones). A vec2f or vec4f access that shows as 32-bit ones is
    split by component (docs/performance.md, change 86). nvdisasm must match ptxas's major version."""
    r = subprocess.run([nvdisasm, cubin], capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"kernel_resources: nvdisasm failed:\n{r.stderr[-800:]}")
    counts: dict[str, int] = {}
    for op, width in re.findall(r"\b(LDG|STG)\.E(?:\.(64|128|U8|S8|U16|S16))?", r.stdout):
        key = f"{op}.{width or 32}"
        counts[key] = counts.get(key, 0) + 1
    counts["RED"] = len(re.findall(r"\bREDG?\.", r.stdout))
    return dict(sorted(counts.items()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ptxas", default="ptxas", help="path of ptxas (default: on PATH)")
    p.add_argument("--arch", type=int, default=90, help="SM architecture (90: H100/H200)")
    p.add_argument("--ptx-version", default=None, help="rewrite the PTX .version line (an older ptxas)")
    p.add_argument("--dim", type=int, nargs="+", default=[2, 3])
    p.add_argument("--force-pass", default="scatter", choices=("scatter", "records", "full"),
                   help="the force pass whose kernels are compiled (forces_<pass>, forces_store_<pass>)")
    p.add_argument("--list-lanes", type=int, default=1, help="rows per slice of the pair list (1: CSR)")
    p.add_argument("--nvdisasm", metavar="PATH", help="also count the global loads and stores by width (nvdisasm of "
                   "ptxas's major version; pip's nvidia-cuda-nvdisasm)")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--keep", metavar="DIR", help="keep each kernel's PTX and cubin in DIR/<dim>d_<books>_<kernel>/")
    a = p.parse_args(argv)
    os.environ.setdefault("WARPDEM_PACKED_ACC", "1")  # CUDA's feature set (module docstring)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warpdem.bench import build

    rows = []
    print(f"{'dim':>3} {'books':>5} {'kernel':<14} {'regs':>5} {'spill st B':>10} {'spill ld B':>10} {'block':>5} "
          f"{'occupancy':>9}")
    for dim in a.dim:
        for energy in (True, False):
            sim = build(dim, 500, "cpu", "float32", track_energy=energy, force_pass=a.force_pass,
                        list_lanes=a.list_lanes)
            k = sim.k
            suffix = "" if a.force_pass == "scatter" else "_" + a.force_pass
            for name in KERNELS:
                if name.startswith("forces"):
                    name += suffix
                if a.keep:
                    work = os.path.join(a.keep, f"{dim}d_{'on' if energy else 'off'}_{name}")
                    os.makedirs(work, exist_ok=True)
                    r = resources(getattr(k, name), a.ptxas, a.arch, a.ptx_version, work, a.nvdisasm)
                else:
                    with tempfile.TemporaryDirectory() as work:
                        r = resources(getattr(k, name), a.ptxas, a.arch, a.ptx_version, work, a.nvdisasm)
                block = FORCES_BLOCK if name.startswith("forces") else BLOCK
                r.update(block=block, occupancy=occupancy(r["registers"], block))
                r.update(dim=dim, books=energy, kernel=name, arch=a.arch, force_pass=a.force_pass,
                         list_lanes=a.list_lanes, packed=sim.packed_acc, maxreg_cap=int(
                    os.environ.get("WARPDEM_FORCES_MAXREG", "0") or 0))
                rows.append(r)
                print(f"{dim:>3} {'on' if energy else 'off':>5} {name:<14} {r['registers']:>5} "
                      f"{r['spill_stores_B']:>10} {r['spill_loads_B']:>10} {block:>5} {r['occupancy']:>9.1%}"
                      + (f"  {r['global_access_widths']}" if a.nvdisasm else ""))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
