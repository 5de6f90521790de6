"""Session 38, changes 86-87: compile every kernel of many feature sets for an H100/H200 (sm_90 PTX through Warp's
NVRTC, no GPU needed), to check that the whole-element load/store overloads (kernels.VEC_LDST) compile wherever Warp's
own accesses did, and the contact books on packed records (change 87). Run: python3 docs/cpu_s38/aot_variants.py
(a few minutes on the 2-core VM); prints one line a variant and the number of kernels that failed to compile."""
import itertools
import os
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
import warp as wp  # noqa: E402

wp.config.quiet = True
wp.init()
from warpdem.engine.kernels import build_kernels  # noqa: E402
from warpdem.engine.scene import Features, acc_layout  # noqa: E402

BASE = dict(friction=True, tangential_damping=False, damping=True, clip_normal=False, rects=False, holed=False,
            gauge=False)
variants = []
for dim, prec, packed, energy in itertools.product((2, 3), ("float32", "float64"), (False, True), (True, False)):
    if packed and prec == "float64":  # (the packed records are float32's)
        continue
    variants.append(dict(BASE, dim=dim, precision=prec, track_energy=energy, segments=dim == 2, planes=dim == 3,
                         periodic=(True, False) if dim == 2 else (True, True, False), first_partner=True,
                         packed=acc_layout(dim, energy, True)[1] if packed else 0, books_in_integrate=energy))
EXTRA = [dict(hertz=True), dict(rolling=True, epsd=True, packed=0), dict(moving_walls=True),
         dict(rotating_walls=True, cylinders=True), dict(gauge=True), dict(local_damping=True), dict(dashpot3=True),
         dict(contact_books=True, books_in_integrate=False, packed=0), dict(tangential_damping=True, clip_normal=True),
         dict(contact_books=True, books_in_integrate=False, packed=-1),  # (change 87: on packed records [f, tq])
         dict(full_list=True, list_lanes=32, books_in_integrate=False, packed=0)]
firsts = [next(v for v in variants if v["dim"] == d and v["packed"] and v["track_energy"]) for d in (2, 3)]
variants += [dict(v, **e) for v in firsts for e in EXTRA]
for v in variants:
    if v["packed"] == -1:
        v["packed"] = acc_layout(v["dim"], False, True)[1]
variants.append(dict(firsts[1], rects=True, holed=True))  # (rectangles and holed planes: 3D walls)
fails = 0
for v in variants:
    k = build_kernels(Features(**v))
    made = 0
    for name in list(k._factories):
        try:
            kern = getattr(k, name)
        except Exception:  # (a kernel this feature set does not make)
            continue
        made += 1
        with tempfile.TemporaryDirectory() as d:
            try:
                wp.compile_aot_module(kern.module, device=None, arch=90, module_dir=d, use_ptx=True)
            except Exception as ex:
                fails += 1
                print("COMPILE FAIL", name, v, str(ex)[:300])
    print("ok" if not fails else "..", {kk: vv for kk, vv in v.items() if BASE.get(kk) != vv}, made, "kernels")
print(len(variants), "variants,", fails, "kernels failed to compile")
