"""Issue 8, change 97: the displacement bound (``Features.disp_bound``; ``WARPDEM_DISP_BOUND=1``, opt-in: its
layouts 1-3 lost 0.75x-0.90x at 2D 1e6 on an H200 in session 44, docs/performance.md; layout 4 is this one).

Integrate keeps per slot a bound on its rows' displacements since the last rebuild (a slot a warp of 32 rows on
CUDA, a slot a row on the CPU): a row's bound is its slot's plus its own step's displacement (inflated by 1e-6
against rounding), and the slot takes the largest of its rows'; a rebuild zeroes the slots. Only a row whose
bound passes skin/2 reads x_ref for the usual test. The bound is a bound (the triangle inequality), so the same
rows are flagged at the same steps: the same run to the bit as with every row tested (on the CPU also as without
the bound; on CUDA in deterministic mode), and a restart from a checkpoint (which does not keep the bound: every
row is tested until the next rebuild) is the run it left."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import assert_same_silo_run
from tests.verification.test_queued_output import _silo

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _groups(sim) -> np.ndarray:
    """Each live row's slot: its warp's on CUDA, its own on the CPU (kernels.disp_load)."""
    i = np.arange(sim.n)
    return i >> 5 if sim.device.is_cuda else i


def _bounds(sim) -> np.ndarray:
    """The bound each live row is tested with [m], float64."""
    return sim._dslots.numpy().view(np.float32)[_groups(sim)].astype(np.float64)


def _run(device, monkeypatch, on: str, every_row: bool = False, **kw):
    """The change-33 silo with WARPDEM_DISP_BOUND = ``on``; ``every_row``: the bound's kernels with every row
    testing its displacement (Simulation._disp_frac < 0)."""
    from warpdem.engine import Simulation

    monkeypatch.setenv("WARPDEM_DISP_BOUND", on)
    monkeypatch.setattr(Simulation, "_disp_frac", -1.0 if every_row else 1.0 - 1e-5)
    sim, diags = _silo(device, **kw)
    assert sim.features.disp_bound == (on == "1")
    return sim, diags


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_the_bound_gives_the_same_run(device, monkeypatch, precision):
    """The change-33 silo (a gate, grains leaving and put back, ~590 displacement rebuilds in 2,960 steps):
    with the bound, the same outputs and the same run to the bit as with every row tested every step, in the
    same kernels; on the CPU also as without the bound's kernels. (On CUDA a kernel variant without the bound
    may round otherwise, as change 96's did in session 43, and did in one of session 44's variants of this
    one: there the comparison is the one that holds by construction.)"""
    kw = dict(queue_output=True, precision=precision)
    b, db = _run(device, monkeypatch, "1", **kw)
    refs = [_run(device, monkeypatch, "1", every_row=True, **kw)]
    if device == "cpu":
        refs.append(_run(device, monkeypatch, "0", **kw))
    for a, da in refs:
        assert db == da
        assert_same_silo_run(a, b, 80 * 37)
    assert b.rebuild_count > 400  # (the displacement test decides them: rebuild_every is off)


def test_the_bound_bounds_every_displacement(device, monkeypatch):
    """Step by step, row by row: a row's bound >= its |x - x_ref| (the test it stands in for is never skipped where
    it could trip), and <= the sum over the steps since the last rebuild of its slot's rows' largest displacement
    (+1e-5 a step: it is not a bound that only ever says "test"). On CUDA this silo runs in Warp's deterministic
    mode, where integrate (its gauge takes event slots from atomic_add's return) runs twice a step, a counting
    phase and the real one: with the native reduction the slot took each step's displacement twice (2.000x the
    path on an H200, session 55), so there integrate notes by Warp's atomic_max (kernels.build_kernels' two_phase),
    which the counting phase holds back."""
    monkeypatch.setenv("WARPDEM_DISP_BOUND", "1")
    sim, _ = _silo(device, queue_output=False, store=False)
    path, checked, below = None, 0, 0  # (path: per slot, from the first rebuild seen on)
    for _ in range(300):
        x0, rebuilds = sim.positions(), sim.rebuild_count
        ids0 = sim.ids()
        sim.advance(1)
        x, ids = sim.positions(), sim.ids()
        b = _bounds(sim)
        g = _groups(sim)
        if sim.rebuild_count != rebuilds:  # (x_ref reset at the rebuild, after this step's integrate)
            assert np.all(b == 0.0)
            path = np.zeros(g.max() + 1)
            continue
        assert np.array_equal(ids, ids0)  # (no rebuild: the rows kept their particles)
        true = np.sqrt(((x - sim.x_ref.numpy()[: sim.n].astype(np.float64)) ** 2).sum(1))
        assert np.all(true <= b * (1 + 1e-6)), (true - b).max()
        if path is None:
            continue
        step = np.zeros_like(path)
        np.maximum.at(step, g, np.sqrt(((x - x0) ** 2).sum(1)))
        path = (path + step) * (1 + 1e-5)
        assert np.all(b <= path[g] * (1 + 1e-5) + 1e-12), (b - path[g]).max()
        checked += 1
        below += np.mean(b < 0.5 * sim.skin) > 0.5
    assert checked > 100 and below > 20  # (steps where the bound spared most rows the test)


def test_restart_tests_every_row_until_the_rebuild(device, monkeypatch, tmp_path):
    """A restored state does not know the bound: its slots say +inf (every row tested) until its first rebuild,
    and the run it continues is the run it left, to the bit."""
    from tests.verification.test_restart import _opts
    from tests.verification.test_restart import _silo as restart_silo
    from warpdem.engine import Simulation

    monkeypatch.setenv("WARPDEM_DISP_BOUND", "1")
    a = restart_silo(device, **_opts(device))
    a.advance(500)
    path = a.checkpoint(tmp_path / "c.npz")
    b = Simulation.from_checkpoint(path, device=device, **_opts(device))
    assert b.features.disp_bound and np.all(b._dslots.numpy() == np.float32(np.inf).view(np.uint32))
    assert b._dslots.shape == (b.x.shape[0],)  # (a slot a row: the capacity; CUDA uses the first 1/32)
    rebuilds = b.rebuild_count
    while b.rebuild_count == rebuilds:
        a.advance(1)
        b.advance(1)
    assert np.all(_bounds(b) < np.inf)
    a.advance(700)
    b.advance(700)
    np.testing.assert_array_equal(b.positions(), a.positions())
    np.testing.assert_array_equal(b.velocities(), a.velocities())
    assert b.rebuild_count == a.rebuild_count and b.removed_count == a.removed_count


def test_a_checkpoint_restores_across_the_bound(device, monkeypatch, tmp_path):
    """The bound changes how integrate finds a rebuild, not what the state means: a checkpoint written without
    it restores with it (its fingerprint leaves it out, as a CUDA run's restores on the CPU) and continues the
    same run: on the CPU the run without the bound, on CUDA (where the kernels without it may round otherwise)
    the restored run with every row tested."""
    from tests.verification.test_restart import _opts
    from tests.verification.test_restart import _silo as restart_silo
    from warpdem.engine import Simulation

    monkeypatch.setenv("WARPDEM_DISP_BOUND", "0")
    a = restart_silo(device, **_opts(device))
    a.advance(400)
    path = a.checkpoint(tmp_path / "c.npz")
    monkeypatch.setenv("WARPDEM_DISP_BOUND", "1")
    b = Simulation.from_checkpoint(path, device=device, **_opts(device))
    assert b.features.disp_bound and not a.features.disp_bound
    if device != "cpu":
        monkeypatch.setattr(Simulation, "_disp_frac", -1.0)
        a = Simulation.from_checkpoint(path, device=device, **_opts(device))
        assert a.features.disp_bound
    a.advance(600)
    b.advance(600)
    np.testing.assert_array_equal(b.positions(), a.positions())
    assert b.rebuild_count == a.rebuild_count > 0
