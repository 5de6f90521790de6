"""The lead of change 102 (issue 8), measured: eight contacts at once in 256-bit vectors on the CPU.

Over the bench's packing (``warpdem bench``'s lattice) on an 8-lane sliced list, a minimal linear law with
tangential history, Coulomb cap, dashpots, spins and torques (force_floor's "history" rung, the dashpots at v)
is run three ways, then warpdem's own passes:

  scalar          one row a thread, the law per contact (branches: a separated pair costs little)
  lanes, fields   a slice of 8 rows a thread, its k-th contacts together in vectors of 8 float32
                  (warpdem.engine.lanes' native ops, branch-free by selects), each lane's particle state
                  loaded field by field (scalar loads and inserts)
  lanes, records  the same with each particle's state in one record of 8 floats, 8 records loaded and
                  transposed in registers (lanes.gather8)
  warpdem scatter / warpdem lanes   the real force passes (books off), force_pass "scatter" on the same
                  list and force_pass "lanes" (the pairs, the records' pack and the walls)

Each is timed over R calls (best of 3). The three minimal rungs see the same state and springs, so their
forces must agree to float32 rounding (printed). Run:

    python tools/lanes_probe.py --n 12000 100000 --json probe.json
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from warpdem.engine import lanes as L  # noqa: E402


@wp.func
def max0(a: L.lane_t):
    return L.lmax(a, L.lane_t())


@wp.func
def law8(xix: L.lane_t, xiy: L.lane_t, vix: L.lane_t, viy: L.lane_t, wi: L.lane_t, ri: L.lane_t, mi: L.lane_t,
           xjx: L.lane_t, xjy: L.lane_t, vjx: L.lane_t, vjy: L.lane_t, wj: L.lane_t, rj: L.lane_t, mj: L.lane_t,
           hx: L.lane_t, hy: L.lane_t, kn: float, kt: float, zn: float, zt: float, mu: float, dt: float):
    one = L.lane_t(1.0)
    zero = L.lane_t()
    half = L.lane_t(0.5)
    dx = L.lsub(xix, xjx)
    dy = L.lsub(xiy, xjy)
    rs = L.ladd(ri, rj)
    d2 = L.ladd(L.lmul(dx, dx), L.lmul(dy, dy))
    touch = L.lmul(L.llt(d2, L.lmul(rs, rs)), L.llt(zero, d2))
    dist = L.lsqrt(L.lsel(touch, d2, one))
    inv = L.ldiv(one, dist)
    nx = L.lmul(dx, inv)
    ny = L.lmul(dy, inv)
    delta = L.lsub(rs, dist)
    sm = L.lsqrt(L.ldiv(one, L.ladd(mi, mj)))
    ai = L.lsub(ri, L.lmul(half, delta))
    aj = L.lsub(rj, L.lmul(half, delta))
    cix = L.lsub(zero, L.lmul(ai, nx))
    ciy = L.lsub(zero, L.lmul(ai, ny))
    cjx = L.lmul(aj, nx)
    cjy = L.lmul(aj, ny)
    vrx = L.ladd(L.lsub(L.lsub(vix, vjx), L.lmul(wi, ciy)), L.lmul(wj, cjy))
    vry = L.lsub(L.ladd(L.lsub(viy, vjy), L.lmul(wi, cix)), L.lmul(wj, cjx))
    vn = L.ladd(L.lmul(vrx, nx), L.lmul(vry, ny))
    vtx = L.lsub(vrx, L.lmul(vn, nx))
    vty = L.lsub(vry, L.lmul(vn, ny))
    fn = max0(L.lsub(L.lmul(L.lane_t(kn), delta), L.lmul(L.lane_t(zn), L.lmul(sm, vn))))
    hn = L.ladd(L.lmul(hx, nx), L.lmul(hy, ny))
    hnx = L.ladd(L.lsub(hx, L.lmul(hn, nx)), L.lmul(L.lane_t(dt), vtx))
    hny = L.ladd(L.lsub(hy, L.lmul(hn, ny)), L.lmul(L.lane_t(dt), vty))
    ftx = L.lsub(L.lmul(L.lane_t(-kt), hnx), L.lmul(L.lane_t(zt), L.lmul(sm, vtx)))
    fty = L.lsub(L.lmul(L.lane_t(-kt), hny), L.lmul(L.lane_t(zt), L.lmul(sm, vty)))
    cap = L.lmul(L.lane_t(mu), fn)
    ftl2 = L.ladd(L.lmul(ftx, ftx), L.lmul(fty, fty))
    slip = L.llt(L.lmul(cap, cap), ftl2)
    sc = L.lsel(slip, L.ldiv(cap, L.lsqrt(L.lsel(slip, ftl2, one))), one)
    ftx = L.lmul(ftx, sc)
    fty = L.lmul(fty, sc)
    hnx = L.lsel(slip, L.lmul(L.lane_t(-1.0 / kt), ftx), hnx)
    hny = L.lsel(slip, L.lmul(L.lane_t(-1.0 / kt), fty), hny)
    fx = L.lmul(touch, L.ladd(L.lmul(fn, nx), ftx))
    fy = L.lmul(touch, L.ladd(L.lmul(fn, ny), fty))
    ti = L.lmul(touch, L.lsub(L.lmul(cix, fty), L.lmul(ciy, ftx)))
    tj = L.lmul(touch, L.lsub(L.lmul(cjy, ftx), L.lmul(cjx, fty)))
    return fx, fy, ti, tj, L.lmul(touch, hnx), L.lmul(touch, hny)


@wp.func
def scatter8(k: int, s: int, ci: L.lane_i, jj: L.lane_i, fx: L.lane_t, fy: L.lane_t, tj: L.lane_t, gx: L.lane_t,
             gy: L.lane_t, hist: wp.array(dtype=wp.vec2), f: wp.array(dtype=wp.vec2), tq: wp.array(dtype=float)):
    """The k-th contacts' partner terms and springs, lane by lane (two lanes may share a partner)."""
    for l in range(8):
        if k < ci[l]:
            hist[s + l] = wp.vec2(gx[l], gy[l])
            j = jj[l]
            f[j] = f[j] - wp.vec2(fx[l], fy[l])
            tq[j] = tq[j] + tj[l]


