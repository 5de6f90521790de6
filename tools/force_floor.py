"""What the force pass could cost on this device: a ladder of minimal kernels over the bench's
own packing, neighbour list and particle order, against warpdem's force pass (issue 8).

The bench's dense packing (`warpdem bench`'s lattice, rows in cell order after a rebuild) is built
once per (dim, N); its arrays are then walked by kernels that do less and less than the real one:

  read        per row: load x_j of each owned pair, sum |x_i - x_j|^2, one store per particle
              (the list walk and the partner gathers, no atomics, nothing written per pair)
  read4       the same with the positions padded to 4 floats (3D only: 16-byte loads for 12 bytes)
  normal      linear normal spring, force scattered to j with float atomics, own sum stored
  history     + tangential spring history (read and written per pair), Coulomb cap, normal and
              tangential dashpots, spins and torques (the "full linear model" of issue 8, no walls
              and no energy books)
  history_ell the same over an ELL copy of the list (slot k of row i at k * n + i: the k-th
              writes of a warp are contiguous)
  records_ell ELL, the partner's force and torque stored per slot and summed over reverse rows
              (no float atomics)
  full_ell    a full list (each pair in both rows, ownership in the index's sign) in ELL layout, each
              row its own copy of the springs: every pair evaluated from the owner's side in both
              rows, nothing written to the partner (full_ell_law: warpdem's law; full_ell_books:
              with the dissipative forces and energies the books need)
  law         the same walk calling warpdem's own contact law (``laws.linear_response``)
  warpdem     the real force pass (``Simulation._forces``), energy books on and off, and the same
              scene without damping, without friction, without periodic sides, with other passes
              and list layouts (``VARIANTS``)

Each is timed over R launches between device syncs (best of 3), so launch overhead is hidden on
CUDA. The table prints µs per call, the rate in particle-steps/s the pass alone would allow, and
the bytes per particle its minimal traffic needs with the bandwidth that implies. Run:

    python tools/force_floor.py --device cuda:0 --dim 2 3 --n 1000000 --json floor.json
"""


import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

_KERNELS: dict[int, dict] = {}


