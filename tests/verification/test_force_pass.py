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
    box_2d,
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


@pytest.mark.parametrize("other", ["gather", "pairs", "records", "full"])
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


@pytest.mark.parametrize("books", [None, "contact"])
@pytest.mark.parametrize("dim", [2, 3])
def test_default_pass_and_layout_follow_device_and_dim(device, dim, books, monkeypatch):
    """The defaults (measured, docs/performance.md changes 18 and 68): every scene runs the scatter
    pass; a 3D scene on CUDA runs it on 32-lane slices, 2D scenes and the CPU on CSR."""
    monkeypatch.delenv("WARPDEM_FORCE_PASS", raising=False)
    monkeypatch.delenv("WARPDEM_LIST_LANES", raising=False)
    monkeypatch.delenv("WARPDEM_BOOKS", raising=False)
    make = _linear_dashpot3 if dim == 3 else _silo
    sc, x, v, gauge = make()
    sim = Simulation(sc, x, v, device=device, gauge=gauge, books=books)
    cuda3 = device != "cpu" and dim == 3
    assert sim.force_pass == "scatter"
    assert sim.list_lanes == (32 if cuda3 else 1)
    assert not sim.features.full_list


@pytest.mark.parametrize("force_pass", ["gather", "full"])
def test_gather_restart_bit_identical(tmp_path, force_pass):
    """A gather or full-list run checkpointed mid-way and restored continues bit for bit (CPU;
    the reverse rows, the histories' next buffer and the full list's owned counts are saved)."""
    run = _sim(_hertz_all, force_pass, "cpu")
    run.advance(150, store=True)
    path = run.checkpoint(tmp_path / "g.npz")
    run.advance(150, store=True)
    back = Simulation.from_checkpoint(path)
    assert back.force_pass == force_pass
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


