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


import warp as wp

#: contacts evaluated together: one 256-bit vector of float32 (AVX; the CPUs this runs on have AVX2)
LANES = 8

#: eight float32, one a lane
lane_t = wp.types.vector(length=LANES, dtype=wp.float32)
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
#if defined(__CUDA_ARCH__) || !defined(__clang__)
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


#: eight float64 (the energy books' per-lane sums)
lane_d = wp.types.vector(length=LANES, dtype=wp.float64)


@wp.func_native("""
#if defined(__CUDA_ARCH__) || !defined(__clang__)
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
#if defined(__CUDA_ARCH__) || !defined(__clang__)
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
                      energy: bool = False, cut_energy=None, min_image=None, gone_radius: float = -1.0e30):
    """The lane pass's two kernel functions for a 2D float32 scene with the linear law (Simulation's force_pass
    "lanes"): ``pack_lanes`` (the records of :data:`REC_A`, :data:`REC_B`) and ``forces_lanes`` (the pairs of the
    sliced list, a slice of eight rows a thread). The switches are the scene's (``Features``): friction, damping
    (the dashpots at the estimates v~), tangential damping, the clipped normal force, the periodic axes and the
    energy books. The books are those of the scatter pass with the dissipative work booked in integrate
    (``Features.books_in_integrate``, change 64): per contact the springs' energy changes and releases (the
    friction book, float64), the dissipative forces fd, fdt of both particles, and for a contact a grain cut as it
    left its elastic energy (``cut_energy``: kernels' pair_cut_energy, on the kernels' ``min_image`` separation)
    into that grain's force accumulator."""
    vec = wp.vec2f
    per = tuple(periodic) + (False,) * (2 - len(periodic))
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
    def lane_law(
        xix: lane_t, xiy: lane_t, vix: lane_t, viy: lane_t, wi: lane_t, ri: lane_t, mi: lane_t,
        dix: lane_t, diy: lane_t, wdi: lane_t,
        xjx: lane_t, xjy: lane_t, vjx: lane_t, vjy: lane_t, wj: lane_t, rj: lane_t, mj: lane_t,
        djx: lane_t, djy: lane_t, wdj: lane_t,
        hx: lane_t, hy: lane_t, box: vec, dt: wp.float32, kn: wp.float32, kt: wp.float32, zn: wp.float32,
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
        dx = lsub(xix, xjx)
        dy = lsub(xiy, xjy)
        if wp.static(per[0]):
            dx = nearest_image(dx, box[0])
        if wp.static(per[1]):
            dy = nearest_image(dy, box[1])
        rsum = ladd(ri, rj)
        dist2 = ladd(lmul(dx, dx), lmul(dy, dy))
        touch = lmul(lle(zero, lmin(ri, rj)), lmul(llt(dist2, lmul(rsum, rsum)), lne(dist2, zero)))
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
            gap = lsub(dist, rsum)
            dvx = lsub(dix, djx)
            dvy = lsub(diy, djy)
            reach = lmul(lmul(ladd(lmul(dvx, dvx), lmul(dvy, dvy)), splat(dt)), splat(dt))
            poss = lmax(lle(gap, zero), llt(lmul(lmul(splat(wp.float32(4.0)), gap), gap),
                                            lmul(reach, splat(wp.float32(1.0001)))))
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
    ):
        """Each live particle's lane records: A = [x, y, v_x, v_y, omega, r, 1/m, 0] and, with damping,
        B = [v~_x, v~_y, omega~, 0, ...] (what the scatter pass reads of a particle; zeros for what the
        scene has not)."""
        i = wp.tid()
        if i >= wp.min(n, n_dev[0]):
            return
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
        pj: wp.array(dtype=wp.int32),
        hist: wp.array(dtype=vec),
        rec_a: wp.array(dtype=lane_t),
        rec_b: wp.array(dtype=lane_t),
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
        """The pairs of one slice (rows i0 .. i0 + 7 of the sliced list, ``list_lanes`` = 8), a row a lane:
        the k-th contacts of the eight rows through :func:`lane_law` together. The owners' sums are added
        to f, tq once a row (after its contacts, in slot order, as the scatter pass sums them); the partner
        terms and the springs are scattered lane by lane, in lane order. The walls are ``forces_walls``'."""
        i0 = i0 + wp.tid() * LANES  # rows i0 .. n-1 of a slice-aligned chunk (the CPU threads; i0 = 0 otherwise)
        lim = wp.min(n, n_dev[0])
        if i0 >= lim:
            return
        ii = lane_i()
        cl = lane_i()
        width = int(0)
        for l in range(LANES):
            i = wp.min(i0 + l, lim - 1)
            ii[l] = i
            c = int(0)
            if i0 + l < lim:
                c = cnt[i]
            cl[l] = c
            width = wp.max(width, c)
        ra = gather8(rec_a, ii)
        dix, diy, wdi = estimates(rec_b, ii)
        lim2 = overlap_lim * wp.float32(2.0)
        s0 = start[i0]  # (the slice's start: row i0 is its lane 0)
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
            fx, fy, ti, tj, gx, gy, guard, fdx, fdy, ftx, fty, efc, cut = lane_law(
                ra[0], ra[1], ra[2], ra[3], ra[4], ra[5], ra[6], dix, diy, wdi,
                qa[0], qa[1], qa[2], qa[3], qa[4], qa[5], qa[6], djx, djy, wdj,
                hx, hy, box, dt, kn, kt, zn, zt, mu, lim2,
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
                if k < cl[l]:
                    j = jj[l]
                    if wp.static(energy):
                        if cut[l] != wp.float32(0.0):  # its elastic energy, into the accumulator of the one that left
                            d = min_image(vec(ra[0, l] - qa[0, l], ra[1, l] - qa[1, l]), box)
                            e_cut = wp.float32(cut_energy(vec(hx[l], hy[l]), wp.float32(0.0), kn, kt,
                                                          wp.float32(0.0), ra[5, l], qa[5, l], d,
                                                          vec(ra[2, l] - qa[2, l], ra[3, l] - qa[3, l]), dt))
                            if ra[5, l] < wp.float32(0.0):
                                sfx[l] = sfx[l] + e_cut
                            else:
                                f[j] = f[j] + vec(e_cut, wp.float32(0.0))
                    f[j] = f[j] - vec(fx[l], fy[l])
                    if wp.static(friction):
                        hist[s + l] = vec(gx[l], gy[l])
                        tq[j] = tq[j] + tj[l]
                    if wp.static(energy):
                        fd[j] = fd[j] - vec(fdx[l], fdy[l])
                        if wp.static(friction):
                            fdt[j] = fdt[j] - vec(ftx[l], fty[l])
                    if guard[l] != wp.float32(0.0):
                        overlap_row[0] = ii[l] + 1
        for l in range(LANES):
            i = i0 + l
            if i < lim:
                f[i] = f[i] + vec(sfx[l], sfy[l])
                if wp.static(friction):
                    tq[i] = tq[i] + sti[l]
                if wp.static(energy):
                    fd[i] = fd[i] + vec(sdx[l], sdy[l])
                    if wp.static(friction):
                        e_fric[i] = e_fric[i] + sef[l]
                        fdt[i] = fdt[i] + vec(stx[l], sty[l])

    return {"pack_lanes": pack_lanes, "forces_lanes": forces_lanes}