def kernels(dim: int) -> dict:
    """The ladder's kernels for ``dim`` (float32; compiled once per dim)."""
    if dim in _KERNELS:
        return _KERNELS[dim]
    vec = wp.vec2 if dim == 2 else wp.vec3
    spin = wp.float32 if dim == 2 else wp.vec3

    @wp.func
    def cross_w(w: spin, c: vec) -> vec:  # w x c (2D: w is the z component)
        if wp.static(dim == 2):
            return vec(-w * c[1], w * c[0])
        else:
            return wp.cross(w, c)

    @wp.func
    def zero_spin() -> spin:
        if wp.static(dim == 2):
            return spin(0.0)
        else:
            return spin()

    @wp.func
    def moment(c: vec, f: vec) -> spin:  # c x f
        if wp.static(dim == 2):
            return c[0] * f[1] - c[1] * f[0]
        else:
            return wp.cross(c, f)

    def make_read(pos_t):
        """The "read" rung over positions of type ``pos_t`` (``vec``, or ``wp.vec4`` for "read4")."""

        def read(n: int, start: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32), x: wp.array(dtype=pos_t),
                 out: wp.array(dtype=wp.float32)):
            i = wp.tid()
            if i >= n:
                return
            xi = x[i]
            s = float(0.0)
            for c in range(start[i], start[i + 1]):
                d = xi - x[pj[c]]
                s += wp.dot(d, d)
            out[i] = s

        return read

    def normal(n: int, start: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32), x: wp.array(dtype=vec),
               rad: wp.array(dtype=wp.float32), kn: float, f: wp.array(dtype=vec)):
        i = wp.tid()
        if i >= n:
            return
        xi = x[i]
        ri = rad[i]
        fi = vec()
        for c in range(start[i], start[i + 1]):
            j = pj[c]
            d = xi - x[j]
            rs = ri + rad[j]
            d2 = wp.dot(d, d)
            if d2 < rs * rs and d2 > 0.0:
                dist = wp.sqrt(d2)
                fc = (kn * (rs - dist) / dist) * d
                fi += fc
                wp.atomic_sub(f, j, fc)
        wp.atomic_add(f, i, fi)

    from warpdem.engine.laws import make_laws

    laws = make_laws(dim, wp.float32, True, friction=True, damping=True)

    def make_pair(own_law: bool):
        """One pair's terms for the "history" and "full" rungs: (touching, force on i, torque on i,
        torque on j, new tangential spring, dissipative normal force and tangential force on i,
        the damping and friction book terms [J]), by the linear law written out here or, with
        ``own_law``, by warpdem's ``laws.linear_response`` (dashpots at the estimates vd, the kick
        window, the length-kept spring; only that law returns the book terms)."""

        @wp.func
        def pair(xi: vec, vi: vec, wi: spin, vdi: vec, ri: float, mi: float, xj: vec, vj: vec, wj: spin, vdj: vec,
                 rj: float, mj: float, h: vec, kn: float, kt: float, zn: float, zt: float, mu: float, dt: float):
            d = xi - xj
            rs = ri + rj
            d2 = wp.dot(d, d)
            if d2 >= rs * rs or d2 == 0.0:
                return int(0), vec(), zero_spin(), zero_spin(), vec(), vec(), vec(), float(0.0), float(0.0)
            dist = wp.sqrt(d2)
            nrm = d / dist
            delta = rs - dist
            m_eff = 1.0 / (mi + mj)
            ci = -(ri - 0.5 * delta) * nrm
            cj = (rj - 0.5 * delta) * nrm
            vrel = vi - vj + cross_w(wi, ci) - cross_w(wj, cj)
            ft = vec()
            fn = float(0.0)
            hn = h
            fnd = float(0.0)
            ed = float(0.0)
            ef = float(0.0)
            if wp.static(own_law):
                fn, ft, hn, fnd, ed64, ef64, e_el = laws.linear_response(
                    delta, nrm, vrel, vdi - vdj, h, kn, kt, zn, zt, mu, m_eff, ri * rj / rs, dt)
                ed = float(ed64)
                ef = float(ef64)
            else:
                vn = wp.dot(vrel, nrm)
                vt = vrel - vn * nrm
                fn = wp.max(kn * delta - zn * wp.sqrt(m_eff) * vn, 0.0)
                hn = h - wp.dot(h, nrm) * nrm + vt * dt  # rotate onto the tangent plane, then advance
                ft = -kt * hn - zt * wp.sqrt(m_eff) * vt
                cap = mu * fn
                ftl = wp.length(ft)
                if ftl > cap:
                    ft = ft * (cap / ftl)
                    hn = -ft / kt
            return int(1), fn * nrm + ft, moment(ci, ft), moment(cj, -ft), hn, fnd * nrm, ft, ed, ef

        return pair

    def make_history(ell: bool, records: bool, own_law: bool = False):
        """The "history" rungs: the law written out (``make_pair``) over the CSR list (``rows`` =
        row starts), or with ``ell`` over an ELL copy (``rows`` = counts; slot k of row i at
        k * n + i); with ``records`` the partner's force and torque are stored per slot (no
        atomics) for ``gather_ell``; with ``own_law`` the "law" rung (warpdem's law, ``make_pair``)."""
        pair = make_pair(own_law)

        def history(n: int, rows: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32), x: wp.array(dtype=vec),
                    v: wp.array(dtype=vec), w: wp.array(dtype=spin), vd: wp.array(dtype=vec),
                    rad: wp.array(dtype=wp.float32),
                    inv_m: wp.array(dtype=wp.float32), hist: wp.array(dtype=vec), kn: float, kt: float, zn: float,
                    zt: float, mu: float, dt: float, f: wp.array(dtype=vec), tq: wp.array(dtype=spin),
                    rec_f: wp.array(dtype=vec), rec_t: wp.array(dtype=spin)):
            i = wp.tid()
            if i >= n:
                return
            xi = x[i]
            vi = v[i]
            wi = w[i]
            ri = rad[i]
            mi = inv_m[i]
            fi = vec()
            ti = zero_spin()
            k0 = int(0)
            k1 = int(0)
            if wp.static(ell):
                k1 = rows[i]
            else:
                k0 = rows[i]
                k1 = rows[i + 1]
            for k in range(k0, k1):
                c = k
                if wp.static(ell):
                    c = k * n + i
                j = pj[c]
                touch, fc, t_i, t_j, h, fdn, ftc, ed, ef = pair(
                    xi, vi, wi, vd[i], ri, mi, x[j], v[j], w[j], vd[j], rad[j], inv_m[j], hist[c], kn, kt, zn, zt, mu,
                    dt)
                hist[c] = h
                fi += fc
                ti += t_i
                if wp.static(records):
                    rec_f[c] = -fc
                    rec_t[c] = t_j
                elif touch != 0:
                    wp.atomic_sub(f, j, fc)
                    wp.atomic_add(tq, j, t_j)
            if wp.static(records):
                f[i] = fi
                tq[i] = ti
            else:
                wp.atomic_add(f, i, fi)
                wp.atomic_add(tq, i, ti)

        return history

    def make_full(own_law: bool, books: bool):
        """The "full_ell" rungs: a full list (each pair in both rows) in ELL layout, each row's copy
        of the pair's tangential spring, no atomics and no records: thread i evaluates every pair
        of its row in the pair's canonical orientation (owner first: ``pj`` >= 0 for the pairs i
        owns, -(j + 1) for those j owns), so both copies of the spring see the same operands and
        stay equal, and takes its own side (the owner's force, or its negative and the partner's
        torque). With ``own_law`` warpdem's law; with ``books`` also the dissipative forces fd, fdt
        (own sums) and the owner's dissipated energies (float64), as the energy books need them."""

        response = make_pair(own_law)

        def full(n: int, cnt: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32), x: wp.array(dtype=vec),
                 v: wp.array(dtype=vec), w: wp.array(dtype=spin), vd: wp.array(dtype=vec),
                 rad: wp.array(dtype=wp.float32), inv_m: wp.array(dtype=wp.float32), hist: wp.array(dtype=vec),
                 kn: float, kt: float, zn: float, zt: float, mu: float, dt: float, f: wp.array(dtype=vec),
                 tq: wp.array(dtype=spin), fd: wp.array(dtype=vec), fdt: wp.array(dtype=vec),
                 e_d: wp.array(dtype=wp.float64), e_f: wp.array(dtype=wp.float64)):
            i = wp.tid()
            if i >= n:
                return
            xi = x[i]
            vi = v[i]
            wi = w[i]
            vdi = vd[i]
            ri = rad[i]
            mi = inv_m[i]
            fi = vec()
            ti = zero_spin()
            fdi = vec()
            fti = vec()
            edi = wp.float64(0.0)
            efi = wp.float64(0.0)
            for k in range(cnt[i]):
                c = k * n + i
                code = pj[c]
                j = code
                if code < 0:
                    j = -code - 1
                xa = xi
                va = vi
                wa = wi
                vda = vdi
                ra = ri
                ma = mi
                xb = x[j]
                vb = v[j]
                wb = w[j]
                vdb = vd[j]
                rb = rad[j]
                mb = inv_m[j]
                if code < 0:  # j owns the pair: its orientation
                    xa, xb = xb, xa
                    va, vb = vb, va
                    wa, wb = wb, wa
                    vda, vdb = vdb, vda
                    ra, rb = rb, ra
                    ma, mb = mb, ma
                touch, fc, t_a, t_b, h, fdn, ftc, ed, ef = response(
                    xa, va, wa, vda, ra, ma, xb, vb, wb, vdb, rb, mb, hist[c], kn, kt, zn, zt, mu, dt)
                hist[c] = h
                if code >= 0:
                    fi += fc
                    ti += t_a
                    if wp.static(books):
                        fdi += fdn
                        fti += ftc
                        edi += wp.float64(ed)
                        efi += wp.float64(ef)
                else:
                    fi -= fc
                    ti += t_b
                    if wp.static(books):
                        fdi -= fdn
                        fti -= ftc
            f[i] = fi
            tq[i] = ti
            if wp.static(books):
                fd[i] = fdi
                fdt[i] = fti
                e_d[i] = e_d[i] + edi
                e_f[i] = e_f[i] + efi

        return full

    def gather_ell(n: int, rstart: wp.array(dtype=wp.int32), rslot: wp.array(dtype=wp.int32),
                   rec_f: wp.array(dtype=vec), rec_t: wp.array(dtype=spin), f: wp.array(dtype=vec),
                   tq: wp.array(dtype=spin)):
        i = wp.tid()
        if i >= n:
            return
        sf = vec()
        st = zero_spin()
        for k in range(rstart[i], rstart[i + 1]):
            c = rslot[k]
            sf += rec_f[c]
            st += rec_t[c]
        f[i] = f[i] + sf
        tq[i] = tq[i] + st

    fns = {
        "read": make_read(vec), "read4": make_read(wp.vec4), "normal": normal, "history": make_history(False, False),
        "law": make_history(False, False, True), "history_ell": make_history(True, False),
        "records_ell": make_history(True, True), "gather_ell": gather_ell, "full_ell": make_full(False, False),
        "full_ell_law": make_full(True, False), "full_ell_books": make_full(True, True),
    }
    k = {name: wp.kernel(fn, module="unique") for name, fn in fns.items()}
    _KERNELS[dim] = k
    return k


