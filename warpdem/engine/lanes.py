"""Eight contacts at once on the CPU: lane vectors for the 2D linear contact law (issue 8, change 102).

Warp's CPU kernels are scalar loops: one thread's code runs per row, and clang does not vectorise the
law across rows (the task loop calls the kernel once a row) nor reliably within one row (its SLP
vectoriser gives up on a whole contact law: ``tools/lanes_probe.py``). Here a thread takes a slice of
:data:`LANES` rows of the sliced ELL pair list (``list_lanes`` = 8: slot k of the slice's rows sits at
the slice's start + 8 k + the row's lane) and evaluates their k-th contacts together, one lane a row,
in vectors of eight float32 (:data:`lane_t`). The operations on them are native functions over clang's
vector types, so each is one AVX instruction on the 256-bit registers of this CPU, whatever the
optimiser decides about the rest; on CUDA (and any other compiler) each is a loop over the lanes, so
the same source builds and runs there too (the scalar passes stay the CUDA default).

The law is the scatter pass's, operation for operation, written over lanes: each lane computes what
the scalar pass computes for that contact (the same sums in the same order), and a select, never a
product with a mask, takes a lane's result or zero, so a lane that is masked out (a padding slot, a
separated pair, a particle that left with its radius at -1e30) may hold any value, infinities and NaN
included, without touching the others. Scalar code is left only where lanes cannot share: the
partner's force and torque scattered to it (two lanes may share a partner) and the springs' stores.

The particle state a lane needs is read through records of eight float32 a particle
(:func:`gather8`: eight records loaded and transposed in registers by shuffles, one vector a field),
not field by field: a lane's scalar loads and inserts cost more than the law (``tools/lanes_probe.py``, the
bench's packing at 12,000 discs on this 2-core VM: a minimal law 9.8 ns a pair with records, 15.0 field by field,
21.7 in the scalar kernel; warpdem's own passes 10.6 (lanes) against 21.3 (scatter), books off).
"""


import os

import warp as wp

from warpdem.engine.kernels import vec8f

#: the lane ops' branch: CUDA (and any compiler but clang) takes the loops over the lanes, the CPU's clang the
#: vector types. ``WARPDEM_LANES_LOOP=1`` (read once, at import) makes the CPU take the loops too, so that CUDA's
#: code is checked on the CPU against numpy and the scatter pass (tests/verification/test_lanes_loop.py): a
#: switch for tests, not for runs (the loops are slower)
_LOOP = "1" if os.environ.get("WARPDEM_LANES_LOOP", "0") == "1" else "defined(__CUDA_ARCH__) || !defined(__clang__)"

#: contacts evaluated together: one 256-bit vector of float32 (AVX; the CPUs this runs on have AVX2)
LANES = 8

#: eight float32, one a lane
lane_t = vec8f  # (kernels' type: integrate writes the records too, Features.lane_pack)
#: eight int32 (row and partner indices)
lane_i = wp.types.vector(length=LANES, dtype=wp.int32)
#: eight records of eight fields, transposed: row q holds field q of the eight records
lane_rec = wp.types.matrix(shape=(LANES, LANES), dtype=wp.float32)

#: fields of a particle's lane records (:func:`pack_records`): record A, and record B with damping
REC_A = ("x", "y", "vx", "vy", "w", "r", "inv_m", "-")
REC_B = ("vdx", "vdy", "wd", "-", "-", "-", "-", "-")

# (each op: clang vector types on the CPU, a loop elsewhere. The element-wise definitions are those of Warp's
# scalar builtins: +, -, *, / and sqrt as IEEE float32; min and max as Warp's, which return the first operand
# on ties and the other where one is NaN)
_V = "typedef float wd_f8 __attribute__((vector_size(32)));\n"


def _native(cpu: str, loop: str) -> str:
    return f"""
#if {_LOOP}
wp::vec_t<8, float> o;
for (int l = 0; l < 8; ++l) {{ {loop} }}
return o;
#else
{_V}{cpu}
wp::vec_t<8, float> o; __builtin_memcpy(o.c, &r, 32); return o;
#endif
"""


def _in(*names: str) -> str:
    return "".join(f"wd_f8 {n}_; __builtin_memcpy(&{n}_, {n}.c, 32); " for n in names)


