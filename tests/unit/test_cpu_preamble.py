"""The engine modules' CPU preamble (``warpdem.engine.kernels.CPU_PREAMBLE``): 1D array loads, stores and
atomics without Warp's negative-index wrap. It must address exactly the elements Warp's own indexing does,
strided views included (the packed accumulators' f, fd, fdt, tq are views with a record's stride), on the CPU
and (since session 23, unless WARPDEM_CUDA_NOWRAP=0) on CUDA. Exact comparisons: the probe kernel moves and adds
values exactly representable in float32."""

import os

import numpy as np
import warp as wp

from warpdem.engine import kernels


def _probe(
    src: wp.array(dtype=wp.vec2f),
    idx: wp.array(dtype=wp.int32),
    dst: wp.array(dtype=wp.vec2f),
    acc: wp.array(dtype=wp.float32),
):
    k = wp.tid()
    j = idx[k]
    dst[k] = src[j] * 2.0  # a load through a permutation, a store
    wp.atomic_add(acc, j, 1.0)
    wp.atomic_sub(acc, k, 0.25)


_with = kernels._kernel(_probe, "probe_preamble")
_plain = wp.kernel(_probe, module="unique", module_options={"enable_backward": False})


def _strided(base: wp.array, dtype, n: int, stride_bytes: int, offset_bytes: int = 0) -> wp.array:
    return wp.array(ptr=base.ptr + offset_bytes, dtype=dtype, shape=(n,), strides=(stride_bytes,),
                    device=base.device)


def _run(kernel, device: str, n: int = 37):
    rng = np.random.default_rng(5)
    idx = rng.permutation(n).astype(np.int32)
    vals = rng.integers(-64, 64, size=(n, 2)).astype(np.float32)
    # src: every third vec2 of a buffer (stride 24 B); acc: the second float of each 16 B record (stride 16 B)
    sbase = np.zeros((3 * n, 2), np.float32)
    sbase[::3] = vals
    sbuf = wp.array(sbase, dtype=wp.vec2f, device=device)
    src = _strided(sbuf, wp.vec2f, n, 24)
    abuf = wp.zeros(4 * n, dtype=wp.float32, device=device)
    acc = _strided(abuf, wp.float32, n, 16, offset_bytes=4)
    dst = wp.zeros(n, dtype=wp.vec2f, device=device)
    wp.launch(kernel, dim=n, inputs=[src, wp.array(idx, device=device), dst, acc], device=device)
    return idx, vals, dst.numpy(), abuf.numpy().reshape(n, 4)


def test_the_preamble_is_in_both_builds_unless_turned_off():
    """(CUDA builds drop it with WARPDEM_CUDA_NOWRAP=0; they add the whole-element accesses, change 86, unless
    WARPDEM_VEC_LDST=0)"""
    opts = kernels._OPTS["extra_build_options"]
    assert "warpdem_at" in opts.extra_cpu_preamble
    off = os.environ.get("WARPDEM_CUDA_NOWRAP", "1") == "0"
    vec = kernels._VEC_LDST if kernels.VEC_LDST else ""
    assert opts.extra_cuda_preamble == ("" if off else kernels.CPU_PREAMBLE) + vec


def test_preamble_addresses_what_warp_does(device):
    idx, vals, dst, acc = _run(_with, device)
    np.testing.assert_array_equal(dst, 2.0 * vals[idx])
    # every slot gets +1 once (idx is a permutation) and -0.25 once; the other floats of each record untouched
    np.testing.assert_array_equal(acc[:, 1], np.full(len(idx), 0.75, np.float32))
    np.testing.assert_array_equal(acc[:, [0, 2, 3]], 0.0)
    # and bit for bit what Warp's own indexing gives
    for a, b in zip(_run(_plain, device)[2:], (dst, acc), strict=True):
        np.testing.assert_array_equal(a, b)