@pytest.mark.parametrize("force_pass", ["scatter", "records", "full"])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_sliced_ell_list_is_the_csr_list_relaid(device, name, force_pass):
    """The pair list as sliced ELL (``list_lanes=32``: slot k of row i at start[i] + 32 k, so a
    warp's k-th slots are contiguous) holds the same pairs in the same row order as CSR. The
    scatter and full passes sum in the same order, so on the CPU their runs are bit-identical (positions,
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
    if device == "cpu" and force_pass in ("scatter", "full"):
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
                     ({"list_lanes": 32, "cpu_threads": 2}, "cpu_threads"),
                     ({"force_pass": "full", "cpu_threads": 2}, "full.*cpu_threads")):
        with pytest.raises(Exception, match=what):
            Simulation(sc, x, v, **kw)


def _copies_equal(sim) -> int:
    """Every pair of a full list sits in both rows with its own copy of the springs: the copy in
    the partner's row must equal the owner's bit for bit (both rows evaluate the pair from the
    owner's side on the same operands). Returns the number of pairs checked."""
    n, lanes = sim.n, sim.list_lanes
    start = sim.pair_start.numpy()[: n + 1].astype(np.int64)
    cnt = np.diff(start) if lanes == 1 else sim.pair_cnt.numpy()[:n].astype(np.int64)
    own = sim.pair_ocnt.numpy()[:n].astype(np.int64)
    pj, hist = sim.pj.numpy(), sim.hist.numpy()
    rh = sim.rhist.numpy() if sim.features.epsd else None
    owned, copies = {}, {}
    for i in range(n):
        for k in range(cnt[i]):
            c = start[i] + lanes * k
            j = int(pj[c])
            if k < own[i]:
                owned[(i, j)] = c
            else:
                copies[(j, i)] = c
    assert owned.keys() == copies.keys(), "each owned pair has exactly one copy in its partner's row"
    for key, c in owned.items():
        q = copies[key]
        assert hist[c].tobytes() == hist[q].tobytes(), key
        if rh is not None:
            assert rh[c].tobytes() == rh[q].tobytes(), key
    return len(owned)


def _equal_radii_pile():
    """The dashpot pile with one radius: ownership between equal radii follows the row order,
    which the cell sort changes at every rebuild (the springs' orientation flips with it)."""
    sc, x, v, g = _linear_dashpot3()
    return replace(sc, radius=np.full(sc.count, 1.0e-3)), x, v, g


@pytest.mark.parametrize("lanes", [1, 32])
@pytest.mark.parametrize("name", ["hertz_epsd_local_vibrating", "equal_radii"])
def test_full_list_keeps_both_copies_equal_and_is_scatter(device, name, lanes):
    """The full list through rebuilds (history carried over into both rows, negated where
    equal radii changed owner): both copies of every pair's tangential and rolling springs stay
    equal, and the run is the scatter run up to summation order."""
    make = _equal_radii_pile if name == "equal_radii" else SCENES[name]
    a = _sim(make, "scatter", device)
    b = _sim(make, "full", device, list_lanes=lanes)
    a.advance(400, store=True)
    b.advance(400, store=True)
    assert b.features.full_list and b.rebuild_count > 2
    assert _copies_equal(b) == b.n_pairs > 0
    assert a.n_pairs == b.n_pairs and a.rebuild_count == b.rebuild_count
    assert np.abs(b.hist.numpy()).max() > 0, "the springs carry load"
    assert_same_run_up_to_rounding(a, b)
    ca, cb = a.contacts(), b.contacts()
    assert len(ca["i"]) == len(cb["i"]) > 0


def _flipping_pair(device, force_pass):
    """Two equal discs in a sliding contact, rising through a row boundary of the neighbour grid
    so that the cell sort puts them in the other order while they touch: the pair's owner (equal
    radii: the later row) changes at a rebuild and its springs must change orientation with it."""
    r = 1.0e-3
    law = LinearContact(kn=1e3, kt=1e3, damping_ratio=0.05, friction=0.5)
    sc = Scene(dim=2, radius=np.full(2, r), density=2500.0, contact=law, domain=domain([0, 0], [0.05, 0.05]),
               gravity=np.zeros(2))
    probe = Simulation(sc, np.array([[0.01, 0.01], [0.02, 0.01]]), device=device, precision="float64")
    cell = 1.0 / np.asarray(probe._inv_cell, float)
    xb, yb = 5 * cell[0], 5 * cell[1]  # a column and a row boundary of the grid
    nrm = np.array([0.985, -0.14]) / np.hypot(0.985, -0.14)  # B (left, higher) -> A (right, lower)
    tan = np.array([-nrm[1], nrm[0]])
    mid = np.array([xb, yb - 0.3 * r])  # A below the row boundary, B above it
    x = np.array([mid + 0.995 * r * nrm, mid - 0.995 * r * nrm])
    v = np.array([0.05 * tan, -0.05 * tan]) + np.array([0.0, 0.3])  # slip along the tangent, both rising
    v[0] -= 0.004 * nrm  # closing slowly: the contact lasts
    v[1] += 0.004 * nrm
    return Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.01, force_pass=force_pass)


def test_full_list_flips_the_springs_with_the_owner(device, monkeypatch):
    """The one case the carry-over must negate: equal radii whose row order changes while they
    touch (the full list looks each copy up in its own old row and negates it when the pair's
    owner changed). The run equals the scatter run, whose carry-over negates in the same case.
    (The scatter run books per contact, as the full pass does: the books in integrate differ from them
    by the construction's half step, test_books_in_integrate_are_the_contact_books.)"""
    monkeypatch.setenv("WARPDEM_BOOKS_IN_INTEGRATE", "0")
    a, b = _flipping_pair(device, "scatter"), _flipping_pair(device, "full")
    assert not a.features.books_in_integrate
    first = int(a.pid.numpy()[0])
    flipped = False
    for _ in range(40):
        a.advance(5, store=True)
        b.advance(5, store=True)
        owner_row = 0 if a.n_pairs == 0 else int(np.nonzero(np.diff(a.pair_start.numpy()[:3]))[0][0])
        flipped |= a.n_pairs == 1 and int(a.pid.numpy()[owner_row]) != first and bool(np.abs(a.hist.numpy()).max() > 0)
    assert flipped, "the test never reached the case it tests (a change of owner with a loaded spring)"
    assert_same_run_up_to_rounding(a, b)
    np.testing.assert_allclose(b.spins(), a.spins(), rtol=1e-9, atol=1e-12)