@wp.func_native(_native(_in("a", "b") + "wd_f8 r = a_ + b_;", "o.c[l] = a.c[l] + b.c[l];"))
def ladd(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a", "b") + "wd_f8 r = a_ - b_;", "o.c[l] = a.c[l] - b.c[l];"))
def lsub(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a", "b") + "wd_f8 r = a_ * b_;", "o.c[l] = a.c[l] * b.c[l];"))
def lmul(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a", "b") + "wd_f8 r = a_ / b_;", "o.c[l] = a.c[l] / b.c[l];"))
def ldiv(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a") + "wd_f8 r = -a_;", "o.c[l] = -a.c[l];"))
def lneg(a: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a") + "wd_f8 r = __builtin_elementwise_sqrt(a_);", "o.c[l] = sqrtf(a.c[l]);"))
def lsqrt(a: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a") + "wd_f8 r = __builtin_elementwise_abs(a_);", "o.c[l] = fabsf(a.c[l]);"))
def labs(a: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a", "b") + "wd_f8 r = (a_ <= b_) ? a_ : ((b_ == b_) ? b_ : a_);",
                        "o.c[l] = (a.c[l] <= b.c[l]) ? a.c[l] : ((b.c[l] == b.c[l]) ? b.c[l] : a.c[l]);"))
def lmin(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("a", "b") + "wd_f8 r = (a_ >= b_) ? a_ : ((b_ == b_) ? b_ : a_);",
                        "o.c[l] = (a.c[l] >= b.c[l]) ? a.c[l] : ((b.c[l] == b.c[l]) ? b.c[l] : a.c[l]);"))
def lmax(a: lane_t, b: lane_t) -> lane_t: ...


# masks: 1.0 where the relation holds, 0.0 where not (combined by lmul (and), lmax (or))
_ONE_ZERO = "const wd_f8 one_ = (wd_f8){} + 1.0f; const wd_f8 zero_ = (wd_f8){}; "


@wp.func_native(_native(_ONE_ZERO + _in("a", "b") + "wd_f8 r = (a_ < b_) ? one_ : zero_;",
                        "o.c[l] = a.c[l] < b.c[l] ? 1.0f : 0.0f;"))
def llt(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_ONE_ZERO + _in("a", "b") + "wd_f8 r = (a_ <= b_) ? one_ : zero_;",
                        "o.c[l] = a.c[l] <= b.c[l] ? 1.0f : 0.0f;"))
def lle(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_ONE_ZERO + _in("a", "b") + "wd_f8 r = (a_ != b_) ? one_ : zero_;",
                        "o.c[l] = a.c[l] != b.c[l] ? 1.0f : 0.0f;"))
def lne(a: lane_t, b: lane_t) -> lane_t: ...


@wp.func_native(_native(_in("m", "a", "b") + "wd_f8 r = (m_ != 0.0f) ? a_ : b_;",
                        "o.c[l] = m.c[l] != 0.0f ? a.c[l] : b.c[l];"))
def lsel(m: lane_t, a: lane_t, b: lane_t) -> lane_t:
    """a where the mask m is set (non-zero), else b: a select, so b's lanes are untouched by a's values."""
    ...


@wp.func_native("""
int any = 0;
for (int l = 0; l < 8; ++l) any |= (m.c[l] != 0.0f);
return any;
""")
def lany(m: lane_t) -> int:
    """1 where any lane of the mask m is set (non-zero), else 0."""
    ...


#: eight float64 (the energy books' per-lane sums)
lane_d = wp.types.vector(length=LANES, dtype=wp.float64)


@wp.func_native(f"""
#if {_LOOP}
wp::vec_t<8, double> o;
for (int l = 0; l < 8; ++l) o.c[l] = acc.c[l] + (double)x.c[l];
return o;
#else
typedef float wd_f8 __attribute__((vector_size(32)));
typedef double wd_d8 __attribute__((vector_size(64)));
wd_f8 x_; __builtin_memcpy(&x_, x.c, 32);
wd_d8 a_; __builtin_memcpy(&a_, acc.c, 64);
wd_d8 r = a_ + __builtin_convertvector(x_, wd_d8);
wp::vec_t<8, double> o; __builtin_memcpy(o.c, &r, 64); return o;
#endif
""")
def lacc64(acc: lane_d, x: lane_t) -> lane_d:
    """acc + x lane by lane in float64 (each x converted exactly): a book's running sum per lane."""
    ...


def _shuffle(out: str, a: str, b: str, idx: tuple[int, ...]) -> str:
    return f"wd_f8 {out} = __builtin_shufflevector({a}, {b}, {', '.join(map(str, idx))});\n"


def _transpose8() -> str:
    """An 8 x 8 transpose of float32 in three rounds of shuffles (unpack, 64-bit shuffle, 128-bit permute)."""
    lo, hi = (0, 8, 1, 9, 4, 12, 5, 13), (2, 10, 3, 11, 6, 14, 7, 15)
    s_lo, s_hi = (0, 1, 8, 9, 4, 5, 12, 13), (2, 3, 10, 11, 6, 7, 14, 15)
    p_lo, p_hi = (0, 1, 2, 3, 8, 9, 10, 11), (4, 5, 6, 7, 12, 13, 14, 15)
    s = ""
    for k in range(4):
        s += _shuffle(f"t{2 * k}", f"r{2 * k}", f"r{2 * k + 1}", lo)
        s += _shuffle(f"t{2 * k + 1}", f"r{2 * k}", f"r{2 * k + 1}", hi)
    for k in (0, 4):
        s += _shuffle(f"u{k}", f"t{k}", f"t{k + 2}", s_lo)
        s += _shuffle(f"u{k + 1}", f"t{k}", f"t{k + 2}", s_hi)
        s += _shuffle(f"u{k + 2}", f"t{k + 1}", f"t{k + 3}", s_lo)
        s += _shuffle(f"u{k + 3}", f"t{k + 1}", f"t{k + 3}", s_hi)
    for q in range(4):
        s += _shuffle(f"o{q}", f"u{q}", f"u{q + 4}", p_lo)
        s += _shuffle(f"o{q + 4}", f"u{q}", f"u{q + 4}", p_hi)
    return s


_GATHER8 = f"""
#if {_LOOP}
wp::mat_t<8, 8, float> o;
for (int l = 0; l < 8; ++l)
    for (int q = 0; q < 8; ++q)
        o.data[q][l] = wp::address(rec, idx.c[l])->c[q];
return o;
#else
{_V}const wp::vec_t<8, float>* p[8];
for (int l = 0; l < 8; ++l) p[l] = wp::address(rec, idx.c[l]);
wd_f8 r0, r1, r2, r3, r4, r5, r6, r7;
__builtin_memcpy(&r0, p[0]->c, 32); __builtin_memcpy(&r1, p[1]->c, 32);
__builtin_memcpy(&r2, p[2]->c, 32); __builtin_memcpy(&r3, p[3]->c, 32);
__builtin_memcpy(&r4, p[4]->c, 32); __builtin_memcpy(&r5, p[5]->c, 32);
__builtin_memcpy(&r6, p[6]->c, 32); __builtin_memcpy(&r7, p[7]->c, 32);
{_transpose8()}wp::mat_t<8, 8, float> o;
__builtin_memcpy(o.data[0], &o0, 32); __builtin_memcpy(o.data[1], &o1, 32);
__builtin_memcpy(o.data[2], &o2, 32); __builtin_memcpy(o.data[3], &o3, 32);
__builtin_memcpy(o.data[4], &o4, 32); __builtin_memcpy(o.data[5], &o5, 32);
__builtin_memcpy(o.data[6], &o6, 32); __builtin_memcpy(o.data[7], &o7, 32);
return o;
#endif
"""


@wp.func_native(_GATHER8)
def gather8(rec: wp.array(dtype=lane_t), idx: lane_i) -> lane_rec:
    """The records rec[idx[l]] of eight lanes, transposed: row q of the result is field q of each lane."""
    ...


def make_lane_kernels(friction: bool, damped: bool, tdamp: bool, clip_normal: bool, periodic: tuple[bool, ...],
                      energy: bool = False, cut_energy=None, min_image=None, gone_radius: float = -1.0e30,
                      dim: int = 2, sorted_rows: bool = False):
    """The lane pass's two kernel functions for a 2D float32 scene with the linear law (Simulation's force_pass
    "lanes"): ``pack_lanes`` (the records of :data:`REC_A`, :data:`REC_B`) and ``forces_lanes`` (the pairs of the
    sliced list, a slice of eight rows a thread). The switches are the scene's (``Features``): friction, damping
    (the dashpots at the estimates v~), tangential damping, the clipped normal force, the periodic axes and the
    energy books. The books are those of the scatter pass with the dissipative work booked in integrate
    (``Features.books_in_integrate``, change 64): per contact the springs' energy changes and releases (the
    friction book, float64), the dissipative forces fd, fdt of both particles, and for a contact a grain cut as it
    left its elastic energy (``cut_energy``: kernels' pair_cut_energy, on the kernels' ``min_image`` separation)
    into that grain's force accumulator."""
    if dim not in (2, 3):
        raise ValueError(f"the lane pass is 2D or 3D, got dim = {dim!r}")
    vec = wp.vec2f if dim == 2 else wp.vec3f
    per = tuple(periodic) + (False,) * (3 - len(periodic))
    half_gone = wp.float32(0.5 * gone_radius)
    if energy and (cut_energy is None or min_image is None):
        raise ValueError("the lane pass's energy books need the kernels' pair_cut_energy and min_image")

    @wp.func
    def left_now(r: lane_t):
        """kernels.left_now over lanes: a radius negated at the last step (not yet GONE_RADIUS)."""
        return lmul(llt(r, lane_t()), llt(lane_t(half_gone), r))

    @wp.func
    def splat(s: wp.float32):
        return lane_t(s)

    @wp.func
    def nearest_image(d: lane_t, box: wp.float32):
        """kernels.nearest_image over lanes: d - box where d > box/2, d + box where d < -box/2."""
        return lsel(llt(splat(wp.float32(0.5) * box), d), lsub(d, splat(box)),
                    lsel(llt(d, splat(wp.float32(-0.5) * box)), ladd(d, splat(box)), d))

    @wp.func
    def window_fraction(delta: lane_t, vn_d: lane_t, dt: wp.float32):
        """laws.window_fraction over lanes."""
        s = lmul(lmul(labs(vn_d), splat(dt)), splat(wp.float32(0.5)))
        part = ldiv(ladd(delta, s), lmul(splat(wp.float32(2.0)), s))
        return lsel(llt(delta, s), lsel(llt(lneg(s), delta), part, lane_t()), splat(wp.float32(1.0)))

    @wp.func
    def clip(fn: lane_t):
        if wp.static(clip_normal):
            return lmax(fn, lane_t())
        return fn

    @wp.func
    def slice_rows(i0: int, lim: int, cnt: wp.array(dtype=wp.int32), rows_of: wp.array(dtype=wp.int32)):
        """The rows of the slice at positions i0 .. i0 + 7 (themselves, or with the sorted list rows_of's), their
        pair counts (0 for a position past the limit, whose lane repeats the last row) and the longest count."""
        ii = lane_i()
        cl = lane_i()
        width = int(0)
        for l in range(LANES):
            i = wp.min(i0 + l, lim - 1)
            if wp.static(sorted_rows):
                i = rows_of[i]
            ii[l] = i
            c = int(0)
            if i0 + l < lim:
                c = cnt[i]
            cl[l] = c
            width = wp.max(width, c)
        return ii, cl, width

    if dim == 3:
        return _make_lanes_3d(friction, damped, tdamp, per, energy, cut_energy, min_image, half_gone,
                              left_now, splat, nearest_image, window_fraction, clip, slice_rows)

    @wp.func
    def lane_geom(
        xix: lane_t, xiy: lane_t, ri: lane_t, dix: lane_t, diy: lane_t,
        xjx: lane_t, xjy: lane_t, rj: lane_t, djx: lane_t, djy: lane_t,
        hx: lane_t, hy: lane_t, box: vec, dt: wp.float32,
    ):
        """The law's first terms for eight pairs: the separation d (minimum image), r_i + r_j, |d|^2, the touch
        mask and the window's pre-test (laws.window_possible), and the mask of the lanes whose pair the rest of
        the law may give anything: touching, holding a spring, cut, or in reach of the window's dashpot. A k-th
        contact of eight rows with no such lane adds nothing (its forces are zero, its springs are zero and stay
        so), and the pass skips the rest of the law there: most pairs of a list with a wide skin are apart."""
        zero = lane_t()
        dx = lsub(xix, xjx)
        dy = lsub(xiy, xjy)
        if wp.static(per[0]):
            dx = nearest_image(dx, box[0])
        if wp.static(per[1]):
            dy = nearest_image(dy, box[1])
        rsum = ladd(ri, rj)
        dist2 = ladd(lmul(dx, dx), lmul(dy, dy))
        touch = lmul(lle(zero, lmin(ri, rj)), lmul(llt(dist2, lmul(rsum, rsum)), lne(dist2, zero)))
        need = touch
        poss = zero
        if wp.static(friction):
            need = lmax(need, lmax(lne(hx, zero), lne(hy, zero)))
        if wp.static(energy):
            need = lmax(need, lmul(lmax(left_now(ri), left_now(rj)), llt(lane_t(half_gone), lmin(ri, rj))))
        if wp.static(damped):
            gap = lsub(lsqrt(dist2), rsum)
            dvx = lsub(dix, djx)
            dvy = lsub(diy, djy)
            reach = lmul(lmul(ladd(lmul(dvx, dvx), lmul(dvy, dvy)), splat(dt)), splat(dt))
            poss = lmax(lle(gap, zero), llt(lmul(lmul(splat(wp.float32(4.0)), gap), gap),
                                            lmul(reach, splat(wp.float32(1.0001)))))
            need = lmax(need, lmul(poss, llt(zero, dist2)))
        return dx, dy, rsum, dist2, touch, poss, need

    @wp.func
    def lane_law(
        xix: lane_t, xiy: lane_t, vix: lane_t, viy: lane_t, wi: lane_t, ri: lane_t, mi: lane_t,
        dix: lane_t, diy: lane_t, wdi: lane_t,
        xjx: lane_t, xjy: lane_t, vjx: lane_t, vjy: lane_t, wj: lane_t, rj: lane_t, mj: lane_t,
        djx: lane_t, djy: lane_t, wdj: lane_t,
        hx: lane_t, hy: lane_t, dx: lane_t, dy: lane_t, rsum: lane_t, dist2: lane_t, touch: lane_t, poss: lane_t,
        dt: wp.float32, kn: wp.float32, kt: wp.float32, zn: wp.float32,
        zt: wp.float32, mu: wp.float32, lim2: wp.float32,
    ):
        """The scatter pass's pair terms (kernels.make_forces) for eight pairs: the force on the owner, the
        torques on owner and partner, the new tangential spring, the overlap guard's mask, and for the books the
        dissipative normal and the tangential force on the owner, the friction book's term [J] (float32, as the
        scalar pass computes it before its conversion) and the mask of the contacts cut as a grain left.
        A touching pair (both radii >= 0, 0 < |d|^2 < (r_i + r_j)^2) gets laws.linear_response; a separated
        one with damping its kick-window dashpot (laws.linear_window) and a released spring; every other lane
        zeros. Each lane's arithmetic is the scalar pass's, operation for operation."""
        zero = lane_t()
        one = splat(wp.float32(1.0))
        half = splat(wp.float32(0.5))
        dist = lsqrt(dist2)
        inv = ldiv(one, dist)
        nx = lmul(dx, inv)
        ny = lmul(dy, inv)
        delta = lsub(rsum, dist)
        guard = lmul(touch, llt(lmul(splat(lim2), lmin(ri, rj)), delta))
        m_eff = ldiv(one, ladd(mi, mj))
        vrx = lsub(vix, vjx)
        vry = lsub(viy, vjy)
        a = lneg(lsub(ri, lmul(half, delta)))
        cix = lmul(a, nx)
        ciy = lmul(a, ny)
        b = lsub(rj, lmul(half, delta))
        cjx = lmul(b, nx)
        cjy = lmul(b, ny)
        if wp.static(friction):  # + omega_i x c_i - omega_j x c_j (2D: omega x c = (-w c_y, w c_x))
            vrx = lsub(ladd(vrx, lmul(lneg(wi), ciy)), lmul(lneg(wj), cjy))
            vry = lsub(ladd(vry, lmul(wi, cix)), lmul(wj, cjx))
        vdx = vrx
        vdy = vry
        if wp.static(damped):
            vdx = lsub(dix, djx)
            vdy = lsub(diy, djy)
            if wp.static(tdamp):
                vdx = lsub(ladd(vdx, lmul(lneg(wdi), ciy)), lmul(lneg(wdj), cjy))
                vdy = lsub(ladd(vdy, lmul(wdi, cix)), lmul(wdj, cjx))
        # laws.linear_response
        vn = ladd(lmul(vrx, nx), lmul(vry, ny))
        c0 = lmul(splat(wp.float32(2.0) * zn), lsqrt(lmul(splat(kn), m_eff)))  # damping_coefficient(zn, kn, m)
        cn = c0
        vn_d = vn
        frac = one
        if wp.static(damped):
            vn_d = ladd(lmul(vdx, nx), lmul(vdy, ny))
            frac = window_fraction(delta, vn_d, dt)
            cn = lmul(frac, cn)
        fn = clip(lsub(lmul(splat(kn), delta), lmul(cn, vn_d)))
        fx = lmul(fn, nx)
        fy = lmul(fn, ny)
        fnd = lsub(fn, lmul(splat(kn), delta))  # (the books: dashpot and clipped spring)
        fdx = lsel(touch, lmul(fnd, nx), zero)
        fdy = lsel(touch, lmul(fnd, ny), zero)
        ftx = zero
        fty = zero
        efc = zero
        ti = zero
        tj = zero
        gx = zero
        gy = zero
        cut = zero
        if wp.static(energy):  # kernels.cut_pair: one of the two left at the last step, neither earlier
            cut = lmul(lmax(left_now(ri), left_now(rj)), llt(lane_t(half_gone), lmin(ri, rj)))
        if wp.static(friction):
            vtx = lsub(vrx, lmul(vn, nx))
            vty = lsub(vry, lmul(vn, ny))
            # rotate_history (2D): sign(h . t) |h| t with t = (-n_y, n_x), zero where h . t = 0
            tx = lneg(ny)
            s = ladd(lmul(hx, tx), lmul(hy, nx))
            lx = lsqrt(ladd(lmul(hx, hx), lmul(hy, hy)))
            lx = lsel(llt(s, zero), lneg(lx), lx)
            keep = lne(s, zero)
            hnx = ladd(lsel(keep, lmul(lx, tx), zero), lmul(vtx, splat(dt)))
            hny = ladd(lsel(keep, lmul(lx, nx), zero), lmul(vty, splat(dt)))
            ct = zero
            vtdx = vtx
            vtdy = vty
            if wp.static(tdamp):
                ct = lmul(frac, lmul(splat(wp.float32(2.0) * zt), lsqrt(lmul(splat(kt), m_eff))))
                vtdx = lsub(vdx, lmul(vn_d, nx))
                vtdy = lsub(vdy, lmul(vn_d, ny))
            # laws.linear_tangential
            ftx = lsub(lmul(splat(-kt), hnx), lmul(ct, vtdx))
            fty = lsub(lmul(splat(-kt), hny), lmul(ct, vtdy))
            cap = lmul(splat(mu), labs(fn))
            lft2 = ladd(lmul(ftx, ftx), lmul(fty, fty))
            slip = llt(lmul(cap, cap), lft2)
            lft = lsqrt(lft2)
            sc = lmul(slip, llt(zero, lft))
            ftx = lsel(sc, lmul(ftx, ldiv(cap, lft)), ftx)
            fty = lsel(sc, lmul(fty, ldiv(cap, lft)), fty)
            gx = lsel(slip, ldiv(lneg(ladd(ftx, lmul(ct, vtdx))), splat(kt)), hnx)
            gy = lsel(slip, ldiv(lneg(ladd(fty, lmul(ct, vtdy))), splat(kt)), hny)
            fx = ladd(fx, ftx)
            fy = ladd(fy, fty)
            ti = lsub(lmul(cix, fty), lmul(ciy, ftx))
            tj = lsub(lmul(cjx, lneg(fty)), lmul(cjy, lneg(ftx)))
            if wp.static(energy):
                # the spring's energy change (laws.linear_response, work in integrate); a separated pair's spring
                # released (kernels.spring_release), not where its contact was cut (pair_cut_energy books it)
                de = lmul(lmul(splat(wp.float32(-0.5)), splat(kt)),
                          lsub(ladd(lmul(gx, gx), lmul(gy, gy)), ladd(lmul(hx, hx), lmul(hy, hy))))
                rel = lmul(lmul(splat(wp.float32(0.5)), splat(kt)), ladd(lmul(hx, hx), lmul(hy, hy)))
                efc = lsel(touch, de, lsel(cut, zero, rel))
            gx = lsel(touch, gx, zero)
            gy = lsel(touch, gy, zero)
            ti = lsel(touch, ti, zero)
            tj = lsel(touch, tj, zero)
            ftx = lsel(touch, ftx, zero)
            fty = lsel(touch, fty, zero)
        fx = lsel(touch, fx, zero)
        fy = lsel(touch, fy, zero)
        if wp.static(damped):  # a separated pair's kick-window dashpot (laws.window_possible, linear_window)
            dvx = lsub(dix, djx)
            dvy = lsub(diy, djy)
            vnd_w = ladd(lmul(dvx, nx), lmul(dvy, ny))
            frac_w = window_fraction(delta, vnd_w, dt)
            fw = clip(lsub(lmul(splat(kn), zero), lmul(lmul(frac_w, c0), vnd_w)))
            fw = lsel(llt(zero, frac_w), fw, zero)
            win = lmul(lmul(lsub(one, touch), llt(zero, dist2)), lmul(poss, lne(fw, zero)))
            win = lsel(cut, zero, win)
            fx = lsel(win, lmul(fw, nx), fx)
            fy = lsel(win, lmul(fw, ny), fy)
            fdx = lsel(win, fx, fdx)
            fdy = lsel(win, fy, fdy)
        return fx, fy, ti, tj, gx, gy, guard, fdx, fdy, ftx, fty, efc, cut

    @wp.func
    def estimates(rec_b: wp.array(dtype=lane_t), idx: lane_i):
        """The dashpot estimates v~_x, v~_y, omega~ of eight particles from their records B (zeros without
        damping, where the scene has no records B)."""
        if wp.static(damped):
            rb = gather8(rec_b, idx)
            return rb[0], rb[1], rb[2]
        return lane_t(), lane_t(), lane_t()

    def pack_lanes(
        n: int,
        n_dev: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=wp.float32),
        rad: wp.array(dtype=wp.float32),
        inv_m: wp.array(dtype=wp.float32),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=wp.float32),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
        rec_c: wp.array(dtype=lane_t),
    ):
        """Each live particle's lane records (:func:`pack_row`; integrate writes them instead with
        ``Features.lane_pack``, change 108)."""
        i = wp.tid()
        if i >= wp.min(n, n_dev[0]):
            return
        pack_row(i, x, v, w, rad, inv_m, vd, wd, rec_a, rec_b, rec_c)

    @wp.func
    def pack_row(
        i: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=wp.float32),
        rad: wp.array(dtype=wp.float32),
        inv_m: wp.array(dtype=wp.float32),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=wp.float32),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
        rec_c: wp.array(dtype=lane_t),
    ):
        """Particle i's lane records: A = [x, y, v_x, v_y, omega, r, 1/m, 0] and, with damping,
        B = [v~_x, v~_y, omega~, 0, ...] (what the scatter pass reads of a particle; zeros for what the
        scene has not; rec_c is 3D's)."""
        p = x[i]
        q = v[i]
        wi = wp.float32(0.0)
        if wp.static(friction):
            wi = w[i]
        rec_a[i] = lane_t(p[0], p[1], q[0], q[1], wi, rad[i], inv_m[i], wp.float32(0.0))
        if wp.static(damped):
            u = vd[i]
            wdi = wp.float32(0.0)
            if wp.static(tdamp):
                wdi = wd[i]
            rec_b[i] = lane_t(u[0], u[1], wdi, wp.float32(0.0), wp.float32(0.0), wp.float32(0.0), wp.float32(0.0),
                              wp.float32(0.0))

    def forces_lanes(
        n: int,
        i0: int,
        n_dev: wp.array(dtype=wp.int32),
        start: wp.array(dtype=wp.int32),
        cnt: wp.array(dtype=wp.int32),
        rows_of: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        hist: wp.array(dtype=vec),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
        rec_c: wp.array(dtype=lane_t),
        box: vec,
        dt: wp.float32,
        kn: wp.float32,
        kt: wp.float32,
        zn: wp.float32,
        zt: wp.float32,
        mu: wp.float32,
        overlap_lim: wp.float32,
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=wp.float32),
        overlap_row: wp.array(dtype=wp.int32),
        fd: wp.array(dtype=vec),
        fdt: wp.array(dtype=vec),
        e_fric: wp.array(dtype=wp.float64),
    ):
        """The pairs of one slice (positions i0 .. i0 + 7 of the sliced list, ``list_lanes`` = 8: rows i0 .. i0 + 7,
        or with the list's rows sorted by count, ``list_sort``, the rows rows_of[i0 + l]), a row a lane:
        the k-th contacts of the eight rows through :func:`lane_law` together. The owners' sums are added
        to f, tq once a row (after its contacts, in slot order, as the scatter pass sums them); the partner
        terms and the springs are scattered lane by lane, in lane order. The walls are ``forces_walls``'."""
        i0 = i0 + wp.tid() * LANES  # rows i0 .. n-1 of a slice-aligned chunk (the CPU threads; i0 = 0 otherwise)
        lim = wp.min(n, n_dev[0])
        if i0 >= lim:
            return
        ii, cl, width = slice_rows(i0, lim, cnt, rows_of)
        ra = gather8(rec_a, ii)
        dix, diy, wdi = estimates(rec_b, ii)
        lim2 = overlap_lim * wp.float32(2.0)
        s0 = start[ii[0]]  # (the slice's start: its lane 0's row)
        sfx = lane_t()
        sfy = lane_t()
        sti = lane_t()
        sdx = lane_t()  # (the books: the owners' dissipative forces and friction books)
        sdy = lane_t()
        stx = lane_t()
        sty = lane_t()
        sef = lane_d()
        for k in range(width):
            s = s0 + LANES * k
            jj = lane_i()
            hx = lane_t()
            hy = lane_t()
            for l in range(LANES):
                j = ii[l]  # (a padding lane: itself, at distance 0, which the law leaves at zero)
                if k < cl[l]:
                    j = pj[s + l]
                    if wp.static(friction):
                        h = hist[s + l]
                        hx[l] = h[0]
                        hy[l] = h[1]
                jj[l] = j
            qa = gather8(rec_a, jj)
            djx, djy, wdj = estimates(rec_b, jj)
            dx, dy, rsum, dist2, touch, poss, need = lane_geom(ra[0], ra[1], ra[5], dix, diy, qa[0], qa[1], qa[5],
                                                               djx, djy, hx, hy, box, dt)
            if lany(need) == 0:
                continue  # (no lane touches, holds a spring, is cut or may get the window's dashpot: all zeros)
            fx, fy, ti, tj, gx, gy, guard, fdx, fdy, ftx, fty, efc, cut = lane_law(
                ra[0], ra[1], ra[2], ra[3], ra[4], ra[5], ra[6], dix, diy, wdi,
                qa[0], qa[1], qa[2], qa[3], qa[4], qa[5], qa[6], djx, djy, wdj,
                hx, hy, dx, dy, rsum, dist2, touch, poss, dt, kn, kt, zn, zt, mu, lim2,
            )
            sfx = ladd(sfx, fx)
            sfy = ladd(sfy, fy)
            if wp.static(friction):
                sti = ladd(sti, ti)
            if wp.static(energy):
                sdx = ladd(sdx, fdx)
                sdy = ladd(sdy, fdy)
                if wp.static(friction):
                    stx = ladd(stx, ftx)
                    sty = ladd(sty, fty)
                    sef = lacc64(sef, efc)  # (a lane past its row's end adds 0: its spring is zero, not loaded)
            for l in range(LANES):
                # every lane scatters, with no branch on the data (change 116): a lane the law left at zero (not
                # needed, or past its row's end, where j is the row itself) adds zeros and stores its zero spring.
                # x - 0 is x to the bit, and those writes fall on the list's partners and the slice's own rows,
                # which the CPU threads' zones cover already (Simulation._plan_chunks). The branch it replaces
                # (k < cl[l] and need[l] != 0: about half the slots of a dense packing touch) cost the 12k bench's
                # force pass ~50 us (docs/performance.md, change 116).
                j = jj[l]
                if wp.static(energy):
                    if cut[l] != wp.float32(0.0) and k < cl[l]:  # its elastic energy, into the accumulator of the
                        # one that left (not a lane past its row's end, whose j is the row itself)
                        d = min_image(vec(ra[0, l] - qa[0, l], ra[1, l] - qa[1, l]), box)
                        e_cut = wp.float32(cut_energy(vec(hx[l], hy[l]), wp.float32(0.0), kn, kt,
                                                      wp.float32(0.0), ra[5, l], qa[5, l], d,
                                                      vec(ra[2, l] - qa[2, l], ra[3, l] - qa[3, l]), dt))
                        if ra[5, l] < wp.float32(0.0):
                            sfx[l] = sfx[l] + e_cut
                        else:
                            wp.atomic_add(f, j, vec(e_cut, wp.float32(0.0)))
                wp.atomic_sub(f, j, vec(fx[l], fy[l]))
                if wp.static(friction):
                    hist[s + l] = vec(gx[l], gy[l])
                    wp.atomic_add(tq, j, tj[l])
                if wp.static(energy):
                    wp.atomic_sub(fd, j, vec(fdx[l], fdy[l]))
                    if wp.static(friction):
                        wp.atomic_sub(fdt, j, vec(ftx[l], fty[l]))
                if guard[l] != wp.float32(0.0):
                    overlap_row[0] = ii[l] + 1
        for l in range(LANES):
            if i0 + l < lim:
                i = ii[l]
                wp.atomic_add(f, i, vec(sfx[l], sfy[l]))
                if wp.static(friction):
                    wp.atomic_add(tq, i, sti[l])
                if wp.static(energy):
                    wp.atomic_add(fd, i, vec(sdx[l], sdy[l]))
                    if wp.static(friction):
                        e_fric[i] = e_fric[i] + sef[l]
                        wp.atomic_add(fdt, i, vec(stx[l], sty[l]))

    return {"pack_lanes": pack_lanes, "forces_lanes": forces_lanes, "pack_row": pack_row}