@wp.func
def add_rows(i0: int, n: int, sfx: L.lane_t, sfy: L.lane_t, sti: L.lane_t, f: wp.array(dtype=wp.vec2),
             tq: wp.array(dtype=float)):
    """The 8 rows' own sums, once a row."""
    for l in range(8):
        i = i0 + l
        if i < n:
            f[i] = f[i] + wp.vec2(sfx[l], sfy[l])
            tq[i] = tq[i] + sti[l]


@wp.kernel
def lanes_fields(n: int, start: wp.array(dtype=wp.int32), cnt: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32),
               x: wp.array(dtype=wp.vec2), v: wp.array(dtype=wp.vec2), w: wp.array(dtype=float),
               rad: wp.array(dtype=float), inv_m: wp.array(dtype=float), hist: wp.array(dtype=wp.vec2),
               kn: float, kt: float, zn: float,
               zt: float, mu: float, dt: float, f: wp.array(dtype=wp.vec2), tq: wp.array(dtype=float)):
    g = wp.tid()
    i0 = g * 8
    xix = L.lane_t()
    xiy = L.lane_t()
    vix = L.lane_t()
    viy = L.lane_t()
    wi = L.lane_t()
    ri = L.lane_t()
    mi = L.lane_t()
    ci = L.lane_i()
    width = int(0)
    for l in range(8):
        i = wp.min(i0 + l, n - 1)
        a = x[i]
        xix[l] = a[0]
        xiy[l] = a[1]
        a = v[i]
        vix[l] = a[0]
        viy[l] = a[1]
        wi[l] = w[i]
        ri[l] = rad[i]
        mi[l] = inv_m[i]
        c = int(0)
        if i0 + l < n:
            c = cnt[i]
        ci[l] = c
        width = wp.max(width, c)
    s0 = start[i0]
    sfx = L.lane_t()
    sfy = L.lane_t()
    sti = L.lane_t()
    for k in range(width):
        s = s0 + 8 * k
        xjx = L.lane_t()
        xjy = L.lane_t()
        vjx = L.lane_t()
        vjy = L.lane_t()
        wj = L.lane_t()
        rj = L.lane_t()
        mj = L.lane_t()
        hx = L.lane_t()
        hy = L.lane_t()
        jj = L.lane_i()
        for l in range(8):
            j = wp.min(i0 + l, n - 1)
            if k < ci[l]:
                j = pj[s + l]
            jj[l] = j
            a = x[j]
            xjx[l] = a[0]
            xjy[l] = a[1]
            a = v[j]
            vjx[l] = a[0]
            vjy[l] = a[1]
            wj[l] = w[j]
            rj[l] = rad[j]
            mj[l] = inv_m[j]
            h = hist[s + l]
            hx[l] = h[0]
            hy[l] = h[1]
        fx, fy, ti, tj, gx, gy = law8(xix, xiy, vix, viy, wi, ri, mi, xjx, xjy, vjx, vjy, wj, rj, mj, hx, hy,
                                        kn, kt, zn, zt, mu, dt)
        sfx = L.ladd(sfx, fx)
        sfy = L.ladd(sfy, fy)
        sti = L.ladd(sti, ti)
        scatter8(k, s, ci, jj, fx, fy, tj, gx, gy, hist, f, tq)
    add_rows(i0, n, sfx, sfy, sti, f, tq)


