"""Issue 8, change 89: the packed particle state (``Features.packed_state``, asked for by WARPDEM_PACKED_STATE=1;
2D float32). x, rad and inv_m (and their rebuild buffers) are strided views of one 16-byte record a particle,
[x.x, x.y, r, 1/m], and with damping v and the dashpot estimate vd of another, [v, v~]; the force pass reads
each record whole (``kernels.load_xr``: one 128-bit load on CUDA). The values
are the same floats in another place, so every run is the same bit for bit on the CPU and the force pass's sums
the same to float32 rounding on CUDA (where float atomics add in any order)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.test_packed_acc import (
    _assert_drains_alike,
    _assert_restart_continues,
    _assert_same_sums,
    _run,
    _silo,
)
from warpdem.bench import build, device_bytes


def test_packed_state_is_asked_for(device, monkeypatch):
    monkeypatch.delenv("WARPDEM_PACKED_STATE", raising=False)
    assert not build(2, 300, device, "float32").features.packed_state
    monkeypatch.setenv("WARPDEM_PACKED_STATE", "1")
    sim = build(2, 300, device, "float32")
    assert sim.features.packed_state and not sim.x.is_contiguous
    assert sim.x.ptr == sim._xs.ptr and sim.rad.ptr == sim._xs.ptr + 8 and sim.inv_m.ptr == sim._xs.ptr + 12
    assert sim.features.damping and sim.v.ptr == sim._vs.ptr and sim.vd.ptr == sim._vs.ptr + 8  # ([v, v~])
    rec = sim._xs.numpy()[: sim.n]
    np.testing.assert_array_equal(rec[:, :2], sim.positions())
    np.testing.assert_array_equal(rec[:, 2], sim.rad.numpy()[: sim.n])
    monkeypatch.setenv("WARPDEM_PACKED_STATE", "0")
    assert device_bytes(sim) == device_bytes(build(2, 300, device, "float32"))  # (the same bytes, in other places)
    monkeypatch.setenv("WARPDEM_PACKED_STATE", "1")
    assert not build(3, 300, device, "float32").features.packed_state  # (2D float32 only)
    assert not build(2, 300, device, "float64").features.packed_state


def test_packed_state_drains_the_silo_as_before(device, monkeypatch):
    """The change-33 silo (rebuilds reorder the records, removals cut radii) for 3000 steps, with the packed state
    against without: bit for bit on the CPU; on CUDA the same discharge to its spread and each run's balance (the
    tolerance of test_packed_acc.py)."""
    runs = []
    for flag in ("0", "1"):
        monkeypatch.setenv("WARPDEM_PACKED_STATE", flag)
        sim = _silo(device, True)
        assert sim.features.packed_state == (flag == "1")
        runs.append(_run(sim))
    _assert_drains_alike(*runs, device)


def test_packed_state_gives_the_same_first_sums(device, monkeypatch):
    """The bench packing's first force pass with the packed state and without: equal on the CPU, to float32
    rounding on CUDA (1e-5 of the largest sum; a field read from the wrong place is off by a contact force)."""
    sims = []
    for flag in ("0", "1"):
        monkeypatch.setenv("WARPDEM_PACKED_ACC", "1")
        monkeypatch.setenv("WARPDEM_PACKED_STATE", flag)
        sims.append(build(2, 3000, device, "float32", rebuild_every=10))
    _assert_same_sums(*sims)


@pytest.mark.parametrize("write, read", [("1", "0"), ("0", "1")])
def test_checkpoints_do_not_depend_on_the_packed_state(device, monkeypatch, tmp_path, write, read):
    """A checkpoint saves x, rad, inv_m as the arrays they are, not the records: written with the packed state
    and restored without it (and the other way), the run goes on as the uninterrupted one (bit for bit on the
    CPU; on CUDA to the atomics' rounding growth over 600 steps)."""
    monkeypatch.setenv("WARPDEM_PACKED_STATE", write)
    a = _silo(device, True)
    assert a.features.packed_state == (write == "1")
    b = _assert_restart_continues(a, tmp_path, device, lambda: monkeypatch.setenv("WARPDEM_PACKED_STATE", read))
    assert b.features.packed_state == (read == "1")


def test_added_particles_land_in_the_records(device, monkeypatch):
    """add_particles writes x, rad and inv_m through the views: the records hold the new rows' values, and the
    run with the packed state is the run without it (CPU: bit for bit)."""
    out = []
    for flag in ("0", "1"):
        monkeypatch.setenv("WARPDEM_PACKED_STATE", flag)
        sim = _silo(device, True)
        while sim.removed_count < 5:
            sim.advance(300)
        gone = np.concatenate(sim.removed_ids)[:5]
        k = np.arange(5)
        x = np.stack([-0.008 + 0.004 * k, np.full(5, 0.040)], 1)
        n0 = sim.n
        sim.add_particles(x, np.full(5, 0.001), gone)
        if flag == "1":
            rec = sim._xs.numpy()[n0: n0 + 5]
            np.testing.assert_array_equal(rec[:, :2], x.astype(np.float32))
            np.testing.assert_array_equal(rec[:, 2], np.float32(0.001))
            np.testing.assert_array_equal(rec[:, 3], sim.inv_m.numpy()[n0: n0 + 5])
            assert np.all(rec[:, 3] > 0)
        sim.advance(600)
        order = np.argsort(sim.ids())
        out.append((sim.positions()[order], sim.velocities()[order]))
    if device == "cpu":
        np.testing.assert_array_equal(out[1][0], out[0][0])
        np.testing.assert_array_equal(out[1][1], out[0][1])
    else:
        np.testing.assert_allclose(out[1][0], out[0][0], atol=1e-3)
