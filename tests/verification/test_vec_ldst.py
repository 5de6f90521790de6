"""Issue 8, session 38, change 86: whole-element loads and stores of vec2f, vec4f and vec2d on CUDA.

The engine's CUDA modules carry overloads of Warp's ``load`` and ``array_store`` (``kernels.VEC_LDST``) that move
a vec2f, vec4f or vec2d element by one 64- or 128-bit access instead of one access a component. They must read
and write the very element Warp's own accesses would, also through the strided views the packed accumulator
records are seen by (``Simulation._acc_views``: vec2f fields at byte offsets 0, 8 and 16 of a 32-byte record). A
kernel built with the engine's module options copies such elements, through views of both kinds, and every
value must come back to the bit, with the neighbouring fields untouched (on the CPU the overloads are not
compiled in: the same test checks Warp's own accesses there).
"""

# (no `from __future__ import annotations`: the kernels' annotations name a closure variable, evaluated now)
import numpy as np
import pytest
import warp as wp

from warpdem.engine import kernels


def _copy_kernel(dtype):
    scalar = dtype._wp_scalar_type_

    def copy(src: wp.array(dtype=dtype), dst: wp.array(dtype=dtype), scale: scalar):
        i = wp.tid()
        dst[i] = src[i] * scale  # (a load, arithmetic on the whole vector, a store)

    return wp.kernel(copy, module="unique", module_options=kernels._OPTS)


@pytest.mark.parametrize("dtype", [wp.vec2f, wp.vec4f, wp.vec2d], ids=["vec2f", "vec4f", "vec2d"])
def test_whole_element_copies_are_exact(device, dtype):
    n = 1000
    rng = np.random.default_rng(7)
    npt = np.float64 if dtype is wp.vec2d else np.float32
    a = rng.normal(size=(n, dtype._length_)).astype(npt)
    src = wp.array(a, dtype=dtype, device=device)
    dst = wp.zeros(n, dtype=dtype, device=device)
    wp.launch(_copy_kernel(dtype), dim=n, inputs=[src, dst, 2.0], device=device)
    # x 2 is exact in binary floating point: any element or component out of place shows
    np.testing.assert_array_equal(dst.numpy(), 2.0 * a)


def test_strided_record_views_move_their_fields_only(device):
    """vec2f views at byte offsets 0, 8 and 16 of 32-byte records (f, fd, fdt of the 2D packed layout), copied
    field to field: each field lands where Warp's own accesses put it, and the record's last 8 bytes keep their
    values."""
    n = 257  # (not a multiple of a warp)
    rng = np.random.default_rng(3)
    rec = rng.normal(size=(n, 8)).astype(np.float32)
    acc = wp.array(rec.reshape(2 * n, 4), dtype=wp.vec4f, device=device)

    def view(off: int) -> wp.array:
        return wp.array(ptr=acc.ptr + 4 * off, dtype=wp.vec2f, shape=(n,), strides=(32,), device=device)

    f, fd, fdt = view(0), view(2), view(4)
    k = _copy_kernel(wp.vec2f)
    wp.launch(k, dim=n, inputs=[f, fd, 1.0], device=device)  # fd <- f
    wp.launch(k, dim=n, inputs=[fdt, f, -1.0], device=device)  # f <- -fdt
    out = acc.numpy().reshape(n, 8)
    want = rec.copy()
    want[:, 2:4] = rec[:, 0:2]
    want[:, 0:2] = -rec[:, 4:6]
    np.testing.assert_array_equal(out, want)


def test_the_overloads_are_in_the_cuda_preamble_only():
    """The CUDA modules carry the overloads (unless WARPDEM_VEC_LDST=0); the CPU modules never do."""
    opts = kernels._OPTS["extra_build_options"]
    assert ("VEC_LDST" in opts.extra_cuda_preamble) == kernels.VEC_LDST
    assert "VEC_LDST" not in opts.extra_cpu_preamble