@wp.kernel
def lanes_records(n: int, start: wp.array(dtype=wp.int32), cnt: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32),
              rec: wp.array(dtype=L.lane_t), hist: wp.array(dtype=wp.vec2), kn: float, kt: float, zn: float,
              zt: float, mu: float, dt: float, f: wp.array(dtype=wp.vec2), tq: wp.array(dtype=float)):
    g = wp.tid()
    i0 = g * 8
    ii = L.lane_i()
    ci = L.lane_i()
    width = int(0)
    for l in range(8):
        i = wp.min(i0 + l, n - 1)
        ii[l] = i
        c = int(0)
        if i0 + l < n:
            c = cnt[i]
        ci[l] = c
        width = wp.max(width, c)
    A = L.gather8(rec, ii)
    s0 = start[i0]
    sfx = L.lane_t()
    sfy = L.lane_t()
    sti = L.lane_t()
    for k in range(width):
        s = s0 + 8 * k
        jj = L.lane_i()
        hx = L.lane_t()
        hy = L.lane_t()
        for l in range(8):
            j = ii[l]
            if k < ci[l]:
                j = pj[s + l]
            jj[l] = j
            h = hist[s + l]
            hx[l] = h[0]
            hy[l] = h[1]
        B = L.gather8(rec, jj)
        fx, fy, ti, tj, gx, gy = law8(A[0], A[1], A[2], A[3], A[4], A[5], A[6], B[0], B[1], B[2], B[3], B[4], B[5],
                                        B[6], hx, hy, kn, kt, zn, zt, mu, dt)
        sfx = L.ladd(sfx, fx)
        sfy = L.ladd(sfy, fy)
        sti = L.ladd(sti, ti)
        scatter8(k, s, ci, jj, fx, fy, tj, gx, gy, hist, f, tq)
    add_rows(i0, n, sfx, sfy, sti, f, tq)

@wp.func
def pair_s(xi: wp.vec2, vi: wp.vec2, wi: float, ri: float, mi: float, xj: wp.vec2, vj: wp.vec2, wj: float, rj: float,
           mj: float, h: wp.vec2, kn: float, kt: float, zn: float, zt: float, mu: float, dt: float):
    d = xi - xj
    rs = ri + rj
    d2 = wp.dot(d, d)
    if d2 >= rs * rs or d2 == 0.0:
        return int(0), wp.vec2(), float(0.0), float(0.0), wp.vec2()
    dist = wp.sqrt(d2)
    nrm = d * (1.0 / dist)
    delta = rs - dist
    sm = wp.sqrt(1.0 / (mi + mj))
    ci = -(ri - 0.5 * delta) * nrm
    cj = (rj - 0.5 * delta) * nrm
    vrel = vi - vj + wp.vec2(-wi * ci[1], wi * ci[0]) - wp.vec2(-wj * cj[1], wj * cj[0])
    vn = wp.dot(vrel, nrm)
    vt = vrel - vn * nrm
    fn = wp.max(kn * delta - zn * (sm * vn), 0.0)
    hn = h - wp.dot(h, nrm) * nrm + dt * vt
    ft = -kt * hn - zt * (sm * vt)
    cap = mu * fn
    ftl2 = wp.dot(ft, ft)
    if cap * cap < ftl2:
        ft = ft * (cap / wp.sqrt(ftl2))
        hn = (-1.0 / kt) * ft
    return int(1), fn * nrm + ft, ci[0] * ft[1] - ci[1] * ft[0], cj[1] * ft[0] - cj[0] * ft[1], hn


