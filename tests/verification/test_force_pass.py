"""Issue 8: the gather-only force pass (``Simulation(force_pass="gather")``, no float atomics)
and the pair-parallel pass (``"pairs"``) are the scatter pass with another summation order.

Each pair is evaluated from its owner's side by both particles' threads, so the physics is the
same law calls on the same inputs; only the order in which a particle's contact forces are
summed changes. In float64 the two runs therefore agree to round-off grown over a few hundred
steps of a dense, chaotic pile (positions to 1e-12 m, books to 1e-9 relative), with every
feature flag on: linear and Hertz-Mindlin laws, the dashpot window, the third-order dashpot
estimate, tangential dashpot, constant and EPSD rolling resistance, Cundall local damping, a
vibrating wall, a gate, a gauge and grains removed. A gather run restarts bit-identically
(the reverse list and the history's next buffer are part of the checkpoint).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.verification.helpers import (
    Scene,
    Simulation,
    assert_same_run_up_to_rounding,
    box_3d_planes,
    domain,
    lattice_polydisperse,
    silo_2d,
)
from warpdem.engine import LinearContact
from warpdem.engine import checkpoint as ckpt
from warpdem.engine.scene import HertzContact
from warpdem.walls import Motion, Plane

LO, HI = np.zeros(3), np.array([0.012, 0.012, 0.03])


def _pile(contact, wall_contact, vibrate: bool = False, **scene_kw):
    x, r = lattice_polydisperse(3, 40, LO, HI, 0.8e-3, 1.2e-3, seed=5)
    sc = Scene(dim=3, radius=r, density=2500.0, contact=contact, walls=box_3d_planes(LO, HI),
               wall_contacts={"wall": wall_contact}, domain=domain(LO - 0.01, HI + 0.01), **scene_kw)
    if vibrate:
        w = list(sc.walls)
        w[0] = Plane(w[0].point, w[0].normal, motion=Motion((0.0, 0.0, 0.0), (0.0, 0.0, 2e-4), 50.0))
        sc = replace(sc, walls=tuple(w))
    v = np.random.default_rng(4).normal(size=x.shape) * 0.2
    return sc, x, v, None


def _hertz_all():
    mat = HertzContact(youngs_modulus_Pa=1e7, poisson_ratio=0.3, restitution=0.7, friction=0.5, rolling_friction=0.1,
                       tangential_damping_ratio=0.2)
    wall = HertzContact(youngs_modulus_Pa=math.inf, poisson_ratio=0.3, restitution=0.7, friction=0.5,
                        rolling_friction=0.1)
    return _pile(mat, wall, vibrate=True, impact_speed_m_s=1.0, local_damping=0.05, rolling_model="epsd")


def _linear_dashpot3():
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4, rolling_friction=0.05)
    return _pile(law, law, clip_normal=False)


def _silo():
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=0.4,
                        rolling_friction=0.05)
    return silo_2d(law)


SCENES = {"hertz_epsd_local_vibrating": _hertz_all, "linear_dashpot3": _linear_dashpot3, "silo_2d": _silo}


def _sim(make, force_pass, device, **kw):
    sc, x, v, gauge = make()
    return Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2, gauge=gauge,
                      force_pass=force_pass, **kw)


@pytest.mark.parametrize("other", ["gather", "pairs", "records"])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_gather_is_scatter_reordered(device, name, other):
    """The gather pass, the pair-parallel pass (one thread per pair, float atomics to both
    particles, walls per particle after it) and the records pass (the partner's terms stored per
    slot, summed per particle over the reverse rows) against the scatter pass: the same law calls,
    other summation orders."""
    a = _sim(SCENES[name], "scatter", device)
    b = _sim(SCENES[name], other, device)
    if name == "silo_2d":
        # through the gate opening (step 200) and the first grains out (from ~500); the round-off
        # difference grows about 10x per 100 steps in the flow (1e-18 m at step 200, 1e-14 at 1000)
        a.advance(1000, store=True)
        b.advance(1000, store=True)
        assert a.removed_count > 0
    else:
        a.advance(400, store=True)
        b.advance(400, store=True)
    assert b.force_pass == other and a.force_pass == "scatter"
    assert a.removed_count == b.removed_count
    assert a.n == b.n and a.n_pairs == b.n_pairs
    assert_same_run_up_to_rounding(a, b)


def test_gather_restart_bit_identical(tmp_path):
    """A gather run checkpointed mid-way and restored continues bit for bit (CPU)."""
    run = _sim(_hertz_all, "gather", "cpu")
    run.advance(150, store=True)
    path = run.checkpoint(tmp_path / "g.npz")
    run.advance(150, store=True)
    back = Simulation.from_checkpoint(path)
    assert back.force_pass == "gather"
    back.advance(150, store=True)
    for f in ("positions", "velocities", "spins"):
        assert getattr(run, f)().tobytes() == getattr(back, f)().tobytes(), f
    assert run.hist.numpy().tobytes() == back.hist.numpy().tobytes()
    assert run.diagnostics() == back.diagnostics()


def test_force_pass_refused():
    sc, x, v, _ = _linear_dashpot3()
    with pytest.raises(Exception, match="force_pass"):
        Simulation(sc, x, v, force_pass="both")
    assert ckpt is not None


@pytest.mark.parametrize("name", sorted(SCENES))
def test_contact_books_are_the_atomic_books_reordered(device, name):
    """The energy books with the partner's half kept per contact (``books="contact"``, booked in
    the next force pass or flushed at a rebuild) against the float-atomic scatter to the partner
    (``books="atomic"``): the forces are computed the same way, so positions and velocities are
    bit-identical on CPU (on CUDA the force atomics' order differs: rounding); the books are the
    same sums in another order, to 1e-11 relative (float64 sums of ~1e4 terms per particle over
    the run, each rounded at 1e-16). Every scene has damping (the window's share too), friction,
    rolling resistance and rebuilds; the silo removes grains (their books leave with them)."""
    steps = 1000 if name == "silo_2d" else 400
    a = _sim(SCENES[name], "scatter", device, books="atomic")
    b = _sim(SCENES[name], "scatter", device, books="contact")
    assert b.features.contact_books and not a.features.contact_books
    a.advance(steps, store=True)
    b.advance(steps, store=True)
    assert a.rebuild_count == b.rebuild_count > 2
    if name == "silo_2d":
        assert a.removed_count == b.removed_count > 0
    if device == "cpu":
        xa, xb = a.positions(), b.positions()
        assert xa.tobytes() == xb.tobytes()
    else:
        assert_same_run_up_to_rounding(a, b)
    da, db = a.diagnostics(), b.diagnostics()
    for key in ("damping_dissipated_J", "friction_dissipated_J", "energy_total_J"):
        assert db[key] == pytest.approx(da[key], rel=1e-11), key
    assert da["damping_dissipated_J"] > 0 and da["friction_dissipated_J"] > 0  # the books have something to compare


def test_books_refused():
    sc, x, v, _ = _linear_dashpot3()
    with pytest.raises(Exception, match="books must be 'contact' or 'atomic', got 'both'"):
        Simulation(sc, x, v, books="both")


@pytest.mark.parametrize("name", ["linear_dashpot3"])
def test_records_pass_is_bit_identical_to_scatter_on_cpu(name):
    """On the CPU the scatter pass's atomics are plain adds in row order. With equal radii every
    owner precedes its partner j, so j gets the sum of its owners' terms in increasing owner (=
    slot) order, then its own row's sum; the records pass stores the own sum and adds the
    slot-ordered sum of the records: the same two numbers added, so the runs agree to the bit
    (positions, velocities, books). Not with mixed radii (a larger owner may follow j: the scatter
    adds it after j's own sum), with rolling resistance (the scatter adds the partner's friction
    moment and rolling torque as two terms, the record holds their sum) or on CUDA (the scatter's
    atomic order varies): test_gather_is_scatter_reordered covers those to rounding."""
    a = _sim(SCENES[name], "scatter", "cpu")
    b = _sim(SCENES[name], "records", "cpu")
    steps = 1000 if name == "silo_2d" else 400
    a.advance(steps, store=True)
    b.advance(steps, store=True)
    assert b.launched["gather_records"] >= steps and a.launched["gather_records"] == 0
    assert a.rebuild_count == b.rebuild_count > 2
    np.testing.assert_array_equal(a.positions(), b.positions())
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    da, db = a.diagnostics(), b.diagnostics()
    for key in ("damping_dissipated_J", "friction_dissipated_J", "elastic_energy_J"):
        assert da[key] == db[key], key


@pytest.mark.parametrize("force_pass", ["scatter", "records"])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_sliced_ell_list_is_the_csr_list_relaid(device, name, force_pass):
    """The pair list as sliced ELL (``list_lanes=32``: slot k of row i at start[i] + 32 k, so a
    warp's k-th slots are contiguous) holds the same pairs in the same row order as CSR. The
    scatter pass sums in the same order, so on the CPU its run is bit-identical (positions,
    velocities, books, contacts, the rebuilds with their history carry-over, gate and removals);
    the records pass sums each particle's reverse row in slot order, which the slices reorder
    (slice, k, lane instead of row, k), and on CUDA the scatter's atomic order varies: both
    agree to rounding."""
    a = _sim(SCENES[name], force_pass, device)
    b = _sim(SCENES[name], force_pass, device, list_lanes=32)
    steps = 1000 if name == "silo_2d" else 400
    a.advance(steps, store=True)
    b.advance(steps, store=True)
    assert b.features.list_lanes == 32 and b.pj.shape[0] >= b.n_pairs
    assert a.rebuild_count == b.rebuild_count > 2 and a.n_pairs == b.n_pairs
    if device == "cpu" and force_pass == "scatter":
        np.testing.assert_array_equal(a.positions(), b.positions())
        np.testing.assert_array_equal(a.velocities(), b.velocities())
        da, db = a.diagnostics(), b.diagnostics()
        for key in ("damping_dissipated_J", "friction_dissipated_J", "elastic_energy_J", "contacts"):
            assert da[key] == db[key], key
        ca, cb = a.contacts(), b.contacts()
        for key in ca:
            np.testing.assert_array_equal(ca[key], cb[key])
    else:
        assert_same_run_up_to_rounding(a, b)


def test_sliced_ell_refusals():
    sc, x, v, _ = _silo()
    for kw, what in (({"list_lanes": 0}, "list_lanes must be"), ({"list_lanes": 32, "force_pass": "gather"}, "gather"),
                     ({"list_lanes": 32, "cpu_threads": 2}, "cpu_threads")):
        with pytest.raises(Exception, match=what):
            Simulation(sc, x, v, **kw)
