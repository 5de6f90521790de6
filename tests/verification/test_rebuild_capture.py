"""Issue 8, change 33: the neighbour rebuild up to its host sync as a captured graph
(``Simulation(capture_rebuild=True)``, the CUDA default) is the rebuild launched call by call.

The captured rebuild launches over the capacity instead of the live count, the rows from the
host's count on sorted last as free rows, and replays one graph per set of buffers. None of that
may change a result: the same sort (stable, the free rows after the removed ones), the same
lists, the same history carried over. So a run with it is bit-identical to one without, on a
scene that exercises every part that depends on the row count: grains leaving through a slot
(removed rows and their books), grains added back (rows taken from the free ones), a gate
opening (a wall switched on the device), a gauge, friction history and both force passes that
CUDA uses. On CUDA the float atomics of the scatter pass make runs differ in the last bits, so
the comparison there runs in deterministic mode."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import Simulation, check_device_default, silo_2d
from warpdem.engine import LinearContact


def _run(device: str, force_pass: str, capture: bool, reinject: bool = True, **kw) -> Simulation:
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, gauge = silo_2d(law, nx=10, ny=6, slot_half=3.0, gate_open_at=1.0e-3)
    kw.setdefault("capture_blocks", False)
    sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2, gauge=gauge,
                     force_pass=force_pass, capture_rebuild=capture,
                     deterministic=device != "cpu", **kw)
    sim.advance(1500)
    if reinject:  # the first ten grains out go back in at the top, 4 mm apart (r = 1 mm)
        assert sim.removed_count >= 10, "the slot should have let ten grains out by now"
        gone = np.concatenate(sim.removed_ids)[:10]
        k = np.arange(10)
        sim.add_particles(np.stack([-0.008 + 0.004 * (k % 5), 0.030 + 0.004 * (k // 5)], 1), np.full(10, 1e-3), gone)
    sim.advance(1500, store=True)
    return sim


def _assert_same(a: Simulation, b: Simulation) -> None:
    assert b.rebuild_count == a.rebuild_count > 20
    assert b.removed_count == a.removed_count >= 10
    for get in ("ids", "positions", "velocities", "spins"):
        np.testing.assert_array_equal(getattr(b, get)(), getattr(a, get)(), err_msg=get)
    np.testing.assert_array_equal(np.concatenate(b.removed_ids), np.concatenate(a.removed_ids))
    cb, ca = b.contacts(), a.contacts()
    for key in ca:
        np.testing.assert_array_equal(cb[key], ca[key], err_msg=key)
    db, da = b.diagnostics(), a.diagnostics()
    assert db == da
    tb, ta = b.crossings(), a.crossings()
    for u, w in zip(tb, ta, strict=True):
        np.testing.assert_array_equal(u, w)


@pytest.mark.parametrize("force_pass", ["scatter", "full"])
def test_captured_rebuild_is_the_eager_rebuild(device, force_pass):
    a = _run(device, force_pass, capture=False)
    b = _run(device, force_pass, capture=True)
    assert not a.capture_rebuild and b.capture_rebuild
    _assert_same(a, b)
    # the graphs alternate: two buffer sets, a few more while the lists grow; one per rebuild would
    # mean a key that changes every time (a capture costs more than the launches it replaces)
    assert 2 <= b.rebuild_captures <= 8 < b.rebuild_count


def test_captured_deferred_blocks_are_the_launched_blocks(device):
    """Change 34: deferred-sync blocks (one host read per block) as captured graphs of 2^k steps are
    the same launches as the block launched step by step: bit-identical, with the gauge's crossings
    and the removals read when due; a few graphs (lengths x buffer sets), not one per block."""
    a = _run(device, "scatter", capture=True, sync_every=8)
    b = _run(device, "scatter", capture=True, sync_every=8, capture_blocks=True)
    assert b.capture_blocks and not a.capture_blocks
    _assert_same(a, b)
    assert 0 < b.graph_captures <= 4 * 6 < b.rebuild_count
    assert a.graph_captures == 0


def test_captured_rebuild_reports_a_non_finite_particle(device, tmp_path):
    """The finite check is part of the captured graph: a NaN put into a live row after the graphs
    are made is found at the next rebuild and named (the last good state goes to ``state_dir``, not the
    working directory)."""
    sim = _run(device, "scatter", capture=True, reinject=False)
    sim.state_dir = tmp_path
    assert sim.rebuild_captures >= 2
    x = sim.x.numpy()
    x[3] = np.nan
    sim.x.assign(x)
    sim._flags.fill_(1)
    from warpdem.engine import SimulationError

    with pytest.raises(SimulationError, match="non-finite position or velocity"):
        sim.advance(5)


def test_capture_rebuild_default_follows_the_device(device, monkeypatch):
    sc, x, v = check_device_default(monkeypatch, device, "capture_rebuild", "WARPDEM_CAPTURE_REBUILD")
    # the CPU threads' searches are direct calls, not capturable: off whatever is asked
    if device == "cpu":
        assert not Simulation(sc, x, v, device=device, cpu_threads=2, capture_rebuild=True).capture_rebuild