@wp.kernel
def scalar_sell(n: int, start: wp.array(dtype=wp.int32), cnt: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32),
               x: wp.array(dtype=wp.vec2), v: wp.array(dtype=wp.vec2), w: wp.array(dtype=float),
               rad: wp.array(dtype=float), inv_m: wp.array(dtype=float), hist: wp.array(dtype=wp.vec2),
               kn: float, kt: float, zn: float,
               zt: float, mu: float, dt: float, f: wp.array(dtype=wp.vec2), tq: wp.array(dtype=float)):
    i = wp.tid()
    xi = x[i]
    vi = v[i]
    wi = w[i]
    ri = rad[i]
    mi = inv_m[i]
    fi = wp.vec2()
    ti = float(0.0)
    s = start[i]
    for k in range(cnt[i]):
        c = s + 8 * k
        j = pj[c]
        touch, fc, t_i, t_j, h = pair_s(xi, vi, wi, ri, mi, x[j], v[j], w[j], rad[j], inv_m[j], hist[c], kn, kt, zn, zt,
                                        mu, dt)
        hist[c] = h
        if touch != 0:
            fi += fc
            ti += t_i
            f[j] = f[j] - fc
            tq[j] = tq[j] + t_j
    f[i] = f[i] + fi
    tq[i] = tq[i] + ti


def probe(n: int, reps: int) -> list[dict]:
    from force_floor import timed

    from warpdem import bench

    dev = "cpu"
    sim = bench.build(2, n, dev, "float32", track_energy=False, list_lanes=8, force_pass="scatter")
    sim.advance(2)
    n = sim.n
    rec = np.zeros((n, 8), np.float32)
    rec[:, 0:2] = sim.x.numpy()
    rec[:, 2:4] = sim.v.numpy()
    rec[:, 4] = sim.w.numpy()
    rec[:, 5] = sim.rad.numpy()[:n]
    rec[:, 6] = sim.inv_m.numpy()[:n]
    rec_d = wp.array(rec, dtype=L.lane_t, device=dev)
    f = wp.zeros(n, dtype=wp.vec2, device=dev)
    tq = wp.zeros(n, dtype=float, device=dev)
    law = [1e5, 1e5, 0.1, 0.1, 0.5, float(sim.dt)]
    h0 = np.random.default_rng(3).normal(0, 1e-7, (sim.pj.shape[0], 2)).astype(np.float32)
    base = [n, sim.pair_start, sim.pair_cnt, sim.pj]
    state = [sim.x, sim.v, sim.w, sim.rad, sim.inv_m]
    cases = {
        "scalar": (scalar_sell, n, state),
        "lanes, fields": (lanes_fields, (n + 7) // 8, state),
        "lanes, records": (lanes_records, (n + 7) // 8, [rec_d]),
    }
    rows, first = [], {}
    for name, (kern, dim, st) in cases.items():
        hist = wp.array(h0, dtype=wp.vec2, device=dev)

        def call(kern=kern, dim=dim, st=st, hist=hist):
            f.zero_()
            tq.zero_()
            wp.launch(kern, dim=dim, inputs=[*base, *st, hist, *law, f, tq], device=dev)

        call()
        first[name] = (f.numpy().copy(), tq.numpy().copy())
        t = timed(call, dev, reps)
        rows.append({"n": n, "case": name, "us_per_call": 1e6 * t, "ns_per_pair": 1e9 * t / sim.n_pairs,
                     "pairs": sim.n_pairs})
    ref = first["scalar"]
    for row in rows:
        got = first[row["case"]]
        row["max_df_over_max_f"] = float(np.abs(got[0] - ref[0]).max() / np.abs(ref[0]).max())
    for fp in ("scatter", "lanes"):
        s = bench.build(2, n, dev, "float32", track_energy=False, list_lanes=None if fp == "lanes" else 8,
                        force_pass=fp)
        s.advance(2)
        t = timed(s._forces, dev, reps)
        rows.append({"n": n, "case": f"warpdem {fp}", "us_per_call": 1e6 * t, "ns_per_pair": 1e9 * t / s.n_pairs,
                     "pairs": s.n_pairs, "max_df_over_max_f": None})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, nargs="+", default=[12000])
    p.add_argument("--reps", type=int, default=30)
    p.add_argument("--json", metavar="FILE")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    rows = []
    print(f"{'n':>8} {'case':>18} {'us/call':>9} {'ns/pair':>8} {'max|df|/max|f|':>15}")
    for n in a.n:
        for r in probe(n, a.reps):
            rows.append(r)
            d = "" if r["max_df_over_max_f"] is None else f"{r['max_df_over_max_f']:.1e}"
            print(f"{r['n']:>8} {r['case']:>18} {r['us_per_call']:>9.1f} {r['ns_per_pair']:>8.2f} {d:>15}", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"device": "cpu", "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
