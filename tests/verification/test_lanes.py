"""Issue 8, change 102: the lane pass (``force_pass="lanes"``) is the scatter pass's law over eight
contacts at once.

Each lane does the scatter pass's arithmetic for its contact, operation for operation, so from one state
the two passes give every contact the same terms: the tangential springs, which are per contact and
summed nowhere, come out equal to the bit. The forces are summed in another order (a slice's k-th
contacts together, the walls after the pairs), so velocities agree to float32 rounding of those sums.
The scenes cover what the pass compiles: walls (a gate that opens), grains that leave the domain (their
radius at -1e30 for their last step), friction, the normal and tangential dashpots at the estimates with
their kick window, the unclipped normal force, periodic sides; in 2D (discs) and in 3D (spheres: three
records, the spins' cross products, the spring's projection onto the contact plane).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import (
    EPS32,
    Scene,
    Simulation,
    by_id,
    domain,
    lattice_polydisperse,
    list_slots,
    silo_2d,
)
from warpdem.engine import LinearContact, SceneError
from warpdem.engine import checkpoint as ckpt
from warpdem.engine.simulation import LANE_SORT
from warpdem.walls import Segment


def _silo():
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=0.4)
    sc, x, v, gauge = silo_2d(law)
    return sc, x, v, gauge


def _vibrated_silo():
    """The 2D silo with its whole container (gate, floor, sides) vibrating vertically, 0.1 mm at 50 Hz: the wall
    contacts' relative velocities, and with the books the walls' work and the books' share of it (change 104)."""
    from dataclasses import replace

    from warpdem.walls import Motion

    sc, x, v, gauge = _silo()
    shake = Motion((0.0, 0.0), (0.0, 1e-4), 50.0)
    return replace(sc, walls=tuple(replace(w, motion=shake) for w in sc.walls)), x, v, gauge


def _periodic():
    """A periodic strip of 300 mixed discs on a floor, falling and colliding at 0.3 m/s, the normal force
    unclipped (dashpot ratio 0.3), no tangential dashpot."""
    lo, hi = np.zeros(2), np.array([0.03, 0.06])
    x, r = lattice_polydisperse(2, 300, lo, hi, 0.4e-3, 0.6e-3, seed=2)
    law = LinearContact(kn=2e4, kt=2e4, damping_ratio=0.3, friction=0.5)
    sc = Scene(dim=2, radius=r, density=2500.0, contact=law, clip_normal=False,
               walls=(Segment((-1.0, 0.0), (1.0, 0.0), name="floor"),),
               domain=domain(lo - np.array([0.0, 0.01]), hi + 0.01, periodic=(True, False)))
    v = np.random.default_rng(3).normal(size=x.shape) * 0.3
    return sc, x, v, None


def _silo3():
    """A small 3D silo: 300 spheres of 0.8-1.1 mm falling at 0.8 m/s onto a floor with a circular hole
    (HoledPlane, hole radius 3.2 mm) between four side planes; the tangential dashpot on, so the lanes get
    all three records; the grains leave 1.2 mm under the floor."""
    from warpdem.walls import HoledPlane, Plane

    lo, hi = np.array([-0.008, -0.008, 0.0]), np.array([0.008, 0.008, 0.03])
    x, r = lattice_polydisperse(3, 300, lo, hi, 0.8e-3, 1.1e-3, seed=4)
    x[:, 2] += 0.3e-3
    law = LinearContact(kn=4e4, kt=4e4, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=0.4)
    walls = (HoledPlane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 3.2e-3, name="floor"),
             Plane((lo[0], 0, 0), (1, 0, 0)), Plane((hi[0], 0, 0), (-1, 0, 0)),
             Plane((0, lo[1], 0), (0, 1, 0)), Plane((0, hi[1], 0), (0, -1, 0)))
    sc = Scene(dim=3, radius=r, density=2500.0, contact=law, walls=walls,
               domain=domain(lo - np.array([0.002, 0.002, 1.2e-3]), hi + 0.01))
    v = np.random.default_rng(3).normal(0.0, 0.05, x.shape) + np.array([0.0, 0.0, -0.8])
    return sc, x, v, None


