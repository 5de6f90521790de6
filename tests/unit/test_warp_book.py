"""``kernels.warp_book``, the energy books' per-row add (issue 8, change 61): on CUDA the rows of a warp are summed
by a shuffle tree and the warp's first lane adds the sum to its own row's entry; on the CPU each row adds to its
own entry. What must hold on every device: the books' total is the sum of the terms (to float64 rounding of a
32-term sum), every entry belongs to a row below the limit, the result is the same from run to run, and on the CPU
each entry is its row's own term, bit for bit (the per-row books it replaces).

Cases: limits that are and are not multiples of 32 (a warp cut by the live count), blocks of 256, 96 and 64 threads,
rows past the limit that return before the call (as the force pass's and integrate's do), and terms of mixed sign
and magnitude."""

import numpy as np
import pytest
import warp as wp

from warpdem.engine.kernels import WARP_BOOKS, warp_book


@wp.kernel(module="unique", module_options={"enable_backward": False})
def _books(n: int, n_dev: wp.array(dtype=wp.int32), terms: wp.array(dtype=wp.float64),
           book: wp.array(dtype=wp.float64)):
    i = wp.tid()
    lim = wp.min(n, n_dev[0])
    if i >= lim:
        return
    t = terms[i]
    if t > wp.float64(0.0):  # (divergent work before the call: the warp must still meet in warp_book)
        t = t * wp.float64(1.0)
    warp_book(book, i, lim, t)


@pytest.mark.parametrize("limit", [1, 31, 32, 33, 1000, 4096])
@pytest.mark.parametrize("block_dim", [256, 96, 64])
def test_the_books_total_is_the_sum_of_the_terms(device, limit, block_dim):
    rng = np.random.default_rng(limit + block_dim)
    cap = 4096 + 77  # launched over the capacity, as a captured block is: rows >= limit return
    terms = rng.normal(size=cap) * 10.0 ** rng.uniform(-6, 3, cap)
    start = rng.normal(size=cap)  # the books' earlier contents
    out = []
    for _ in range(2):
        book = wp.array(start, dtype=wp.float64, device=device)
        wp.launch(_books, dim=cap, block_dim=block_dim, device=device, inputs=[
            cap, wp.array([limit], dtype=wp.int32, device=device), wp.array(terms, dtype=wp.float64, device=device),
            book])
        out.append(book.numpy())
    got = out[0] - start
    assert np.array_equal(out[0], out[1]), "the same terms must give the same books on every run"
    assert np.all(got[limit:] == 0.0), "rows at and past the limit must not be written"
    # the total: 32 float64 additions per warp (shuffle tree) and one to the entry, each within 2^-53 relative of
    # the partial sums, whose magnitudes are bounded by sum |t| (and the entry's start |s|)
    scale = np.abs(terms[:limit]).sum() + np.abs(start[:limit]).sum()
    assert abs(got.sum() - terms[:limit].sum()) <= 64 * 2.0**-53 * scale + 1e-300
    if wp.get_device(device).is_cpu or not WARP_BOOKS:
        # the CPU (and CUDA with WARPDEM_WARP_BOOKS=0) adds each row's term to its own entry: the per-row books
        assert np.array_equal(out[0][:limit], start[:limit] + terms[:limit])
    else:
        # CUDA: only each warp's first row holds a sum; every warp's sum is its rows' terms
        rows = np.arange(limit)
        first = rows - (rows % 32)  # (blocks of a multiple of 32 threads: warps start at rows 32 k)
        assert np.all(got[:limit][rows % 32 != 0] == 0.0)
        sums = np.bincount(first, weights=terms[:limit])[::32][: (limit + 31) // 32]
        lead = got[:limit][::32]
        w_scale = np.bincount(first, weights=np.abs(terms[:limit]) + np.abs(start[:limit]))[::32][: lead.size]
        assert np.all(np.abs(lead - sums) <= 64 * 2.0**-53 * w_scale + 1e-300)