#: fields of a 3D particle's lane records (:func:`make_lane_kernels` with dim = 3): record A; record B with friction
#: or damping (the spin and the velocity estimate); record C with the tangential dashpot (the spin estimate)
REC3_A = ("x", "y", "z", "vx", "vy", "vz", "r", "inv_m")
REC3_B = ("wx", "wy", "wz", "vdx", "vdy", "vdz", "-", "-")
REC3_C = ("wdx", "wdy", "wdz", "-", "-", "-", "-", "-")


@wp.func
def ldot3(ax: lane_t, ay: lane_t, az: lane_t, bx: lane_t, by: lane_t, bz: lane_t):
    """wp.dot of two 3-vectors over lanes, in its order: (a_x b_x + a_y b_y) + a_z b_z."""
    return ladd(ladd(lmul(ax, bx), lmul(ay, by)), lmul(az, bz))


@wp.func
def lcross3(ax: lane_t, ay: lane_t, az: lane_t, bx: lane_t, by: lane_t, bz: lane_t):
    """wp.cross of two 3-vectors over lanes, operation for operation: (a_y b_z - a_z b_y, a_z b_x - a_x b_z,
    a_x b_y - a_y b_x)."""
    return (lsub(lmul(ay, bz), lmul(az, by)), lsub(lmul(az, bx), lmul(ax, bz)), lsub(lmul(ax, by), lmul(ay, bx)))


