"""Issue 8, change 101: the plain force pass's CUDA register cap picked from the rows and the SM count
(``WARPDEM_WAVE_FIT=1``, opt-in until it has run on a GPU; docs/performance.md, "Session 46").

A pass of w waves (rows over the blocks all SMs hold at once) costs ceil(w) full waves; the capped pass holds
more blocks an SM (80 registers: 6 blocks of 128 against 123 registers' 4), so fewer waves, at ``spill`` times
the cost per row. The rule picks the cap only where that is cheaper."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from warpdem.engine import kernels
from warpdem.engine.kernels import blocks_per_sm, wave_fit_cap
from warpdem.engine.simulation import _wave_fit


def test_blocks_an_sm_by_the_register_file():
    """sm_90: 64 K registers an SM, allocated 256 a warp, at most 64 warps. 123 registers: 128 x 32 = 4,096 a warp,
    16 warps, 4 blocks of 128; 80: 2,560 a warp, 25 warps, 6 whole blocks; 32: 64 warps (the warp limit), 16."""
    assert blocks_per_sm(123) == 4
    assert blocks_per_sm(80) == 6
    assert blocks_per_sm(96) == 5
    assert blocks_per_sm(32) == 16
    assert blocks_per_sm(123, block=256) == 2


@pytest.mark.parametrize("rows, sms, cap", [
    (100_000, 132, 80),  # 782 blocks: 1.48 waves of 528 against 0.99 of 792 (H100 SXM, H200)
    (200_000, 132, 0),  # 2.96 against 1.97: 3 waves against 2 x 1.5 x 1.06 = 3.18
    (1_000_000, 132, 0),  # 14.8 against 9.87: 15 against 15.9
    (10_000_000, 132, 0),
    (50_000, 132, 0),  # one wave either way: the cap only costs
    (12_000, 132, 0),  # the seed hopper
    (100_000, 114, 0),  # H100 PCIe: 1.30 waves against 1.14, two either way
    (0, 132, 0),
])
def test_the_cap_where_it_saves_a_wave(rows, sms, cap):
    assert wave_fit_cap(rows, sms) == cap


@given(rows=st.integers(1, 20_000_000), sms=st.integers(1, 200))
def test_the_cap_is_picked_only_with_fewer_waves(rows, sms):
    """The capped pass costs 1.5 x 1.06 a wave more than the default's: picked only where it runs in fewer waves,
    and then with ceil(w_cap) x 1.59 < ceil(w_default)."""
    blocks = -(-rows // kernels.FORCES_BLOCK)
    w_def = math.ceil(blocks / (4 * sms))
    w_cap = math.ceil(blocks / (6 * sms))
    assume(abs(w_cap * 1.5 * kernels.WAVE_FIT_SPILL - w_def) > 1e-6)  # (an exact tie is decided by rounding)
    picked = wave_fit_cap(rows, sms) == kernels.WAVE_FIT_CAP
    assert picked == (w_cap * 1.5 * kernels.WAVE_FIT_SPILL < w_def)


_CUDA = SimpleNamespace(is_cuda=True, sm_count=132)
_CPU = SimpleNamespace(is_cuda=False, sm_count=0)


def test_asked_for_only_and_only_the_pass_it_was_worked_out_for(monkeypatch):
    """Off unless WARPDEM_WAVE_FIT=1; then only on CUDA for the 2D packed scatter pass with the books, in blocks of
    128, without the packed state (whose cap is its own)."""
    args = (2, 100_000, 8, True, "scatter")
    monkeypatch.delenv("WARPDEM_WAVE_FIT", raising=False)
    assert _wave_fit(_CUDA, *args) == 0
    monkeypatch.setenv("WARPDEM_WAVE_FIT", "1")
    assert _wave_fit(_CUDA, *args) == 80
    assert _wave_fit(_CPU, *args) == 0
    assert _wave_fit(_CUDA, 3, 100_000, 12, True, "scatter") == 0
    assert _wave_fit(_CUDA, 2, 100_000, 0, True, "scatter") == 0  # (separate accumulators: other registers)
    assert _wave_fit(_CUDA, 2, 100_000, 8, False, "scatter") == 0  # (books off: 80 registers already)
    assert _wave_fit(_CUDA, 2, 100_000, 8, True, "full") == 0
    monkeypatch.setenv("WARPDEM_FORCES_BLOCK_DIM", "256")
    assert _wave_fit(_CUDA, *args) == 0
    monkeypatch.delenv("WARPDEM_FORCES_BLOCK_DIM")
    monkeypatch.setenv("WARPDEM_PACKED_STATE", "1")
    assert _wave_fit(_CUDA, *args) == 0


def test_the_cap_is_no_part_of_a_checkpoint_fingerprint():
    """A register cap changes no arithmetic: a checkpoint restores across it."""
    from warpdem.engine.checkpoint import _LAYOUT_FEATURES

    assert "forces_cap" in _LAYOUT_FEATURES
