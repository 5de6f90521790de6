"""The lane ops of change 102 (:mod:`warpdem.engine.lanes`) are Warp's scalar float32 ops, lane by lane.

Each op is compared to the bit with numpy's float32 arithmetic (IEEE: +, -, *, /, sqrt are correctly
rounded, so any difference is a wrong op), NaN lanes included (Warp's min and max return the non-NaN
operand), and the records' gather-and-transpose to numpy's fancy indexing. On the CPU the ops are clang
vector instructions, on CUDA loops over the lanes: the same answers from the same source."""


import numpy as np


def test_lane_ops_are_the_scalar_ops(device):
    import warp as wp

    from warpdem.engine import lanes as L

    lt = L.lane_t
    ops = 13

    @wp.kernel(module="unique")
    def k(a: wp.array(dtype=lt), b: wp.array(dtype=lt), m: wp.array(dtype=lt), out: wp.array(dtype=lt),
          rec: wp.array(dtype=lt), idx: wp.array(dtype=L.lane_i), g: wp.array(dtype=lt),
          acc: wp.array(dtype=L.lane_d)):
        i = wp.tid()
        x = a[i]
        y = b[i]
        o = i * 13
        out[o + 0] = L.ladd(x, y)
        out[o + 1] = L.lsub(x, y)
        out[o + 2] = L.lmul(x, y)
        out[o + 3] = L.ldiv(x, y)
        out[o + 4] = L.lneg(x)
        out[o + 5] = L.lsqrt(L.labs(x))
        out[o + 6] = L.labs(x)
        out[o + 7] = L.lmin(x, y)
        out[o + 8] = L.lmax(x, y)
        out[o + 9] = L.llt(x, y)
        out[o + 10] = L.lle(x, y)
        out[o + 11] = L.lne(x, y)
        out[o + 12] = L.lsel(m[i], x, y)
        acc[i] = L.lacc64(acc[i], x)
        rows = L.gather8(rec, idx[i])
        for q in range(8):
            g[i * 8 + q] = rows[q]

    rng = np.random.default_rng(0)
    n = 64
    a = rng.normal(size=(n, 8)).astype(np.float32)
    b = rng.normal(size=(n, 8)).astype(np.float32)
    b[:, 0] = a[:, 0]  # ties
    b[:, 1] = -a[:, 1]
    a[0, 1] = np.nan
    b[1, 2] = np.nan
    a[2, 3] = b[2, 3] = np.nan
    b[3, 4] = 0.0  # a division by zero
    mask = (rng.random((n, 8)) < 0.5).astype(np.float32)
    rec = rng.normal(size=(100, 8)).astype(np.float32)
    idx = rng.integers(0, 100, (n, 8)).astype(np.int32)
    out = wp.zeros(n * ops, dtype=lt, device=device)
    got = wp.zeros(n * 8, dtype=lt, device=device)
    acc0 = rng.normal(size=(n, 8)) * 1e3
    acc = wp.array(acc0, dtype=L.lane_d, device=device)
    wp.launch(k, dim=n, inputs=[wp.array(a, dtype=lt, device=device), wp.array(b, dtype=lt, device=device),
                                wp.array(mask, dtype=lt, device=device), out, wp.array(rec, dtype=lt, device=device),
                                wp.array(idx, dtype=L.lane_i, device=device), got, acc], device=device)
    o = out.numpy().reshape(n, ops, 8)

    def wmin(p, q):
        return np.where(p <= q, p, np.where(q == q, q, p))

    def wmax(p, q):
        return np.where(p >= q, p, np.where(q == q, q, p))

    with np.errstate(all="ignore"):
        want = [a + b, a - b, a * b, a / b, -a, np.sqrt(np.abs(a)), np.abs(a), wmin(a, b), wmax(a, b),
                (a < b).astype(np.float32), (a <= b).astype(np.float32), (a != b).astype(np.float32),
                np.where(mask != 0, a, b)]
    names = ["add", "sub", "mul", "div", "neg", "sqrt", "abs", "min", "max", "lt", "le", "ne", "sel"]
    for q, (name, w) in enumerate(zip(names, want, strict=True)):
        np.testing.assert_array_equal(o[:, q], w.astype(np.float32), err_msg=name)
    assert np.isnan(o[:, 3]).sum() == 1 + 1 + 1 and np.isinf(o[3, 3, 4])  # (the NaN lanes and 1/0 were there)
    np.testing.assert_array_equal(got.numpy().reshape(n, 8, 8), np.transpose(rec[idx], (0, 2, 1)))
    np.testing.assert_array_equal(acc.numpy(), acc0 + a.astype(np.float64))  # (float64 sums of exact conversions)


def test_lany_is_any_lane_set(device):
    """lany (change 103: the pass skips a slice's k-th contacts where no lane needs the law): 1 where any lane of
    the mask is non-zero (-0.0 counts as unset, NaN as set: the mask ops give only 0 and 1), else 0."""
    import warp as wp

    from warpdem.engine import lanes as L

    @wp.kernel(module="unique")
    def k(m: wp.array(dtype=L.lane_t), out: wp.array(dtype=wp.int32)):
        i = wp.tid()
        out[i] = L.lany(m[i])

    masks = np.zeros((11, 8), np.float32)
    for lane in range(8):
        masks[lane, lane] = 1.0  # one lane set, in each position
    masks[8, 3] = -0.0
    masks[9, 5] = np.nan
    masks[10] = 1.0
    out = wp.zeros(len(masks), dtype=wp.int32, device=device)
    wp.launch(k, dim=len(masks), inputs=[wp.array(masks, dtype=L.lane_t, device=device), out], device=device)
    np.testing.assert_array_equal(out.numpy(), [1] * 8 + [0, 1, 1])
