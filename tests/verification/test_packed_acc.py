"""Issue 8, sessions 16-17: the packed accumulators (``Simulation(packed_acc=...)``, the CUDA default).

Each particle's force, dissipative forces and torque live in one record (2D [f, fd | fdt, tq, 0], 32
bytes; 3D 48 bytes; shorter without the books or friction: scene.acc_layout) and f, fd, fdt, tq are
strided views of it; the
scatter pass adds a pair's partner terms and its owner's sums with 128-bit vector reductions
(``red.global.add.v4.f32`` on sm_90). The same terms are added to the same fields in the same
order as the scalar atomics did (x - y is x + (-y) in IEEE arithmetic; the pad and the missing
terms add zeros), so on the CPU, whose kernels run serially, the run is the same bit for bit. On
CUDA float atomics sum in any order either way, so there the books are compared to rounding growth.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.energy_books import assert_balance_closes
from tests.verification.helpers import silo_2d
from warpdem.engine import LinearContact, Simulation


def _silo(device: str, packed: bool, *, energy: bool = True, friction: float = 0.4, tmp=None, **kw) -> Simulation:
    """The change-33 silo (60 discs through a slot under a gate at 1 ms, a gauge, friction history)."""
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=friction)
    sc, x, v, gauge = silo_2d(law, nx=10, ny=6, slot_half=3.0, gate_open_at=1.0e-3)
    return Simulation(sc, x, v, device=device, dt_fraction=0.2, gauge=gauge, track_energy=energy,
                      packed_acc=packed, **kw)


def _run(sim: Simulation, steps: int = 3000) -> dict:
    samples = [sim.diagnostics()]
    for _ in range(3):
        sim.advance(steps // 3, store=True)
        samples.append(sim.diagnostics())
    order = np.argsort(sim.ids())
    return {
        "x": sim.positions()[order], "v": sim.velocities()[order], "w": sim.spins()[order] if sim.features.spin
        else None, "diag": sim.diagnostics(), "crossed": sim.crossings(), "removed": sim.removed_count,
        "rebuilds": sim.rebuild_count, "samples": samples,
    }


def _assert_drains_alike(ra: dict, rb: dict, device: str, balance: bool = True) -> None:
    """Two :func:`_run` drains of the silo: bit for bit on the CPU (states, books, removals, rebuilds and gauge
    crossings). On CUDA float atomics sum in any order, and the draining flow amplifies that (two runs of either
    layout differ by a few % in their books at 3000 steps): the same discharge to its spread, and (``balance``)
    each run's energy balance closes as the scene's discretisation allows. The books are step-centred, O(dt^2)
    per unit dissipated: at dt_fraction 0.2 this silo closes to 1.9 % of what it dissipated without friction and
    0.44 % with it, the same for both layouts on the CPU; 3 % leaves room for another realisation of the flow,
    while a misplaced book field is off by the order of the whole dissipation."""
    assert ra["removed"] >= 5 and ra["rebuilds"] > 20  # (the run drains: the comparison compares something)
    if device == "cpu":
        for key in ("x", "v", "w"):
            if ra[key] is not None:
                np.testing.assert_array_equal(rb[key], ra[key], err_msg=key)
        assert rb["diag"] == ra["diag"]
        assert rb["removed"] == ra["removed"] and rb["rebuilds"] == ra["rebuilds"]
        for u, w in zip(rb["crossed"], ra["crossed"], strict=True):
            np.testing.assert_array_equal(u, w)
    else:
        assert abs(rb["removed"] - ra["removed"]) <= max(2, 0.2 * ra["removed"])
        if balance:
            assert_balance_closes(ra["samples"], tol=0.03)
            assert_balance_closes(rb["samples"], tol=0.03)


def _sampled(sim: Simulation, steps: int) -> tuple:
    """Positions, velocities and spins by id after 3 blocks of ``steps`` steps, and the diagnostics before and
    after each block."""
    samples = [sim.diagnostics()]
    for _ in range(3):
        sim.advance(steps, store=True)
        samples.append(sim.diagnostics())
    order = np.argsort(sim.ids())
    return sim.positions()[order], sim.velocities()[order], sim.spins()[order], samples


def _assert_runs_agree(ra: tuple, rb: tuple, device: str, balance: bool) -> None:
    """Two :func:`_sampled` runs of one scene: bit for bit on the CPU; on CUDA, where float atomics add in any
    order and the packing's own chaos amplifies that, each run's energy balance closes (``balance``)."""
    (xa, va, wa, sa), (xb, vb, wb, sb) = ra, rb
    if device == "cpu":
        np.testing.assert_array_equal(xb, xa)
        np.testing.assert_array_equal(vb, va)
        np.testing.assert_array_equal(wb, wa)
        assert sb == sa
    elif balance:
        assert_balance_closes(sa)
        assert_balance_closes(sb)


def _assert_restart_continues(a: Simulation, tmp_path, device: str, between=None) -> Simulation:
    """Checkpoint ``a`` after 1200 steps, run it 600 more, restore the checkpoint (after ``between()``, if given)
    and run that 600: the restarted run is the uninterrupted one, bit for bit on the CPU (on CUDA to the
    atomics' rounding growth over 600 steps). Returns the restored Simulation."""
    a.advance(1200)
    path = a.checkpoint(tmp_path / "restart.npz")
    a.advance(600, store=True)
    if between is not None:
        between()
    b = Simulation.from_checkpoint(path, device=device)
    b.advance(600, store=True)
    if device == "cpu":
        np.testing.assert_array_equal(b.positions(), a.positions())
        assert b.diagnostics() == a.diagnostics()
    else:
        np.testing.assert_allclose(b.positions(), a.positions(), atol=1e-4)
    return b


def _assert_same_sums(a: Simulation, b: Simulation) -> None:
    """f, tq, fd, fdt of two simulations that evaluated the same positions, on CUDA: float atomics add a
    particle's contact terms in any order, so the sums agree to float32 rounding of ~12 terms (relative
    ~1e-6 of the largest); 1e-5 of the largest sum is the bound. A field in the wrong place of the record,
    or a term lost, is off by the size of a contact force."""
    for name in ("f", "tq", "fd", "fdt"):
        fa, fb = getattr(a, name).numpy()[: a.n], getattr(b, name).numpy()[: b.n]
        if fa.size:
            scale = float(np.abs(fa).max())
            assert scale > 0.0, name  # (the packing touches: the sums are of something)
            np.testing.assert_allclose(fb, fa, rtol=0.0, atol=1e-5 * scale, err_msg=name)


@pytest.mark.parametrize("energy, friction", [(True, 0.4), (False, 0.4), (True, 0.0)])
def test_packed_accumulators_give_the_same_run(device, energy, friction):
    """The three layouts ([f, fd, fdt, tq], [f, tq], [f, fd]) against the separate arrays: 3000 steps
    of the silo draining, with rebuilds, removals and crossings."""
    a = _silo(device, False, energy=energy, friction=friction)
    b = _silo(device, True, energy=energy, friction=friction)
    assert not a.packed_acc and b.packed_acc
    assert b.features.packed == (8 if energy and friction else 4)
    assert b.f.ptr == b._acc.ptr and not b.f.is_contiguous  # (the views are of the packed record)
    _assert_drains_alike(_run(a), _run(b), device, balance=energy)


def test_packed_accumulators_with_the_contact_books(device):
    """Change 87: the contact books on packed records, asked for. The record holds the force and torque alone
    ([f, tq], 4 floats: one vector reduction a pair); fd, fdt and tdt stay arrays of their own, which each row's
    thread stores. Against the contact books on the separate arrays, 3000 steps of the draining silo: bit for bit
    on the CPU (the same terms in the same order), and on CUDA each run's energy balance closes."""
    a = _silo(device, False, books="contact")
    b = _silo(device, True, books="contact")
    assert a.features.contact_books and b.features.contact_books
    assert not a.packed_acc and b.packed_acc and b.features.packed == 4
    assert b.f.ptr == b._acc.ptr and b.fd.is_contiguous and b.fdt.is_contiguous  # (fd, fdt: not in the record)
    _assert_drains_alike(_run(a), _run(b), device)


@pytest.mark.parametrize("energy", [True, False])
def test_packed_accumulators_in_3d(device, monkeypatch, energy):
    """3D with the scatter pass asked for: the records [f, fd.x | fd.yz, fdt.xy | fdt.z, tq] (12 floats, three
    reductions) and [f, tq.x | tq.yz, 0, 0] (8), against the separate arrays on the bench's packing of
    spheres on a floor (friction, damping; a rebuild forced every 10 steps): bit for bit on the CPU; on CUDA
    the first force pass's sums to float32 rounding and each run's energy balance."""
    from warpdem.bench import build

    runs, sims = [], []
    for flag in ("0", "1"):
        monkeypatch.setenv("WARPDEM_PACKED_ACC", flag)
        sim = build(3, 300, device, "float32", track_energy=energy, force_pass="scatter", rebuild_every=10)
        assert sim.packed_acc == (flag == "1")
        sims.append(sim)
    _assert_same_sums(*sims)  # the construction's force pass saw the same lattice in both (on the CPU: equal)
    runs = [_sampled(sim, 200) for sim in sims]
    b = sims[1]
    assert b.features.packed == (12 if energy else 8) and b.rebuild_count >= 60
    assert runs[0][3][-1]["contacts"] > 300  # (the spheres touch the floor and each other: the sums are of something)
    _assert_runs_agree(*runs, device, energy)


def test_packed_accumulators_with_cpu_threads(monkeypatch):
    """Two CPU threads (the scatter pass's chunks run in phases that touch disjoint rows) on the bench's
    2D packing: packed and separate arrays give the same run bit for bit, as with one thread."""
    from warpdem.bench import build

    runs = []
    for flag in ("0", "1"):
        monkeypatch.setenv("WARPDEM_PACKED_ACC", flag)
        sim = build(2, 4000, "cpu", "float32", cpu_threads=2, rebuild_every=10)
        sim.advance(300, store=True)
        assert sim._chunks is not None and sim.packed_acc == (flag == "1")  # (the threads ran the pass)
        order = np.argsort(sim.ids())
        runs.append((sim.positions()[order], sim.spins()[order], sim.diagnostics()))
    np.testing.assert_array_equal(runs[1][0], runs[0][0])
    np.testing.assert_array_equal(runs[1][1], runs[0][1])
    assert runs[1][2] == runs[0][2]


def test_packed_accumulators_restart_bit_identically(device, tmp_path):
    """A checkpoint saves the packed record (not its views) and a restore makes the views again: the
    restarted run continues as the uninterrupted one, bit for bit on the CPU (after the restore the
    scatter pass must add into the record integrate reads)."""
    b = _assert_restart_continues(_silo(device, True), tmp_path, device)  # (the saved layout: packed)
    assert b.packed_acc and b.f.ptr == b._acc.ptr and b.tq.ptr == b._acc.ptr + 24


def test_packed_acc_is_asked_for(device, monkeypatch):
    """On by default on CUDA (measured faster there), off on the CPU (slower); env WARPDEM_PACKED_ACC = 0 / 1
    overrides the default, the argument overrides both; never where it does not apply: float64, the gather,
    records and full passes (they add no float atomics), Warp's deterministic mode (the reductions bypass it).
    With the contact books only where asked for (change 87, not yet measured on a GPU): the default leaves them
    unpacked on CUDA too."""
    monkeypatch.delenv("WARPDEM_PACKED_ACC", raising=False)
    sc, x, v, _ = silo_2d(LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4))
    assert Simulation(sc, x, v, device=device).packed_acc == (device != "cpu")
    monkeypatch.setenv("WARPDEM_PACKED_ACC", "1")
    assert Simulation(sc, x, v, device=device).packed_acc
    assert not Simulation(sc, x, v, device=device, packed_acc=False).packed_acc
    monkeypatch.setenv("WARPDEM_PACKED_ACC", "0")
    assert not Simulation(sc, x, v, device=device).packed_acc
    monkeypatch.delenv("WARPDEM_PACKED_ACC")
    for kw in ({"precision": "float64"}, {"force_pass": "full"}, {"force_pass": "gather"}, {"deterministic": True}):
        assert not Simulation(sc, x, v, device=device, packed_acc=True, **kw).packed_acc, kw
    assert Simulation(sc, x, v, device=device, packed_acc=True).packed_acc
    assert not Simulation(sc, x, v, device=device, books="contact").packed_acc  # (the default, on CUDA too)
    assert Simulation(sc, x, v, device=device, books="contact", packed_acc=True).packed_acc
    monkeypatch.setenv("WARPDEM_PACKED_ACC", "1")
    assert Simulation(sc, x, v, device=device, books="contact").packed_acc
