"""Session 39, changes 88-89: compile the force kernels of the warp hand-over (Features.warp_merge) for sm_90 and sm_80
(PTX through Warp's NVRTC, no GPU needed): 2D and 3D, books on and off (records of 8 / 4 floats in 2D, 12 / 8 in
3D), with and without the hand-over (and in 2D with the packed state of change 89), and count the PTX's shared
stores, warp barriers and global vector reductions and loads.
Run: python3 docs/cpu_s39/aot_warp_merge.py [--ptxas PATH] (with ptxas: registers and shared memory per kernel)."""
import argparse
import glob
import itertools
import os
import re
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
import warp as wp  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--ptxas", default="")
a = ap.parse_args()
wp.config.quiet = True
wp.init()
from warpdem.engine.kernels import build_kernels  # noqa: E402
from warpdem.engine.scene import Features, acc_layout  # noqa: E402

BASE = dict(friction=True, tangential_damping=False, damping=True, clip_normal=False, rects=False, holed=False,
            gauge=False, first_partner=True)
fails = 0
cases = [(dim, energy, wm, arch, False) for dim, energy, wm, arch in
         itertools.product((2, 3), (True, False), (False, True), (90, 80))]
cases += [(2, energy, True, 90, True) for energy in (True, False)]  # (change 89: the packed state, 2D)
for dim, energy, wm, arch, ps in cases:
    v = dict(BASE, dim=dim, precision="float32", track_energy=energy, segments=dim == 2, planes=dim == 3,
             periodic=(True, False) if dim == 2 else (True, True, False), packed=acc_layout(dim, energy, True)[1],
             books_in_integrate=energy, warp_merge=wm, list_lanes=1 if dim == 2 else 32, packed_state=ps)
    k = build_kernels(Features(**v))
    kern = k.forces
    with tempfile.TemporaryDirectory() as d:
        try:
            wp.compile_aot_module(kern.module, device=None, arch=arch, module_dir=d, use_ptx=True)
        except Exception as ex:
            fails += 1
            print("COMPILE FAIL", v, str(ex)[:400])
            continue
        ptx = open(glob.glob(os.path.join(d, "*.ptx"))[0]).read()
        counts = {key: len(re.findall(pat, ptx)) for key, pat in (
            ("st.shared", r"st\.shared"), ("ld.shared", r"ld\.shared"), ("bar.warp.sync", r"bar\.warp\.sync"),
            ("red.v4", r"red\.global\.add\.v4\.f32"), ("ld.v4", r"ld\.global(?:\.nc)?\.v4\.f32"),
            ("atom.f32", r"(?:red|atom)\.global\.add\.f32"))}
        regs = ""
        if a.ptxas:
            ptxf = os.path.join(d, "k.ptx")
            with open(ptxf, "w") as fh:
                fh.write(ptx.rstrip("\0"))  # (NVRTC's PTX ends in a NUL byte: ptxas 13 reads it as a line)
            out = subprocess.run([a.ptxas, f"-arch=sm_{arch}", "-v", ptxf, "-o", os.path.join(d, "x.cubin")],
                                 capture_output=True, text=True).stderr
            regs = " ".join(re.findall(r"Used \d+ registers|\d+ bytes smem|\d+ bytes spill stores", out)) or out[-300:]
        print(f"sm_{arch} dim {dim} books {'on ' if energy else 'off'} hand-over {'on ' if wm else 'off'} "
              f"record {v['packed']:2d}{' packed state' if ps else ''}: {counts} {regs}")
print(fails, "kernels failed to compile")