def _periodic3():
    """A 3D box periodic in x and y: 400 mixed spheres over a floor plane, colliding at 0.3 m/s, the normal force
    unclipped, no tangential dashpot (records A and B only)."""
    from warpdem.walls import Plane

    lo, hi = np.zeros(3), np.array([0.012, 0.012, 0.03])
    x, r = lattice_polydisperse(3, 400, lo, hi, 0.5e-3, 0.7e-3, seed=2)
    law = LinearContact(kn=2e4, kt=2e4, damping_ratio=0.3, friction=0.5)
    sc = Scene(dim=3, radius=r, density=2500.0, contact=law, clip_normal=False,
               walls=(Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), name="floor"),),
               domain=domain(lo - np.array([0.0, 0.0, 0.01]), hi + 0.01, periodic=(True, True, False)))
    v = np.random.default_rng(3).normal(size=x.shape) * 0.3
    return sc, x, v, None


SCENES = {"silo_2d": _silo, "vibrated_silo_2d": _vibrated_silo, "periodic_unclipped": _periodic,
          "silo_3d": _silo3, "periodic3_unclipped": _periodic3}
#: steps between the compared states (the 3D silo's grains take longer to reach the hole and leave)
EVERY = {"silo_3d": 600}


def _scatter8(make, device, books: bool):
    sc, x, v, gauge = make()
    return Simulation(sc, x, v, device=device, precision="float32", dt_fraction=0.2, gauge=gauge,
                      track_energy=books, list_lanes=8, list_sort=LANE_SORT)


@pytest.mark.parametrize("books", [False, True])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_lane_pass_gives_each_contact_the_scatter_pass_terms(device, name, books, tmp_path):
    """From the same state (a scatter run on the same 8-lane list, checkpointed every 150 steps), one step
    of each pass: the springs equal (to the bit on the CPU; on CUDA, where each lane op is a scalar loop
    compiled by NVRTC, to float32 rounding), the velocities to the rounding of the contact sums: a
    particle's force is a sum of <= ~8 float32 terms (relative error <= 8 eps each), so a velocity moves
    by <= 8 eps |F| dt / m, far below 1e-5 of the largest speed (the margin is ~100x). With the energy books
    (booked in integrate, change 64) the books after the step agree to 1e-9 relative: float64 sums of float32
    terms, the same terms (each contact's, to the bit on the CPU) summed in another order, and the dissipative
    forces in another order feed integrate's work terms: float32 rounding of one step's share (read after one
    more step, stored, in which integrate books the lane step's forces)."""
    a = _scatter8(SCENES[name], device, books)
    removed_seen = 0
    for k in range(7):
        a.advance(EVERY.get(name, 150))
        path = a.checkpoint(tmp_path / f"{k}.npz")
        b = ckpt.load(path, device=device, force_pass="lanes")
        assert b.force_pass == "lanes" and b.list_lanes == 8
        before = b.launched["forces"]  # (the counts travel in the checkpoint)
        b.advance(1)
        a.advance(1)
        assert b.launched["forces_lanes"] == 1 and b.launched["forces"] == before
        assert a.n == b.n and a.n_pairs == b.n_pairs > 0
        # (the pairs' slots: the padding's springs are the last list's in the scatter run, zeros in the lane run)
        slots = list_slots(a)
        np.testing.assert_array_equal(list_slots(b), slots)
        ha, hb = a.hist.numpy()[slots], b.hist.numpy()[slots]
        assert np.abs(ha).max() > 0  # (springs to compare: friction is on and contacts stick)
        if device == "cpu":
            np.testing.assert_array_equal(hb, ha)
        else:
            np.testing.assert_allclose(hb, ha, rtol=0, atol=64 * EPS32 * np.abs(ha).max())
        xa, va, wa = by_id(a, a.positions(), a.velocities(), a.spins())
        xb, vb, wb = by_id(b, b.positions(), b.velocities(), b.spins())
        vmax = np.abs(va).max()
        assert np.abs(vb - va).max() <= 1e-5 * vmax
        assert np.abs(wb - wa).max() <= 1e-5 * np.abs(wa).max()  # (the torque sums: as the forces')
        assert np.abs(xb - xa).max() <= 1e-5 * vmax * a.dt + 4 * EPS32 * np.abs(xa).max()
        if books:  # (one more step, stored: its integrate books the lane step's dissipative forces)
            a.advance(1, store=True)
            b.advance(1, store=True)
            da, db = a.diagnostics(), b.diagnostics()
            assert da["friction_dissipated_J"] > 0 and da["damping_dissipated_J"] > 0
            keys = ("friction_dissipated_J", "damping_dissipated_J", "energy_total_J")
            assert not a.features.wall_work or da["wall_work_J"] != 0.0  # (the walls moved grains in contact)
            for key in keys + (("wall_work_J",) if a.features.wall_work else ()):
                assert db[key] == pytest.approx(da[key], rel=1e-9), key
        removed_seen = max(removed_seen, a.removed_count)
    if "silo" in name:
        assert removed_seen > 0  # (the grains that left were in the last steps compared)


