"""Issue 8, change 99: the rebuild's fill pass stops its history lookup at the old slot that matches
(``Features.remap_break``; the default since session 45, ``WARPDEM_REMAP_BREAK=0`` reads the whole row).

A pair is at most once in a row of the old list (half list: in its owner's row; full list: once in each row), so
the lookup that stops at the first match carries over the same springs as the one that reads the whole row: the
same run, to the bit, with the half list (both rows read when the ownership changed at the reorder) and the full
one, and with EPSD rolling springs in a polydisperse pile."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.bench import build

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _bench(device, monkeypatch, on: str, dim: int, force_pass: str | None):
    from warpdem.engine import Simulation

    monkeypatch.setenv("WARPDEM_REMAP_BREAK", on)
    sim = build(dim, 1500 if dim == 2 else 2000, device, "float32", rebuild_every=5, deterministic=device != "cpu",
                force_pass=force_pass)
    assert isinstance(sim, Simulation) and sim.features.remap_break == (on == "1")
    sim.advance(200, store=True)
    return sim


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("force_pass", [None, "full"])
def test_the_bench_with_a_rebuild_every_5_steps_is_the_same_to_the_bit(device, monkeypatch, dim, force_pass):
    """The bench packing (friction: tangential springs in the list), a rebuild every 5 steps (40 rebuilds in 200
    steps, each carrying the springs over): the same positions, velocities, spins, springs and diagnostics."""
    a = _bench(device, monkeypatch, "0", dim, force_pass)
    b = _bench(device, monkeypatch, "1", dim, force_pass)
    np.testing.assert_array_equal(b.positions(), a.positions())
    np.testing.assert_array_equal(b.velocities(), a.velocities())
    np.testing.assert_array_equal(b.w.numpy()[: b.n], a.w.numpy()[: a.n])
    ha, hb = a.hist.numpy(), b.hist.numpy()
    np.testing.assert_array_equal(hb, ha)
    np.testing.assert_array_equal(b.whist.numpy(), a.whist.numpy())  # (the floor's springs: the wall search's lookup)
    assert b.diagnostics() == a.diagnostics()
    # (the comparison has springs to compare: the settling packing's contacts carry tangential history, so a
    # lookup that lost or mixed them would differ; measured on the CPU: 2.8-8.3 nonzero springs a particle)
    nonzero = np.count_nonzero(np.any(ha != 0, axis=-1) if ha.ndim > 1 else ha != 0)
    assert nonzero > a.n


def test_a_polydisperse_pile_with_rolling_springs_is_the_same_to_the_bit(device, monkeypatch):
    """A polydisperse 3D pile with EPSD rolling resistance and a thin skin (rebuilds every few steps, ownership
    by radius: both rows of the half list read): the lookup that stops carries the same tangential and rolling
    springs, pair and wall, as the whole-row one."""
    from tests.verification.helpers import epsd_pile_3d
    from warpdem.engine import Simulation

    sc, x, v = epsd_pile_3d()
    runs = []
    for on in ("0", "1"):
        monkeypatch.setenv("WARPDEM_REMAP_BREAK", on)
        sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2, skin=1e-4,
                         deterministic=device != "cpu")
        assert sim.features.remap_break == (on == "1") and sim.features.epsd
        sim.advance(1500)
        runs.append(sim)
    a, b = runs
    assert a.rebuild_count == b.rebuild_count > 5
    np.testing.assert_array_equal(b.positions(), a.positions())
    np.testing.assert_array_equal(b.w.numpy()[: b.n], a.w.numpy()[: a.n])
    for name in ("hist", "rhist", "whist", "wrhist"):
        np.testing.assert_array_equal(getattr(b, name).numpy(), getattr(a, name).numpy(), err_msg=name)
    assert np.count_nonzero(a.rhist.numpy()) > 0  # (rolling springs to carry)