def _make_lanes_3d(friction, damped, tdamp, per, energy, cut_energy, min_image, half_gone, left_now, splat,
                   nearest_image, window_fraction, clip, slice_rows):
    """make_lane_kernels for dim = 3 (spheres): the same pass with vec3 positions, spins, springs and torques.
    The records: :data:`REC3_A`, and with friction or damping :data:`REC3_B`, with the tangential dashpot
    :data:`REC3_C`. The law is the scatter pass's 3D one operation for operation (laws.rotate_history's
    projection restored to the spring's length, the spins' cross products as wp.cross, dot products as wp.dot)."""
    vec = wp.vec3f
    need_b = friction or damped

    @wp.func
    def lane_geom3(a: lane_rec, b: lane_rec, qa: lane_rec, qb: lane_rec, hx: lane_t, hy: lane_t, hz: lane_t,
                   box: vec, dt: wp.float32):
        """The law's first terms for eight pairs: the separation d (minimum image), r_i + r_j, |d|^2, the touch
        mask and the window's pre-test (laws.window_possible), and the mask of the lanes whose pair the rest of the
        law may give anything: touching, holding a spring, cut, or in reach of the window's dashpot. A k-th
        contact of eight rows with no such lane adds nothing (its forces are zero, its springs are zero and stay
        so), and the pass skips the rest of the law there: most pairs of a list with a wide skin are apart."""
        zero = lane_t()
        dx = lsub(a[0], qa[0])
        dy = lsub(a[1], qa[1])
        dz = lsub(a[2], qa[2])
        if wp.static(per[0]):
            dx = nearest_image(dx, box[0])
        if wp.static(per[1]):
            dy = nearest_image(dy, box[1])
        if wp.static(per[2]):
            dz = nearest_image(dz, box[2])
        ri = a[6]
        rj = qa[6]
        rsum = ladd(ri, rj)
        dist2 = ldot3(dx, dy, dz, dx, dy, dz)
        touch = lmul(lle(zero, lmin(ri, rj)), lmul(llt(dist2, lmul(rsum, rsum)), lne(dist2, zero)))
        need = touch
        poss = zero
        if wp.static(friction):
            need = lmax(need, lmax(lne(hx, zero), lmax(lne(hy, zero), lne(hz, zero))))
        if wp.static(energy):
            need = lmax(need, lmul(lmax(left_now(ri), left_now(rj)), llt(lane_t(half_gone), lmin(ri, rj))))
        if wp.static(damped):
            gap = lsub(lsqrt(dist2), rsum)
            dvx = lsub(b[3], qb[3])
            dvy = lsub(b[4], qb[4])
            dvz = lsub(b[5], qb[5])
            reach = lmul(lmul(ldot3(dvx, dvy, dvz, dvx, dvy, dvz), splat(dt)), splat(dt))
            poss = lmax(lle(gap, zero), llt(lmul(lmul(splat(wp.float32(4.0)), gap), gap),
                                            lmul(reach, splat(wp.float32(1.0001)))))
            need = lmax(need, lmul(poss, llt(zero, dist2)))
        return dx, dy, dz, rsum, dist2, touch, poss, need

    @wp.func
    def lane_law3(
        a: lane_rec, b: lane_rec, c: lane_rec, qa: lane_rec, qb: lane_rec, qc: lane_rec,
        hx: lane_t, hy: lane_t, hz: lane_t, dx: lane_t, dy: lane_t, dz: lane_t, rsum: lane_t, dist2: lane_t,
        touch: lane_t, poss: lane_t, dt: wp.float32, kn: wp.float32, kt: wp.float32,
        zn: wp.float32, zt: wp.float32, mu: wp.float32, lim2: wp.float32,
    ):
        """The 3D pair terms of eight pairs (the owners' records a, b, c, the partners' qa, qb, qc): as
        lane_law in 2D, each lane's arithmetic the scatter pass's. Returns the force on the owner (3), the
        torques on owner (3) and partner (3), the new spring (3), the guard's mask, the dissipative normal
        force (3) and the tangential force (3) on the owner, the friction book's term and the cut mask."""
        zero = lane_t()
        one = splat(wp.float32(1.0))
        half = splat(wp.float32(0.5))
        ri = a[6]
        rj = qa[6]
        dist = lsqrt(dist2)
        inv = ldiv(one, dist)
        nx = lmul(dx, inv)
        ny = lmul(dy, inv)
        nz = lmul(dz, inv)
        delta = lsub(rsum, dist)
        guard = lmul(touch, llt(lmul(splat(lim2), lmin(ri, rj)), delta))
        m_eff = ldiv(one, ladd(a[7], qa[7]))
        vrx = lsub(a[3], qa[3])
        vry = lsub(a[4], qa[4])
        vrz = lsub(a[5], qa[5])
        ai = lneg(lsub(ri, lmul(half, delta)))
        cix = lmul(ai, nx)
        ciy = lmul(ai, ny)
        ciz = lmul(ai, nz)
        bj = lsub(rj, lmul(half, delta))
        cjx = lmul(bj, nx)
        cjy = lmul(bj, ny)
        cjz = lmul(bj, nz)
        if wp.static(friction):  # + omega_i x c_i - omega_j x c_j
            six, siy, siz = lcross3(b[0], b[1], b[2], cix, ciy, ciz)
            sjx, sjy, sjz = lcross3(qb[0], qb[1], qb[2], cjx, cjy, cjz)
            vrx = lsub(ladd(vrx, six), sjx)
            vry = lsub(ladd(vry, siy), sjy)
            vrz = lsub(ladd(vrz, siz), sjz)
        vdx = vrx
        vdy = vry
        vdz = vrz
        if wp.static(damped):
            vdx = lsub(b[3], qb[3])
            vdy = lsub(b[4], qb[4])
            vdz = lsub(b[5], qb[5])
            if wp.static(tdamp):
                six, siy, siz = lcross3(c[0], c[1], c[2], cix, ciy, ciz)
                sjx, sjy, sjz = lcross3(qc[0], qc[1], qc[2], cjx, cjy, cjz)
                vdx = lsub(ladd(vdx, six), sjx)
                vdy = lsub(ladd(vdy, siy), sjy)
                vdz = lsub(ladd(vdz, siz), sjz)
        # laws.linear_response
        vn = ldot3(vrx, vry, vrz, nx, ny, nz)
        c0 = lmul(splat(wp.float32(2.0) * zn), lsqrt(lmul(splat(kn), m_eff)))
        cn = c0
        vn_d = vn
        frac = one
        if wp.static(damped):
            vn_d = ldot3(vdx, vdy, vdz, nx, ny, nz)
            frac = window_fraction(delta, vn_d, dt)
            cn = lmul(frac, cn)
        fn = clip(lsub(lmul(splat(kn), delta), lmul(cn, vn_d)))
        fx = lmul(fn, nx)
        fy = lmul(fn, ny)
        fz = lmul(fn, nz)
        fnd = lsub(fn, lmul(splat(kn), delta))
        fdx = lsel(touch, lmul(fnd, nx), zero)
        fdy = lsel(touch, lmul(fnd, ny), zero)
        fdz = lsel(touch, lmul(fnd, nz), zero)
        ftx = zero
        fty = zero
        ftz = zero
        efc = zero
        tix = zero
        tiy = zero
        tiz = zero
        tjx = zero
        tjy = zero
        tjz = zero
        gx = zero
        gy = zero
        gz = zero
        cut = zero
        if wp.static(energy):
            cut = lmul(lmax(left_now(ri), left_now(rj)), llt(lane_t(half_gone), lmin(ri, rj)))
        if wp.static(friction):
            vtx = lsub(vrx, lmul(vn, nx))
            vty = lsub(vry, lmul(vn, ny))
            vtz = lsub(vrz, lmul(vn, nz))
            # laws.rotate_history (3D): proj = h - (h . n) n, restored to |h| where |proj| > 0
            hn = ldot3(hx, hy, hz, nx, ny, nz)
            px = lsub(hx, lmul(hn, nx))
            py = lsub(hy, lmul(hn, ny))
            pz = lsub(hz, lmul(hn, nz))
            lp = lsqrt(ldot3(px, py, pz, px, py, pz))
            sc_p = ldiv(lsqrt(ldot3(hx, hy, hz, hx, hy, hz)), lp)
            pos = llt(zero, lp)
            hnx = ladd(lsel(pos, lmul(px, sc_p), px), lmul(vtx, splat(dt)))
            hny = ladd(lsel(pos, lmul(py, sc_p), py), lmul(vty, splat(dt)))
            hnz = ladd(lsel(pos, lmul(pz, sc_p), pz), lmul(vtz, splat(dt)))
            ct = zero
            vtdx = vtx
            vtdy = vty
            vtdz = vtz
            if wp.static(tdamp):
                ct = lmul(frac, lmul(splat(wp.float32(2.0) * zt), lsqrt(lmul(splat(kt), m_eff))))
                vtdx = lsub(vdx, lmul(vn_d, nx))
                vtdy = lsub(vdy, lmul(vn_d, ny))
                vtdz = lsub(vdz, lmul(vn_d, nz))
            # laws.linear_tangential
            ftx = lsub(lmul(splat(-kt), hnx), lmul(ct, vtdx))
            fty = lsub(lmul(splat(-kt), hny), lmul(ct, vtdy))
            ftz = lsub(lmul(splat(-kt), hnz), lmul(ct, vtdz))
            cap = lmul(splat(mu), labs(fn))
            lft2 = ldot3(ftx, fty, ftz, ftx, fty, ftz)
            slip = llt(lmul(cap, cap), lft2)
            lft = lsqrt(lft2)
            sc = lmul(slip, llt(zero, lft))
            ftx = lsel(sc, lmul(ftx, ldiv(cap, lft)), ftx)
            fty = lsel(sc, lmul(fty, ldiv(cap, lft)), fty)
            ftz = lsel(sc, lmul(ftz, ldiv(cap, lft)), ftz)
            gx = lsel(slip, ldiv(lneg(ladd(ftx, lmul(ct, vtdx))), splat(kt)), hnx)
            gy = lsel(slip, ldiv(lneg(ladd(fty, lmul(ct, vtdy))), splat(kt)), hny)
            gz = lsel(slip, ldiv(lneg(ladd(ftz, lmul(ct, vtdz))), splat(kt)), hnz)
            fx = ladd(fx, ftx)
            fy = ladd(fy, fty)
            fz = ladd(fz, ftz)
            tix, tiy, tiz = lcross3(cix, ciy, ciz, ftx, fty, ftz)
            tjx, tjy, tjz = lcross3(cjx, cjy, cjz, lneg(ftx), lneg(fty), lneg(ftz))
            if wp.static(energy):
                hh = ldot3(hx, hy, hz, hx, hy, hz)
                de = lmul(lmul(splat(wp.float32(-0.5)), splat(kt)), lsub(ldot3(gx, gy, gz, gx, gy, gz), hh))
                rel = lmul(lmul(splat(wp.float32(0.5)), splat(kt)), hh)
                efc = lsel(touch, de, lsel(cut, zero, rel))
            gx = lsel(touch, gx, zero)
            gy = lsel(touch, gy, zero)
            gz = lsel(touch, gz, zero)
            tix = lsel(touch, tix, zero)
            tiy = lsel(touch, tiy, zero)
            tiz = lsel(touch, tiz, zero)
            tjx = lsel(touch, tjx, zero)
            tjy = lsel(touch, tjy, zero)
            tjz = lsel(touch, tjz, zero)
            ftx = lsel(touch, ftx, zero)
            fty = lsel(touch, fty, zero)
            ftz = lsel(touch, ftz, zero)
        fx = lsel(touch, fx, zero)
        fy = lsel(touch, fy, zero)
        fz = lsel(touch, fz, zero)
        if wp.static(damped):  # a separated pair's kick-window dashpot (laws.window_possible, linear_window)
            dvx = lsub(b[3], qb[3])
            dvy = lsub(b[4], qb[4])
            dvz = lsub(b[5], qb[5])
            vnd_w = ldot3(dvx, dvy, dvz, nx, ny, nz)
            frac_w = window_fraction(delta, vnd_w, dt)
            fw = clip(lsub(lmul(splat(kn), zero), lmul(lmul(frac_w, c0), vnd_w)))
            fw = lsel(llt(zero, frac_w), fw, zero)
            win = lmul(lmul(lsub(one, touch), llt(zero, dist2)), lmul(poss, lne(fw, zero)))
            win = lsel(cut, zero, win)
            fx = lsel(win, lmul(fw, nx), fx)
            fy = lsel(win, lmul(fw, ny), fy)
            fz = lsel(win, lmul(fw, nz), fz)
            fdx = lsel(win, fx, fdx)
            fdy = lsel(win, fy, fdy)
            fdz = lsel(win, fz, fdz)
        return (fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, gx, gy, gz, guard, fdx, fdy, fdz, ftx, fty, ftz, efc,
                cut)

    def pack_lanes(
        n: int,
        n_dev: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=vec),
        rad: wp.array(dtype=wp.float32),
        inv_m: wp.array(dtype=wp.float32),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=vec),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
        rec_c: wp.array(dtype=lane_t),
    ):
        """Each live sphere's lane records (:func:`pack_row`; integrate writes them instead with
        ``Features.lane_pack``, change 108)."""
        i = wp.tid()
        if i >= wp.min(n, n_dev[0]):
            return
        pack_row(i, x, v, w, rad, inv_m, vd, wd, rec_a, rec_b, rec_c)

    @wp.func
    def pack_row(
        i: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=vec),
        rad: wp.array(dtype=wp.float32),
        inv_m: wp.array(dtype=wp.float32),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=vec),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
        rec_c: wp.array(dtype=lane_t),
    ):
        """Sphere i's lane records: A = [x, y, z, v_x, v_y, v_z, r, 1/m]; with friction or damping
        B = [omega_x, omega_y, omega_z, v~_x, v~_y, v~_z, 0, 0]; with the tangential dashpot C = [omega~, 0, ...]
        (zeros for what the scene has not)."""
        p = x[i]
        q = v[i]
        rec_a[i] = lane_t(p[0], p[1], p[2], q[0], q[1], q[2], rad[i], inv_m[i])
        if wp.static(need_b):
            s = vec()
            if wp.static(friction):
                s = w[i]
            u = vec()
            if wp.static(damped):
                u = vd[i]
            rec_b[i] = lane_t(s[0], s[1], s[2], u[0], u[1], u[2], wp.float32(0.0), wp.float32(0.0))
        if wp.static(tdamp):
            e = wd[i]
            rec_c[i] = lane_t(e[0], e[1], e[2], wp.float32(0.0), wp.float32(0.0), wp.float32(0.0), wp.float32(0.0),
                              wp.float32(0.0))

    def forces_lanes(
        n: int,
        i0: int,
        n_dev: wp.array(dtype=wp.int32),
        start: wp.array(dtype=wp.int32),
        cnt: wp.array(dtype=wp.int32),
        rows_of: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        hist: wp.array(dtype=vec),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
        rec_c: wp.array(dtype=lane_t),
        box: vec,
        dt: wp.float32,
        kn: wp.float32,
        kt: wp.float32,
        zn: wp.float32,
        zt: wp.float32,
        mu: wp.float32,
        overlap_lim: wp.float32,
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=vec),
        overlap_row: wp.array(dtype=wp.int32),
        fd: wp.array(dtype=vec),
        fdt: wp.array(dtype=vec),
        e_fric: wp.array(dtype=wp.float64),
    ):
        """The 3D pass over one slice of eight rows (as the 2D forces_lanes): the owners' sums added once a
        row, the partners' terms and the springs scattered lane by lane, in lane order."""
        i0 = i0 + wp.tid() * LANES
        lim = wp.min(n, n_dev[0])
        if i0 >= lim:
            return
        ii, cl, width = slice_rows(i0, lim, cnt, rows_of)
        ra = gather8(rec_a, ii)
        rb = lane_rec()
        rc = lane_rec()
        if wp.static(need_b):
            rb = gather8(rec_b, ii)
        if wp.static(tdamp):
            rc = gather8(rec_c, ii)
        lim2 = overlap_lim * wp.float32(2.0)
        s0 = start[ii[0]]
        sfx = lane_t()
        sfy = lane_t()
        sfz = lane_t()
        stix = lane_t()
        stiy = lane_t()
        stiz = lane_t()
        sdx = lane_t()
        sdy = lane_t()
        sdz = lane_t()
        stx = lane_t()
        sty = lane_t()
        stz = lane_t()
        sef = lane_d()
        for k in range(width):
            s = s0 + LANES * k
            jj = lane_i()
            hx = lane_t()
            hy = lane_t()
            hz = lane_t()
            for l in range(LANES):
                j = ii[l]  # (a padding lane: itself, at distance 0, which the law leaves at zero)
                if k < cl[l]:
                    j = pj[s + l]
                    if wp.static(friction):
                        h = hist[s + l]
                        hx[l] = h[0]
                        hy[l] = h[1]
                        hz[l] = h[2]
                jj[l] = j
            qa = gather8(rec_a, jj)
            qb = lane_rec()
            qc = lane_rec()
            if wp.static(damped):
                qb = gather8(rec_b, jj)
            dx, dy, dz, rsum, dist2, touch, poss, need = lane_geom3(ra, rb, qa, qb, hx, hy, hz, box, dt)
            if lany(need) == 0:
                continue  # (no lane touches, holds a spring, is cut or may get the window's dashpot: all zeros)
            if wp.static(friction and not damped):
                qb = gather8(rec_b, jj)
            if wp.static(tdamp):
                qc = gather8(rec_c, jj)
            (fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, gx, gy, gz, guard, fdx, fdy, fdz, ftx, fty, ftz, efc,
             cut) = lane_law3(ra, rb, rc, qa, qb, qc, hx, hy, hz, dx, dy, dz, rsum, dist2, touch, poss, dt, kn, kt, zn,
                              zt, mu, lim2)
            sfx = ladd(sfx, fx)
            sfy = ladd(sfy, fy)
            sfz = ladd(sfz, fz)
            if wp.static(friction):
                stix = ladd(stix, tix)
                stiy = ladd(stiy, tiy)
                stiz = ladd(stiz, tiz)
            if wp.static(energy):
                sdx = ladd(sdx, fdx)
                sdy = ladd(sdy, fdy)
                sdz = ladd(sdz, fdz)
                if wp.static(friction):
                    stx = ladd(stx, ftx)
                    sty = ladd(sty, fty)
                    stz = ladd(stz, ftz)
                    sef = lacc64(sef, efc)
            for l in range(LANES):
                # every lane scatters, with no branch on the data (change 116): a lane the law left at zero (not
                # needed, or past its row's end, where j is the row itself) adds zeros and stores its zero spring.
                # x - 0 is x to the bit, and those writes fall on the list's partners and the slice's own rows,
                # which the CPU threads' zones cover already (Simulation._plan_chunks). The branch it replaces
                # (k < cl[l] and need[l] != 0: about half the slots of a dense packing touch) cost the 12k bench's
                # force pass ~50 us (docs/performance.md, change 116).
                j = jj[l]
                if wp.static(energy):
                    if cut[l] != wp.float32(0.0) and k < cl[l]:  # its elastic energy, into the accumulator of the
                        # one that left (not a lane past its row's end, whose j is the row itself)
                        d = min_image(vec(ra[0, l] - qa[0, l], ra[1, l] - qa[1, l], ra[2, l] - qa[2, l]), box)
                        e_cut = wp.float32(cut_energy(
                            vec(hx[l], hy[l], hz[l]), vec(), kn, kt, wp.float32(0.0), ra[6, l], qa[6, l], d,
                            vec(ra[3, l] - qa[3, l], ra[4, l] - qa[4, l], ra[5, l] - qa[5, l]), dt))
                        if ra[6, l] < wp.float32(0.0):
                            sfx[l] = sfx[l] + e_cut
                        else:
                            wp.atomic_add(f, j, vec(e_cut, wp.float32(0.0), wp.float32(0.0)))
                wp.atomic_sub(f, j, vec(fx[l], fy[l], fz[l]))
                if wp.static(friction):
                    hist[s + l] = vec(gx[l], gy[l], gz[l])
                    wp.atomic_add(tq, j, vec(tjx[l], tjy[l], tjz[l]))
                if wp.static(energy):
                    wp.atomic_sub(fd, j, vec(fdx[l], fdy[l], fdz[l]))
                    if wp.static(friction):
                        wp.atomic_sub(fdt, j, vec(ftx[l], fty[l], ftz[l]))
                if guard[l] != wp.float32(0.0):
                    overlap_row[0] = ii[l] + 1
        for l in range(LANES):
            if i0 + l < lim:
                i = ii[l]
                wp.atomic_add(f, i, vec(sfx[l], sfy[l], sfz[l]))
                if wp.static(friction):
                    wp.atomic_add(tq, i, vec(stix[l], stiy[l], stiz[l]))
                if wp.static(energy):
                    wp.atomic_add(fd, i, vec(sdx[l], sdy[l], sdz[l]))
                    if wp.static(friction):
                        e_fric[i] = e_fric[i] + sef[l]
                        wp.atomic_add(fdt, i, vec(stx[l], sty[l], stz[l]))

    return {"pack_lanes": pack_lanes, "forces_lanes": forces_lanes, "pack_row": pack_row}