@pytest.mark.parametrize("name, steps", [("silo_2d", 400), ("silo_3d", 2000)])
def test_lane_run_restarts_bit_identical(tmp_path, name, steps):
    """A lane run checkpointed mid-flow and restored continues bit for bit (the lane records are made from
    the state every step; nothing of theirs is state; the sorted list's row order, pair_rows, is)."""
    sc, x, v, gauge = SCENES[name]()
    run = Simulation(sc, x, v, precision="float32", dt_fraction=0.2, gauge=gauge, track_energy=False,
                     force_pass="lanes")
    run.advance(600 if name == "silo_2d" else 2000)
    path = run.checkpoint(tmp_path / "l.npz")
    run.advance(steps)
    back = Simulation.from_checkpoint(path)
    assert back.force_pass == "lanes" and back.list_sort == LANE_SORT
    back.advance(steps)
    assert run.removed_count == back.removed_count > 0
    for get in ("ids", "positions", "velocities", "spins"):
        assert getattr(run, get)().tobytes() == getattr(back, get)().tobytes(), get
    assert run.hist.numpy().tobytes() == back.hist.numpy().tobytes()


def _switched_pair(name, threads, switch, flag, monkeypatch, tmp_path):
    """Two lane runs of scene ``name`` on ``threads`` threads with env ``switch`` = 0 and 1 (Features ``flag`` off and
    on), each through a checkpoint mid-run, a quarter run on and a restore in place (what the switch keeps from the
    last steps is then of another state), then the half run again, stored at its last step. Returns (off, on) after
    checking that they are the same run to the bit: rebuilds, removals, ids, positions, velocities, spins, pair and
    wall springs and the books."""
    steps = 2400 if name == "silo_3d" else 900
    runs = {}
    for val in ("0", "1"):
        monkeypatch.setenv(switch, val)
        sc, x, v, gauge = SCENES[name]()
        sim = Simulation(sc, x, v, precision="float32", dt_fraction=0.2, gauge=gauge, track_energy=True,
                         force_pass="lanes", cpu_threads=threads)
        assert getattr(sim.features, flag) == (val == "1")
        sim.advance(steps // 2)
        path = sim.checkpoint(tmp_path / f"{val}.npz")
        sim.advance(steps // 4)
        ckpt.restore(sim, path)
        sim.advance(steps // 2, store=True)
        runs[val] = sim
    a, b = runs["0"], runs["1"]
    assert a.rebuild_count == b.rebuild_count > 2
    if "silo" in name:
        assert a.removed_count == b.removed_count > 0
    _assert_same_run(a, b)
    return a, b, steps


def _assert_same_run(a, b):
    """Two runs' states the same to the bit: ids, positions, velocities, spins, pair and wall springs, the books."""
    for get in ("ids", "positions", "velocities", "spins"):
        assert getattr(a, get)().tobytes() == getattr(b, get)().tobytes(), get
    for arr in ("hist", "whist"):
        assert getattr(a, arr).numpy().tobytes() == getattr(b, arr).numpy().tobytes(), arr
    da, db = a.diagnostics(), b.diagnostics()
    for key in ("damping_dissipated_J", "friction_dissipated_J", "energy_total_J") + (
            ("wall_work_J",) if a.features.wall_work else ()):
        assert da[key] == db[key], key


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("name", ["silo_2d", "vibrated_silo_2d", "periodic_unclipped", "silo_3d"])
def test_integrate_writes_the_records_the_packing_pass_would(name, threads, monkeypatch, tmp_path):
    """Change 108: integrate writes the lane records of the state it leaves (Features.lane_pack, the CPU's
    default), so the lane pass packs them itself only where the rows changed since: after a rebuild (reordered,
    grains removed) and after a restore. The records are the packing pass's to the bit, so the run is too: the
    same positions, velocities, spins, springs and books with and without it (WARPDEM_LANE_PACK=0), through
    rebuilds, grains that leave, walls that move, periodic sides and a restore in place mid-run, on one and two
    threads. The packing pass then runs at most once a rebuild (and once at the start and at the restore)."""
    a, b, steps = _switched_pair(name, threads, "WARPDEM_LANE_PACK", "lane_pack", monkeypatch, tmp_path)
    lanes_b = b.launched["forces_lanes"]
    assert a.launched["pack_lanes"] == a.launched["forces_lanes"] == lanes_b == steps - 1  # (restored; 1 store)
    assert b.launched["pack_lanes"] <= b.rebuild_count + 2 < lanes_b


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("name", ["silo_2d", "vibrated_silo_2d", "periodic_unclipped", "silo_3d"])
def test_the_walls_only_pass_over_its_rows_is_the_pass_over_every_row(name, threads, monkeypatch, tmp_path):
    """Change 109: the lane pass's walls-only pass runs over the rows that have wall candidates alone
    (Features.wall_rows, the CPU's default; a list made from the wall list after each rebuild, added grain and
    restore), not a thread a row that returns where a row has none. Each row's wall terms are the same code, so
    the run is the same to the bit with and without it (WARPDEM_WALL_ROWS=0): positions, velocities, spins,
    springs, wall springs and books, through rebuilds, grains that leave, moving walls, periodic sides and a
    restore in place mid-run, on one and two threads. The list is every row with a candidate and no other."""
    _, b, _ = _switched_pair(name, threads, "WARPDEM_WALL_ROWS", "wall_rows", monkeypatch, tmp_path)
    ws = b.wall_start.numpy()[: b.n + 1]
    rows = np.flatnonzero(np.diff(ws))
    assert 0 < rows.size < b.n // 2  # (most rows touch no wall: the pass the list saves)
    assert b._wrows_m == rows.size and (b._wrows.numpy()[: b._wrows_m] == rows).all()


def test_the_lane_threads_run_the_walls_too(monkeypatch, tmp_path):
    """Change 110: on two threads the walls-only pass's rows (change 109) run in the lane pass's section, each
    thread's wall rows after its pairs and, for thread 1, after thread 0's last pairs (the only ones that write
    its first rows). Each row still gets its pairs' terms, then its walls', so the run is the one with the walls
    after the section on the host's thread (Simulation.FUSED_WALLS off), to the bit: the seed hopper at 3,000
    discs filling, a restore in place, the gate open, grains leaving. Both threads have wall rows (the side
    walls run through every block)."""
    from warpdem.config import default_config_path, load_config
    from warpdem.run import build_simulation

    runs = {}
    for fused in (False, True):
        monkeypatch.setattr(Simulation, "FUSED_WALLS", fused)
        cfg = load_config(default_config_path(), ['numerics.device="cpu"', "numerics.cpu_threads=2",
                                                  "particles.count=3000"])
        sim = build_simulation(cfg, device="cpu")[0]
        sim.advance(1000)
        path = sim.checkpoint(tmp_path / f"{fused}.npz")
        sim.advance(300)
        ckpt.restore(sim, path)
        sim.advance(700)
        sim.set_wall_active("gate", False)
        sim.advance(8000, store=True)
        runs[fused] = sim
    a, b = runs[False], runs[True]
    assert b._chunks is not None and len(b._wrows_t) == 2 and all(w.shape[0] > 0 for w in b._wrows_t)
    assert a._wrows_t == [] and a.rebuild_count == b.rebuild_count > 20
    assert a.removed_count == b.removed_count > 0
    _assert_same_run(a, b)
    assert a.launched["forces_walls"] == b.launched["forces_walls"] > 0


def test_lane_run_output_steps_take_the_scatter_pass():
    """A step that stores the contacts (an output step) runs the scatter pass, for its per-contact records and
    diagnostics; every other step the lanes."""
    sc, x, v, gauge = _silo()
    run = Simulation(sc, x, v, precision="float32", dt_fraction=0.2, gauge=gauge, track_energy=False,
                     force_pass="lanes")
    s0, l0 = run.launched["forces_store"], run.launched["forces_lanes"]
    run.advance(300, store=True)
    assert run.launched["forces_store"] - s0 == 1 and run.launched["forces_lanes"] - l0 == 299
    assert run.launched["forces"] == 0
    assert run.diagnostics()["contacts"] > 0


@pytest.mark.parametrize(
    "change, why",
    [
        ({"precision": "float64"}, "precision = 'float64'"),
        ({"contact": "rolling"}, "rolling resistance"),
        ({"list_lanes": 32}, "list_lanes = 32"),
    ],
)
def test_lane_pass_refuses_what_it_does_not_cover(change, why):
    sc, x, v, gauge = _silo()
    kw = {"precision": "float32", "track_energy": False}
    if change.get("contact") == "rolling":
        from dataclasses import replace

        sc = replace(sc, contact=LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4,
                                               rolling_friction=0.05))
    else:
        kw.update(change)
    with pytest.raises(SceneError, match="force_pass 'lanes' does not cover: .*" + why.replace("(", r"\(")):
        Simulation(sc, x, v, gauge=gauge, force_pass="lanes", **kw)


@pytest.mark.parametrize("one_advance", [True, False], ids=["force_pass", "rebuild"])
@pytest.mark.parametrize("contact", ["pair", "wall"])
def test_the_lane_pass_books_a_contact_cut_by_a_leaving_particle(device, contact, one_advance):
    """The energy books close across a contact cut as a grain leaves (tests/verification/test_cut_contacts.py's
    scenes, float32): a pair contact's elastic energy booked by the lane pass (kernels.pair_cut_energy through the
    force accumulator of the one that left), a wall contact's by the walls-only pass after it, which runs with the
    books in integrate here. Tolerance 1e-2 E_c, as for the scatter pass in float32 (float32 positions move the
    contact's energy by ~4e-4 E_c a step)."""
    from tests.verification.test_cut_contacts import _pair_scene, _run, _wall_scene

    sc, x, v, w = (_pair_scene if contact == "pair" else _wall_scene)(2, "linear")
    e0, e1, e_el, left = _run(sc, x, v, w, device, one_advance, 250 if contact == "pair" else 100,
                              precision="float32", force_pass="lanes")
    assert left == 1 and e_el > 1e-7
    assert abs(e1 - e0) < 1e-2 * e_el, (e1 - e0, e_el)


def _two_discs(kn: float):
    from warpdem.walls import Domain

    r = 2e-3
    sc = Scene(dim=2, radius=np.full(2, r), density=2500.0, contact=LinearContact(kn=kn, damping_ratio=0.0),
               domain=Domain([-1.0, -1.0], [1.0, 1.0]), gravity=np.zeros(2))
    return sc, r


def test_the_lane_pass_guard_stops_a_pair_pushed_through(tmp_path):
    """The overlap guard in the lanes: two discs meeting head-on at 2 x 10 m/s with kn = 1e5 N/m (v / omega0 > r:
    the contact is too soft for the speed) stop the run at the step their overlap passes 0.4 d, naming one of
    them, as the scatter pass does (tests/stability/test_stability_impacts.py: a disc on a wall)."""
    from warpdem.engine import SimulationError

    sc, r = _two_discs(1e5)
    x, v = [[-1.001 * r, 0.0], [1.001 * r, 0.0]], [[10.0, 0.0], [-10.0, 0.0]]
    stopped = {}
    for fp in ("lanes", "scatter"):
        sim = Simulation(sc, x, v, precision="float32", track_energy=False, force_pass=fp, state_dir=tmp_path / fp)
        with pytest.raises(SimulationError, match="overlaps a neighbour or a wall by more than 0.4"):
            sim.advance(2000)
        assert sim.launched["forces_lanes" if fp == "lanes" else "forces"] >= 1  # (the pass that ran found it)
        assert abs(sim.positions()[:, 0]).max() < r  # (stopped in the collision, not after it)
        stopped[fp] = sim.step_count
    assert stopped["lanes"] == stopped["scatter"]  # (the same contact: the same step)


def test_an_overlapping_pair_relaxes_with_the_books_closed_in_lanes():
    """Two discs created 0.2 d into each other, no damping (tests/stability/test_stability_impacts.py's case, in
    float32 with the lane pass): they fly apart with the elastic energy 0.5 kn delta^2 as kinetic energy, the total
    kept to 1e-3 (the leapfrog's own error: 4e-4 measured in float64) and the momentum zero to float32 rounding."""
    import math

    kn = 1e5
    sc, r = _two_discs(kn)
    x0 = 0.8 * r
    sim = Simulation(sc, [[-x0, 0.0], [x0, 0.0]], precision="float32", max_overlap_error=None, force_pass="lanes",
                     max_overlap_warn=1.0)
    d0 = sim.diagnostics()
    m = 2500.0 * math.pi * r * r
    sim.run_until(20 * math.pi / math.sqrt(kn / (0.5 * m)), store=True)
    assert sim.launched["forces_lanes"] > 100
    d = sim.diagnostics()
    xs, vs = by_id(sim, sim.positions(), sim.velocities())
    assert xs[0, 0] < -r and xs[1, 0] > r and d["contacts"] == 0
    assert abs(d["energy_total_J"] / d0["energy_total_J"] - 1.0) < 1e-3
    delta = 0.4 * r
    assert vs[1, 0] == pytest.approx(math.sqrt(0.5 * kn * delta**2 / m), rel=1e-3)
    assert abs(vs[0, 0] + vs[1, 0]) <= 16 * EPS32 * abs(vs[1, 0])


@pytest.mark.parametrize("dim, n", [(2, 3000), (3, 6000)])
def test_the_lane_pass_on_two_threads(tmp_path, dim, n):
    """The CPU threads run the lane pass over window-aligned blocks of rows (Simulation._plan_chunks: a block's
    first and last rows apart from the rest, so that no two threads write one particle at once; every cut on an
    edge of the sorted list's windows, so a block's slices hold its own rows). Two runs on two threads are the
    same to the bit; from one state a step on two threads gives every contact the springs of a step on one (to
    the bit: the same per-contact terms), the force sums in another order (velocities to float32 rounding, as
    against the scatter pass)."""
    from warpdem import bench

    runs = [bench.build(dim, n, "cpu", "float32", track_energy=True, force_pass="lanes", cpu_threads=t)
            for t in (2, 2)]
    for r in runs:
        r.advance(120)
    assert runs[0]._chunks is not None and len(runs[0]._chunks) == 2  # (threaded: a plan of two programs)
    assert all(step[1] % LANE_SORT == 0 for prog in runs[0]._chunks for step in prog if step[0] == "rows")
    assert runs[0].x.numpy().tobytes() == runs[1].x.numpy().tobytes()
    assert runs[0].hist.numpy().tobytes() == runs[1].hist.numpy().tobytes()
    path = runs[0].checkpoint(tmp_path / "t.npz")
    one = ckpt.load(path, cpu_threads=1)
    two = ckpt.load(path, cpu_threads=2)
    one.advance(1)
    two.advance(1)
    assert two._chunks is not None and one._chunks is None
    np.testing.assert_array_equal(two.hist.numpy(), one.hist.numpy())
    v1, v2 = by_id(one, one.velocities())[0], by_id(two, two.velocities())[0]
    assert np.abs(v2 - v1).max() <= 1e-5 * np.abs(v1).max()


def test_the_lane_list_orders_its_rows_by_count():
    """The lane pass's list (change 103) orders the rows of each window of LANE_SORT rows by their pair counts,
    largest first, rows of one count in index order, and lays a slice out over the rows so ordered: each window's
    positions hold exactly its rows, start[row] is its slice's start plus its lane, every row's slots are where
    the scatter pass reads them (the comparisons above), and the slices carry little padding: the 3D silo's half
    list (the larger sphere owns a pair, so counts run from 0 to ~17) padded less than 1.3x, against more than 1.5x
    with the rows as they come."""
    sc, x, v, _ = _silo3()
    lists = {}
    for srt in (LANE_SORT, 0):
        sim = Simulation(sc, x, v, precision="float32", dt_fraction=0.2, track_energy=False, list_lanes=8,
                         list_sort=srt)
        sim.advance(1500)
        n = sim.n
        cnt = sim.pair_cnt.numpy()[:n].astype(np.int64)
        start = sim.pair_start.numpy()[: n + 1].astype(np.int64)
        lists[srt] = start[n] / cnt.sum()
        if srt:
            rows = sim.pair_rows.numpy()[:n]
            for w0 in range(0, n, LANE_SORT):
                win = np.arange(w0, min(w0 + LANE_SORT, n))
                want = win[np.lexsort((win, -cnt[win]))]  # (count descending, then index)
                np.testing.assert_array_equal(rows[win], want)
            pos = np.arange(n)
            slice_start = {}
            for p in range(0, n, 8):  # a slice's start: its lane 0's row's start
                slice_start[p // 8] = start[rows[p]]
            np.testing.assert_array_equal(start[rows], [slice_start[p // 8] + p % 8 for p in pos])
    assert lists[LANE_SORT] < 1.3 < 1.5 < lists[0], lists


@pytest.mark.parametrize("kw", [{"list_lanes": 8, "list_sort": 12}, {"list_sort": 64}, {"list_sort": -8},
                                {"list_lanes": 8, "list_sort": True}])
def test_list_sort_refuses_what_is_not_a_window_of_slices(kw):
    sc, x, v, gauge = _silo()
    with pytest.raises(SceneError, match="list_sort must be 0 or, with a sliced list"):
        Simulation(sc, x, v, gauge=gauge, precision="float32", **kw)


@pytest.mark.parametrize("force_pass", ["lanes", "scatter"])
def test_moving_walls_on_two_threads(force_pass, tmp_path):
    """The CPU threads with moving walls and the books (change 105): thread t >= 1 books its rows' wall work into
    a slot of its own, folded into the wall-work book after each force pass in thread order, so no two threads add
    to one word (the scatter pass's walls are in its blocks; the lane pass's walls-only pass after its threaded
    pairs runs on one thread). 5,000 discs thrown at 0.3 m/s in a box whose floor and sides vibrate (0.2 mm at
    50 Hz): two runs on two threads are the same to the bit, wall work included, and (scatter) thread 1's rows
    book wall work in their slot (the sides reach every height). From one state, a step on two threads books the
    wall work of a step on one to the rounding of the float64 sums in another order (rel 1e-12; the velocities to
    float32 rounding of the force sums, as above)."""
    from dataclasses import replace

    from tests.verification.helpers import box_2d
    from warpdem.walls import Motion

    lo, hi = np.zeros(2), np.array([0.06, 0.16])
    x, r = lattice_polydisperse(2, 5000, lo, hi, 0.4e-3, 0.6e-3, seed=7)
    v = np.random.default_rng(3).normal(size=x.shape) * 0.3
    shake = Motion((0.0, 0.0), (0.0, 2e-4), 50.0)
    walls = tuple(replace(w, motion=shake) for k, w in enumerate(box_2d(lo, hi)) if k != 2)  # (no lid)
    law = LinearContact(kn=2e4, kt=2e4, damping_ratio=0.2, friction=0.4)
    sc = Scene(dim=2, radius=r, density=2500.0, contact=law, walls=walls, domain=domain(lo - 0.01, hi + 0.01))
    runs = [Simulation(sc, x, v, device="cpu", precision="float32", dt_fraction=0.2, force_pass=force_pass,
                       cpu_threads=2) for _ in range(2)]
    for r_ in runs:
        assert r_._ww_slots is not None
        r_.advance(400)
    assert runs[0]._chunks is not None and len(runs[0]._chunks) == 2 and runs[0]._rows is not None
    assert runs[0].x.numpy().tobytes() == runs[1].x.numpy().tobytes()
    assert runs[0].wall_work.numpy()[0] == runs[1].wall_work.numpy()[0] != 0.0
    path = runs[0].checkpoint(tmp_path / "w.npz")
    one = ckpt.load(path, cpu_threads=1)
    two = ckpt.load(path, cpu_threads=2)
    w0 = float(two.wall_work.numpy()[0])
    seen = []
    fold = two._fold_wall_work

    def spy():
        seen.append(float(two._ww_np[0, 0]))
        fold()

    two._fold_wall_work = spy
    one.advance(1)
    two.advance(1)
    assert one._chunks is None and seen
    assert (seen[-1] != 0.0) == (force_pass == "scatter")  # (thread 1's rows booked wall work in their slot)
    d1, d2 = float(one.wall_work.numpy()[0]) - w0, float(two.wall_work.numpy()[0]) - w0
    assert d1 != 0.0 and d2 == pytest.approx(d1, rel=1e-12, abs=1e-12 * abs(w0))
    v1, v2 = by_id(one, one.velocities())[0], by_id(two, two.velocities())[0]
    assert np.abs(v2 - v1).max() <= 1e-5 * np.abs(v1).max()