def test_books_in_integrate_are_the_contact_books(device, monkeypatch):
    """Change 64: the scatter pass's books in integrate (the dissipative forces' work from each particle's
    summed fd, fdt, tq and velocities) against the same pass booking the first half per contact, on the
    sliding, rising pair (float64; the pair's bulk speed 0.3 m/s is ~40x its normal one, so the particle
    sums cancel). The two differ by one term of the construction, whose force pass ran with v_0 before the
    kick to v_{-1/2} (per contact: -F_d . v_0 dt/2; in integrate: -F_d . v_{-1/2} dt/2): the difference is
    dt^2/4 sum_i (fd_i . a_i + fdt_i . a_i + tq_i alpha_i), constant from then on. It must equal that at every
    sample to float64 rounding of the books (1e-9 of them, as assert_same_run_up_to_rounding), and the
    trajectories must be the same to the bit (the books do not feed back)."""
    sims = []
    for flag in ("1", "0"):
        monkeypatch.setenv("WARPDEM_BOOKS_IN_INTEGRATE", flag)
        sims.append(_flipping_pair(device, "scatter"))
    a, b = sims
    assert a.features.books_in_integrate and not b.features.books_in_integrate
    dt = a.dt
    inv_m, inv_i = a.inv_m.numpy()[: a.n], a.inv_i.numpy()[: a.n]
    acc = a.f.numpy()[: a.n] * inv_m[:, None] + a.scene.gravity  # a_0 (no gravity here)
    alpha = a.tq.numpy()[: a.n] * inv_i
    off_d = dt * dt / 4 * float(np.sum(a.fd.numpy()[: a.n] * acc))
    off_f = dt * dt / 4 * float(np.sum(a.fdt.numpy()[: a.n] * acc) + np.sum(a.tq.numpy()[: a.n] * alpha))
    assert off_d != 0.0 and off_f != 0.0  # (the pair touches at the start: the term is there)
    for _ in range(40):
        a.advance(5, store=True)
        b.advance(5, store=True)
        if device == "cpu":
            np.testing.assert_array_equal(a.positions(), b.positions())
        da, db = a.diagnostics(), b.diagnostics()
        for key, off in (("damping_dissipated_J", off_d), ("friction_dissipated_J", off_f)):
            assert da[key] - db[key] == pytest.approx(off, rel=1e-6, abs=1e-9 * abs(db[key])), key
    assert db["damping_dissipated_J"] > 1e3 * abs(off_d)  # (the run dissipated: the books were compared)


def _size_ratio_10():
    """Discs of radii 0.3 to 3 mm falling into a box: the grid's cells follow the smallest
    (2 r_min + skin), so a small disc's larger partners lie several cells away."""
    lo, hi = np.zeros(2), np.array([0.04, 0.08])
    x, r = lattice_polydisperse(2, 60, lo, hi, 0.3e-3, 3e-3, seed=3)
    law = LinearContact(kn=1e6, kt=1e6, damping_ratio=0.5, friction=0.4)
    sc = Scene(dim=2, radius=r, density=2500.0, contact=law, walls=box_2d(lo, hi), domain=domain(lo - 0.01, hi + 0.01))
    v = np.random.default_rng(2).normal(0, 0.1, x.shape) + np.array([0.0, -1.0])  # thrown down into the box
    return sc, x, v, None


def test_full_list_rows_reach_their_largest_partners(device):
    """A full list's row holds every partner, also those larger than the particle itself, so a
    small particle's search must reach r_i + r_max + skin (the half list's owner, the larger
    one, needs only 2 r_i + skin): with a size ratio of 10 the rows and the run stay the
    scatter pass's."""
    a, b = _sim(_size_ratio_10, "scatter", device), _sim(_size_ratio_10, "full", device)
    a.advance(3000, store=True)
    b.advance(3000, store=True)
    ca = a.contacts()
    big_small = np.ptp(a.scene.radius[np.c_[ca["i"], ca["j"]]], axis=1) > 1.5e-3
    assert big_small.sum() > 0, "the test needs contacts between large and small discs"
    assert _copies_equal(b) == b.n_pairs == a.n_pairs
    assert_same_run_up_to_rounding(a, b)