def timed(fn, device: str, reps: int) -> float:
    """Seconds per call of ``fn``: R calls between syncs, best of 3."""
    fn()
    wp.synchronize_device(device)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


#: warpdem's force pass on the bench packing with one feature of the scene changed (None: as built)
VARIANTS = (
    ("", None),
    (" no damping", {"damping_ratio": 0.0}),
    (" no friction", {"friction": 0.0}),
    (" not periodic", {"periodic": False}),
    (" books per contact", {"books": "contact"}),
    (" gather pass", {"force_pass": "gather"}),
    (" records pass", {"force_pass": "records"}),
    (" sliced list 32", {"list_lanes": 32}),
    (" sliced list 32, records pass", {"list_lanes": 32, "force_pass": "records"}),
    (" full pass", {"force_pass": "full", "list_lanes": 1}),
    (" full pass, sliced list 32", {"force_pass": "full", "list_lanes": 32}),
)


def variant_sim(dim: int, n: int, device: str, track_energy: bool, periodic: bool = True, books: str | None = None,
                force_pass: str | None = None, list_lanes: int = 1, **contact):
    """The bench's packing and scene (``warpdem.bench.build``) with the contact law's keywords
    changed, or without periodic sides (the domain then 1 cm wider on each side), or another
    books mode / force pass / pair-list layout (``Simulation(books=, force_pass=, list_lanes=)``)."""
    import numpy as np

    from warpdem import bench
    from warpdem.engine import LinearContact, Scene, Simulation
    from warpdem.walls import Domain, Plane, Segment

    r = 0.001135
    pos, lo, hi = bench.lattice(dim, n, r)
    law = {"kn": 1e5, "kt": 1e5, "damping_ratio": 0.1, "friction": 0.5, **contact}
    pad = np.zeros(dim) if periodic else np.r_[np.full(dim - 1, 0.01), 0.0]
    per = (periodic,) * (dim - 1) + (False,)
    floor = Segment([lo[0] - 1.0, 0.0], [hi[0] + 1.0, 0.0], name="floor") if dim == 2 else Plane(
        [0, 0, 0], [0, 0, 1], name="floor")
    scene = Scene(dim=dim, radius=np.full(len(pos), r), density=2580.0, contact=LinearContact(**law),
                  domain=Domain(lo=lo - pad, hi=hi + pad, periodic=per), walls=(floor,))
    vel = np.random.default_rng(1).normal(0, 1e-3, pos.shape)
    sim = Simulation(scene, pos, vel, device=device, track_energy=track_energy, books=books, force_pass=force_pass,
                     list_lanes=list_lanes)
    sim.advance(2)
    return sim


