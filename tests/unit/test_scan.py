"""The allocation-free prefix sum of the speculative rebuild's list scans (warpdem.engine.scan).

Integer sums have no rounding: the result must equal numpy's cumulative sum exactly, at lengths that take
one, two and three levels of tile totals, with a partial last tile, and in place. On CUDA the scan must also
be capturable inside a conditional node's body, which is why it exists (``wp.utils.array_scan`` is refused
there); the captured scan runs only when its flag is set.
"""

from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.parametrize("m", [1, 7, 1024, 1025, 5000, 1024 * 1024 + 3])
def test_exclusive_scan_is_numpys(device, m):
    import warp as wp

    from warpdem.engine import scan

    rng = np.random.default_rng(m)
    a = rng.integers(0, 40, m).astype(np.int32)
    ref = np.concatenate([[0], np.cumsum(a)[:-1]]).astype(np.int32)
    sums = scan.scratch(m, [], device)
    assert len(sums) == len(scan.levels(m)) and sums[-1].shape[0] == 1
    out = wp.zeros(m, dtype=wp.int32, device=device)
    src = wp.array(a, dtype=wp.int32, device=device)
    scan.exclusive_scan(src, out, sums, device)
    np.testing.assert_array_equal(out.numpy(), ref)
    scan.exclusive_scan(src, src, sums, device)  # in place
    np.testing.assert_array_equal(src.numpy(), ref)
    assert scan.scratch(m, sums, device) is sums  # long enough: kept, nothing new


def test_levels():
    from warpdem.engine.scan import TILE, levels

    assert levels(TILE) == [1]
    assert levels(TILE + 1) == [2, 1]
    assert levels(TILE * TILE + 1) == [TILE + 1, 2, 1]


def test_exclusive_scan_captures_in_a_conditional_body(device):
    import warp as wp

    from warpdem.engine import scan

    if not wp.get_device(device).is_cuda:
        pytest.skip("conditional graph nodes are CUDA's")
    m = 300_000
    a = np.arange(m, dtype=np.int32) % 13
    ref = np.concatenate([[0], np.cumsum(a)[:-1]]).astype(np.int32)
    src = wp.array(a, dtype=wp.int32, device=device)
    out = wp.zeros(m, dtype=wp.int32, device=device)
    flag = wp.zeros(1, dtype=wp.int32, device=device)
    sums = scan.scratch(m, [], device)
    wp.load_module(scan, device=device, block_dim=scan.BLOCK)
    with wp.ScopedCapture(device=device, force_module_load=False) as capture:
        wp.capture_if(flag, on_true=lambda: scan.exclusive_scan(src, out, sums, device))
    wp.capture_launch(capture.graph)  # flag 0: nothing runs
    assert not out.numpy().any()
    flag.fill_(1)
    wp.capture_launch(capture.graph)
    np.testing.assert_array_equal(out.numpy(), ref)
