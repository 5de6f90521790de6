"""Issue 8, change 99: the rebuild's fill pass stops its history lookup at the old slot that matches
(``Features.remap_break``; the default since session 45, ``WARPDEM_REMAP_BREAK=0`` reads the whole row).

A pair is at most once in a row of the old list (half list: in its owner's row; full list: once in each row), so
the lookup that stops at the first match carries over the same springs as the one that reads the whole row: the
same run, to the bit, with the half list (both rows read when the ownership changed at the reorder) and the full
one."""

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