def ladder(dim: int, n: int, device: str, reps: int, track_energy: bool, bw: float, variants: bool = True,
           only: tuple[str, ...] = (), capture: dict | None = None) -> list[dict]:
    """The ladder's rows for one (dim, N); ``capture``: a dict that gets each minimal rung's last
    force and torque arrays (numpy copies) under its name (the rungs with their own springs see
    the same calls from the same state, so they must agree: tests/unit/test_force_floor.py)."""
    from warpdem import bench

    n_asked = n
    # (the rungs walk a CSR half list: the scatter pass's, whatever the device's default pass; on CUDA 3D
    # that is the full list, whose slots the rungs would count twice and overrun their springs with)
    sim = bench.build(dim, n, device, "float32", track_energy=track_energy, list_lanes=1, force_pass="scatter")
    sim.advance(2)
    wp.synchronize_device(device)
    n = sim.n
    k = kernels(dim)
    pairs = int(sim.pair_start.numpy()[n])  # (the list's slots: one per pair in a half list)
    assert pairs == sim.n_pairs, (pairs, sim.n_pairs)
    out = wp.zeros(n, dtype=wp.float32, device=device)
    f = wp.zeros(n, dtype=sim.k.vec, device=device)
    tq = wp.zeros(n, dtype=sim.k.spin_t, device=device)
    hist = wp.zeros(max(pairs, 1), dtype=sim.k.vec, device=device)
    s = 4 * dim  # bytes of one position / velocity
    sp = 4 if dim == 2 else 12  # one spin
    per_pair = pairs / n
    rows = []

    def add(name: str, fn, bytes_per_particle: float, note: str) -> None:
        if only and name not in only and not name.startswith("warpdem"):
            return
        t = timed(fn, device, reps)
        if capture is not None and not name.startswith("warpdem"):
            capture[name] = (f.numpy().copy(), tq.numpy().copy())
        rows.append({
            "dim": dim, "n": n, "device": device, "case": name, "us_per_call": 1e6 * t,
            "particle_steps_per_s": n / t, "pairs_per_particle": per_pair,
            "min_bytes_per_particle": bytes_per_particle,
            "bandwidth_fraction": bytes_per_particle * n / t / bw if bw else None, "note": note,
        })

    # minimal traffic per particle: own row start, its pairs' indices, x_i once (the partners' x come
    # from cache in cell order), plus what each kernel writes
    base = 4 + 4 * per_pair + s
    add("read", lambda: wp.launch(k["read"], dim=n, inputs=[n, sim.pair_start, sim.pj, sim.x, out], device=device),
        base + 4, "list walk + partner x gathers, one store per particle")
    if dim == 3:
        x4 = wp.zeros(n, dtype=wp.vec4, device=device)
        add("read4", lambda: wp.launch(k["read4"], dim=n, inputs=[n, sim.pair_start, sim.pj, x4, out],
                                       device=device), base + 4 + 4, "positions padded to vec4 (16-byte loads)")
    add("normal", lambda: (f.zero_(), wp.launch(k["normal"], dim=n, inputs=[n, sim.pair_start, sim.pj, sim.x,
                                                                          sim.rad, 1e5, f], device=device)),
        base + 4 + 2 * s, "linear normal spring, atomics to j (f zeroed each call)")
    b_hist = base + s + sp + 8 + 2 * s * per_pair + 2 * (s + sp)
    law_args = [1e5, 1e5, 0.1, 0.1, 0.5, float(sim.dt), f, tq]
    none_f, none_t = wp.empty(0, dtype=sim.k.vec, device=device), wp.empty(0, dtype=sim.k.spin_t, device=device)
    add("history", lambda: (f.zero_(), tq.zero_(), wp.launch(
        k["history"], dim=n, inputs=[n, sim.pair_start, sim.pj, sim.x, sim.v, sim.w, sim.vd, sim.rad, sim.inv_m,
                                     hist, *law_args, none_f, none_t], device=device)),
        b_hist, "+ tangential history, dashpots, spins, torques")
    # the same list in ELL layout (slot k of row i at k * n + i: a warp's k-th slots are contiguous)
    if not only or {"history_ell", "records_ell"} & set(only):
        starts = sim.pair_start.numpy()[: n + 1].astype(np.int64)
        cnt = np.diff(starts)
        width = int(cnt.max()) if n else 0
        row_of = np.repeat(np.arange(n), cnt)
        ell = (np.arange(starts[-1]) - starts[row_of]) * n + row_of  # the ELL slot of every CSR slot
        pj_e = np.zeros(width * n, dtype=np.int32)
        pj_e[ell] = sim.pj.numpy()[: starts[-1]]
        order = np.lexsort((ell, pj_e[ell]))  # reverse rows: per partner its ELL slots, in slot order
        rslot = ell[order].astype(np.int32)
        rstart = np.searchsorted(pj_e[ell][order], np.arange(n + 1)).astype(np.int32)
        cnt_d = wp.array(cnt.astype(np.int32), device=device)
        pj_d = wp.array(pj_e, device=device)
        hist_e = wp.zeros(max(width * n, 1), dtype=sim.k.vec, device=device)
        rec_f = wp.zeros(max(width * n, 1), dtype=sim.k.vec, device=device)
        rec_t = wp.zeros(max(width * n, 1), dtype=sim.k.spin_t, device=device)
        rs_d, rsl_d = wp.array(rstart, device=device), wp.array(rslot, device=device)
        hist_r = wp.zeros_like(hist_e)  # (each rung its own springs: the same start state)
        ell_in = [n, cnt_d, pj_d, sim.x, sim.v, sim.w, sim.vd, sim.rad, sim.inv_m, hist_e, *law_args]
        rec_in = [n, cnt_d, pj_d, sim.x, sim.v, sim.w, sim.vd, sim.rad, sim.inv_m, hist_r, *law_args]
        add("history_ell", lambda: (f.zero_(), tq.zero_(), wp.launch(
            k["history_ell"], dim=n, inputs=[*ell_in, none_f, none_t], device=device)),
            b_hist, f"the history rung over an ELL copy of the list (width {width})")
        add("records_ell", lambda: (wp.launch(k["records_ell"], dim=n, inputs=[*rec_in, rec_f, rec_t], device=device),
                                    wp.launch(k["gather_ell"], dim=n, inputs=[n, rs_d, rsl_d, rec_f, rec_t, f, tq],
                                              device=device)),
            b_hist + 4 + per_pair * (4 + 2 * (s + sp)),
            "ELL, partner force and torque stored per slot, summed over reverse rows (no atomics)")

    # the full list (each pair in both rows, ownership in the index's sign) in ELL layout
    full_names = {"full_ell", "full_ell_law", "full_ell_books"}
    if not only or full_names & set(only):
        starts = sim.pair_start.numpy()[: n + 1].astype(np.int64)
        cnt = np.diff(starts)
        o = np.repeat(np.arange(n), cnt)
        p = sim.pj.numpy()[: starts[-1]].astype(np.int64)
        row = np.r_[o, p]  # each pair in its owner's row (code j) and in its partner's (code -(o + 1))
        code = np.r_[p, -(o + 1)]
        order = np.lexsort((np.r_[np.arange(len(o)), np.arange(len(o))], row))  # owners' slots first
        row, code = row[order], code[order]
        fcnt = np.bincount(row, minlength=n)
        fwidth = int(fcnt.max()) if n else 0
        fstart = np.r_[0, np.cumsum(fcnt)[:-1]]
        k_of = np.arange(len(row)) - fstart[row]
        pj_f = np.zeros(max(fwidth * n, 1), dtype=np.int32)
        pj_f[k_of * n + row] = code
        fcnt_d = wp.array(fcnt.astype(np.int32), device=device)
        pj_fd = wp.array(pj_f, device=device)
        fd_b = wp.zeros(n, dtype=sim.k.vec, device=device)
        fdt_b = wp.zeros(n, dtype=sim.k.vec, device=device)
        e_d = wp.zeros(n, dtype=wp.float64, device=device)
        e_f = wp.zeros(n, dtype=wp.float64, device=device)
        # per particle: its own row (twice the half row's indices), x_i, v_i, w_i, vd_i, the springs of
        # both copies read and written, f and tq stored (+ fd, fdt, two energies with the books)
        b_full = base + 4 * per_pair + s + sp + 2 * s * 2 * per_pair + 2 * (s + sp)
        for name, note in (("full_ell", "the history rung over a full ELL list (both rows, no atomics, no records)"),
                           ("full_ell_law", "full ELL list, warpdem's law"),
                           ("full_ell_books", "full ELL list, warpdem's law, dissipative forces and energies")):
            hist_f = wp.zeros(max(fwidth * n, 1), dtype=sim.k.vec, device=device)
            full_in = [n, fcnt_d, pj_fd, sim.x, sim.v, sim.w, sim.vd, sim.rad, sim.inv_m, hist_f, *law_args,
                       fd_b, fdt_b, e_d, e_f]
            add(name, lambda name=name, full_in=full_in: wp.launch(k[name], dim=n, inputs=full_in, device=device),
                b_full + (4 * s + 16 if "books" in name else 0),
                f"{note} (width {fwidth})")

    add("law", lambda: (f.zero_(), tq.zero_(), wp.launch(
        k["law"], dim=n, inputs=[n, sim.pair_start, sim.pj, sim.x, sim.v, sim.w, sim.vd, sim.rad, sim.inv_m, hist,
                                 *law_args, none_f, none_t], device=device)),
        b_hist + s, "+ warpdem's law (laws.linear_response: dashpot estimate, window, length-kept history)")
    for label, kw in VARIANTS:
        if kw is not None and not variants or (only and label and label.strip() not in only):
            continue
        if kw is not None and "books" in kw and not track_energy:
            continue
        v = sim if kw is None else variant_sim(dim, n_asked, device, track_energy, **kw)

        def real(v=v):
            v.f.zero_()
            v.tq.zero_()
            v._forces()

        add("warpdem" + label + ("" if track_energy else ", books off"), real, b_hist,
            "Simulation._forces (walls, dashpot estimate" + (", energy books)" if track_energy else ")"))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--dim", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    p.add_argument("--n", type=int, nargs="+", default=[100_000])
    p.add_argument("--reps", type=int, default=20, help="launches between syncs")
    p.add_argument("--no-variants", action="store_true", help="only the bench scene as built")
    p.add_argument("--only", nargs="*", default=[], help="only these rungs / variants (e.g. read 'books per contact')")
    p.add_argument("--json")
    a = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    from warpdem import bench

    bw = bench.copy_bandwidth(a.device, 1 << 26 if a.device == "cpu" else 1 << 28)
    rows = []
    for dim in a.dim:
        for n in a.n:
            for energy in (True, False):
                got = ladder(dim, n, a.device, a.reps, energy, bw, not a.no_variants, tuple(a.only))
                rows += got if energy else [r for r in got if r["case"].startswith("warpdem")]
    print(f"device {a.device}, copy bandwidth {bw / 1e9:.0f} GB/s")
    print(f"{'dim':>3} {'N':>9} {'pairs':>5} {'case':<34} {'us/call':>9} {'steps/s':>9} {'B/part':>7} {'of bw':>6}")
    for r in rows:
        print(f"{r['dim']:>3} {r['n']:>9} {r['pairs_per_particle']:>5.2f} {r['case']:<34} {r['us_per_call']:>9.1f} "
              f"{r['particle_steps_per_s']:>9.2e} "
              f"{r['min_bytes_per_particle']:>7.0f} {100 * r['bandwidth_fraction']:>5.1f}%")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"copy_bandwidth_bytes_per_s": bw, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
