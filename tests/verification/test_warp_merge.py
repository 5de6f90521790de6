"""Issue 8, change 88: the warp hand-over of the packed scatter pass (``Features.warp_merge``, the CUDA default).

A pair's partner terms for a row 1-3 rows on in the same warp go through shared memory into that row's own
record reductions (``kernels.warp_merge2``) instead of by vector reductions of their own. On CUDA the sums are
those of the plain packed pass to float32 rounding (the same terms, added in another order); a lost or doubled
hand-over is off by a contact force. On the CPU (serial rows, no warps) the hand-over is the plain packed pass:
the same run bit for bit, which checks the plumbing (the feature compiles and launches) but not the CUDA path.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.test_packed_acc import (
    _assert_drains_alike,
    _assert_runs_agree,
    _assert_same_sums,
    _run,
    _sampled,
    _silo,
)
from warpdem.bench import build


def _pairs_in_warp(sim) -> float:
    """Share of the half list's pairs whose partner is 1-3 rows on in the owner's warp (what is handed over)."""
    n, lanes = sim.n, sim.features.list_lanes
    start = sim.pair_start.numpy()[: n + 1]
    pj = sim.pj.numpy()
    if lanes == 1:
        i = np.repeat(np.arange(n), np.diff(start))
        j = pj[start[0]: start[n]]
    else:
        cnt = sim.pair_cnt.numpy()[:n]
        i = np.repeat(np.arange(n), cnt)
        k = np.concatenate([np.arange(c) for c in cnt]) if n else np.zeros(0, int)
        j = pj[start[:n][i] + lanes * k]
    gap = j - i
    return float(np.mean((gap >= 1) & (gap <= 3) & (i % 32 + gap < 32))) if gap.size else 0.0


def test_warp_merge_is_the_cuda_default(device, monkeypatch):
    monkeypatch.delenv("WARPDEM_WARP_MERGE", raising=False)
    sim = build(2, 400, device, "float32")
    assert sim.features.warp_merge == (device != "cpu") and sim.packed_acc == (device != "cpu")
    monkeypatch.setenv("WARPDEM_WARP_MERGE", "0")
    assert not build(2, 400, device, "float32").features.warp_merge
    monkeypatch.setenv("WARPDEM_PACKED_ACC", "0")
    monkeypatch.setenv("WARPDEM_WARP_MERGE", "1")
    assert not build(2, 400, device, "float32").features.warp_merge  # (only with the packed records)


@pytest.mark.parametrize("dim, n", [(2, 3000), (3, 600)])
@pytest.mark.parametrize("energy", [True, False])
def test_warp_merge_gives_the_same_sums(device, monkeypatch, dim, n, energy):
    """The bench packing (2D: records of 8 or 4 floats, 3D: 12 or 8) with and without the hand-over: the first
    force pass's sums (CPU: equal; CUDA: to float32 rounding, 1e-5 of the largest), then 300 steps with a
    rebuild every 10 (CPU: bit for bit; CUDA: each run's energy balance closes)."""
    sims = []
    for flag in ("0", "1"):
        monkeypatch.setenv("WARPDEM_PACKED_ACC", "1")
        monkeypatch.setenv("WARPDEM_WARP_MERGE", flag)
        sim = build(dim, n, device, "float32", track_energy=energy, force_pass="scatter", rebuild_every=10)
        assert sim.packed_acc and sim.features.warp_merge == (flag == "1")
        sims.append(sim)
    assert _pairs_in_warp(sims[1]) > 0.2  # (the packing hands over: 2D ~0.5, 3D ~0.35 of the pairs)
    _assert_same_sums(*sims)
    runs = [_sampled(sim, 100) for sim in sims]
    assert runs[0][3][-1]["contacts"] > n  # (the packing touches)
    _assert_runs_agree(*runs, device, energy)


@pytest.mark.parametrize("block", ["128", "256", "96"])
def test_warp_merge_drains_the_silo(device, monkeypatch, block):
    """The change-33 silo (60 discs: one warp's rows past the live count return early, and removals shrink it)
    with the hand-over against without, 3000 steps. The force pass's blocks of 128 threads (the default), 256
    (no slots: the hand-over falls back to the vector reductions) and 96 (3 warps). CPU: bit for bit; CUDA: the
    same discharge to its spread and each run's balance (the tolerance of test_packed_acc.py)."""
    if device == "cpu" and block != "128":
        pytest.skip("the CPU has no thread blocks")
    monkeypatch.setenv("WARPDEM_FORCES_BLOCK_DIM", block)
    monkeypatch.setenv("WARPDEM_WARP_MERGE", "0")
    a = _silo(device, True)
    monkeypatch.setenv("WARPDEM_WARP_MERGE", "1")
    b = _silo(device, True)
    assert b.features.warp_merge and not a.features.warp_merge
    _assert_drains_alike(_run(a), _run(b), device)
