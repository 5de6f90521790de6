"""Issue 3, item 10 (and the numerics list): feature pruning, the time-step guard, removal of
particles that leave the domain, the neighbour list against brute force (1:10 sizes), history
carried across neighbour rebuilds, the NaN guard.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from tests.verification.helpers import (
    Scene,
    Simulation,
    box_2d,
    box_3d_planes,
    domain,
    lattice_polydisperse,
    linear,
)
from warpdem.engine import LinearContact, SceneError, SimulationError
from warpdem.walls import Segment


def _pile(dim: int, n: int, mu: float, walls: bool, seed: int = 1, zeta: float = 0.3, zeta_t: float = 0.0):
    """n polydisperse particles (r in [0.8, 1.2] mm) on a loose lattice in a 20 mm wide box, gravity."""
    lo = np.zeros(dim)
    hi = np.full(dim, 0.02)
    hi[-1] = 0.08
    x, r = lattice_polydisperse(dim, n, lo, hi, 0.8e-3, 1.2e-3, seed)
    w = (box_2d(lo, hi) if dim == 2 else box_3d_planes(lo, hi)) if walls else ()
    kn = 2.5e5 if dim == 2 else 333.0
    sc = Scene(dim=dim, radius=r, density=2500.0, contact=linear(kn, zeta, mu, zeta_t=zeta_t),
               domain=domain(lo - 0.01, hi + 0.01),
               walls=w)
    return sc, x


# ----------------------------------------------------------------------------- feature pruning
@pytest.mark.parametrize("dim", [2, 3])
def test_frictionless_allocates_no_history_and_no_spin(device, dim):
    sc, x = _pile(dim, 60, 0.0, True)
    v = np.random.default_rng(2).normal(size=x.shape) * 0.3  # collisions from the start
    sim = Simulation(sc, x, v, device=device)
    sim.advance(400)
    assert not sim.features.friction and not sim.features.spin
    assert sim.n_pairs > 0 and sim.n_wall_contacts > 0, "candidate pairs exist"
    for name in ("hist", "old_hist", "whist", "old_whist", "w", "tq", "inv_i", "w_sync", "e_fric", "fdt", "tdt"):
        assert getattr(sim, name).shape[0] == 0, name
    assert np.all(sim.spins() == 0.0)
    # control: the same scene with friction does allocate them
    sc_f, _ = _pile(dim, 60, 0.5, True)
    sim_f = Simulation(sc_f, x, v, device=device)
    sim_f.advance(400)
    assert sim_f.hist.shape[0] >= sim_f.n_pairs > 0 and sim_f.whist.shape[0] >= sim_f.n_wall_contacts > 0
    assert sim_f.w.shape[0] >= sim_f.n and np.any(sim_f.spins() != 0.0)
    # the books' torque is tq itself: the own-side torque book tdt exists only with the contact books
    assert sim_f.features.track_energy and sim_f.tdt.shape[0] == 0 and sim_f.fdt.shape[0] >= sim_f.n
    sim_c = Simulation(sc_f, x, v, device=device, books="contact")
    assert sim_c.tdt.shape[0] >= sim_c.n


@pytest.mark.parametrize("dim", [2, 3])
def test_no_walls_launches_no_wall_kernel(device, dim):
    sc, x = _pile(dim, 60, 0.5, False)
    sim = Simulation(sc, x, device=device, precision="float64")
    sim.advance(2000)  # falls out of the open box: rebuilds and removals happen
    assert sim.rebuild_count >= 3
    assert not sim.features.walls
    assert "wall_search" not in sim.launched
    assert sim.cw.shape[0] == 0 and sim.wall_force.shape[0] == 0
    sc_w, _ = _pile(dim, 60, 0.5, True)
    sim_w = Simulation(sc_w, x, device=device)
    sim_w.advance(10)
    assert sim_w.launched["wall_search"] >= 2  # control (count + fill at every rebuild)


def test_kernels_are_made_on_first_use_under_their_config(monkeypatch):
    """A feature set's kernels are made (parsed, hashed: ~10 ms each) when first used, so a scene
    builds only those it launches; one made later still gets the Warp config its set was built
    under (the deterministic mode is copied into a module when the module is created)."""
    from warpdem.engine.checkpoint import deterministic_kernels
    from warpdem.engine.kernels import build_kernels

    sc, x = _pile(2, 60, 0.5, True)
    sim = Simulation(sc, x, precision="float64", force_pass="scatter")
    feat = sim.features
    k = build_kernels.__wrapped__(feat)  # a fresh set, not the cached one other tests share
    made = {n for n, v in vars(k).items() if isinstance(v, wp.Kernel)}
    assert made == set(), made
    assert k.forces is k.forces and {n for n, v in vars(k).items() if isinstance(v, wp.Kernel)} == {"forces"}
    with pytest.raises(AttributeError):
        _ = k.no_such_kernel
    det = deterministic_kernels(feat, wp.DeterministicMode.RUN_TO_RUN, 64)
    assert wp.config.deterministic != wp.DeterministicMode.RUN_TO_RUN  # (restored after the build)
    assert det.forces_store.module.options["deterministic"] == wp.DeterministicMode.RUN_TO_RUN
    assert k.forces_store.module.options["deterministic"] != wp.DeterministicMode.RUN_TO_RUN
    # a scatter-pass run never makes the other passes' kernels (a cleared cache: a fresh set)
    build_kernels.cache_clear()
    run = Simulation(sc, x, precision="float64", force_pass="scatter")
    run.advance(300, store=True)
    made = {n for n, v in vars(run.k).items() if isinstance(v, wp.Kernel)}
    assert {"integrate", "forces", "forces_store", "pair_search", "wall_search"} <= made, made
    unused = {"forces_full", "forces_gather", "forces_records", "pair_forces", "rev_count", "book_flush"}
    assert not made & unused, made & unused


# ----------------------------------------------------------------------------- time step guard
def test_time_step_above_stability_limit_is_refused(device):
    sc, x = _pile(2, 20, 0.4, True, zeta=0.0)
    m = sc.mass.min()
    k = int(np.argmin(sc.mass))
    r, inertia = sc.radius[k], sc.inertia[k]
    c = sc.contact
    # 2/omega_max over the modes of the lightest particle: pair and wall, normal and tangential
    # (tangential drives spin too: kt (1/m + r^2/I))
    w2 = max(2 * c.kn / m, c.kn / m, 2 * c.kt * (1 / m + r * r / inertia), c.kt * (1 / m + r * r / inertia))
    limit = 2.0 / math.sqrt(w2)
    assert math.isclose(sc.critical_time_step(), limit, rel_tol=1e-12)
    with pytest.raises(SceneError, match=f"{limit:.4g}"):
        Simulation(sc, x, device=device, dt=1.01 * limit)
    ok = Simulation(sc, x, device=device, dt=0.99 * limit)
    assert ok.dt == 0.99 * limit and ok.dt_critical == pytest.approx(limit, rel=1e-12)
    assert Simulation(sc, x, device=device, dt=1.01 * limit, allow_unstable_dt=True).dt == 1.01 * limit


def test_time_step_above_damped_stability_limit_is_refused(device):
    """Dashpots lower the stable step (explicit velocity estimate, warpdem.engine.laws): the limit is
    min over the damped modes of stable_omega_dt(zeta)/omega; the tangential mode's ratio carries
    the spin factor sqrt(m (1/m + r^2/I))."""
    from warpdem.engine.laws import stable_omega_dt

    sc, x = _pile(2, 20, 0.4, True, zeta=0.3, zeta_t=0.5)
    m = sc.mass.min()
    k = int(np.argmin(sc.mass))
    rot = 1 / m + sc.radius[k] ** 2 / sc.inertia[k]
    c = sc.contact
    zt = 0.5 * math.sqrt(rot * m)
    modes = [(2 * c.kn / m, 0.3), (c.kn / m, 0.3), (2 * c.kt * rot, zt), (c.kt * rot, zt)]
    limit = min(stable_omega_dt(z) / math.sqrt(w2) for w2, z in modes)
    assert math.isclose(sc.damped_time_step_limit(), limit, rel_tol=1e-12)
    assert limit < sc.critical_time_step()
    assert stable_omega_dt(0.0) == 2.0 and stable_omega_dt(0.7) == pytest.approx(0.641, abs=2e-3)
    with pytest.raises(SceneError, match=f"{limit:.4g}"):
        Simulation(sc, x, device=device, dt=1.01 * limit)
    assert Simulation(sc, x, device=device, dt=0.99 * limit).dt_damped_limit == pytest.approx(limit, rel=1e-12)


# ----------------------------------------------------------------------------- removal
def test_particles_leaving_the_domain_are_counted_and_removed(device):
    """Ten spinning discs in free flight (gravity on, no walls, paths that never cross); four
    leave through four different faces (one by falling through the floor); a periodic axis
    never removes."""
    n = 10
    sc = Scene(
        dim=2, radius=np.full(n, 1e-3), density=2500.0, contact=linear(1e4, 0.0, 0.5),
        domain=domain((0.0, 0.0), (0.1, 0.1), (False, False)),
    )
    x = np.column_stack([np.linspace(0.01, 0.09, n), np.full(n, 0.05)])
    v = np.zeros((n, 2))
    v[0] = (-1.0, 0.0)  # out at x = 0 after 0.01 s
    v[3] = (2.0, 1.2)  # out at x = 0.1 after 0.03 s, rising clear of the row
    v[6] = (0.0, 1.5)  # out at the top after 0.04 s
    v[9] = (0.0, -2.0)  # out at the floor after 0.02 s
    v[[1, 2, 4, 5, 7, 8]] = (0.0, 0.05)  # the rest stay inside for 0.06 s (g = 9.81 m/s^2)
    spins = np.linspace(-50.0, 50.0, n)  # [rad/s]: rotational energy must leave with them
    sim = Simulation(sc, x, v, spins, device=device, precision="float64")
    e0 = sim.diagnostics()["energy_total_J"]
    sim.run_until(0.06, store=True)
    gone = np.sort(np.concatenate(sim.removed_ids))
    assert sim.removed_count == 4 and list(gone) == [0, 3, 6, 9]
    assert sim.n == 6 and sorted(sim.ids()) == [1, 2, 4, 5, 7, 8]
    assert sim.removed_mass == pytest.approx(4 * float(sc.mass[0]), rel=1e-12)
    assert sim.diagnostics()["removed"] == 4.0
    # the books keep what left: total energy (incl. kinetic, rotational and potential energy
    # carried out) is conserved to rounding, since leapfrog is exact for constant gravity (the
    # half-step velocity booked instead of the synchronised one would be off by m v.g dt/2: 4e-5)
    assert sim.diagnostics()["energy_total_J"] == pytest.approx(e0, rel=1e-12)
    # periodic along x: nothing is removed there
    sc_p = Scene(
        dim=2, radius=np.full(n, 1e-3), density=2500.0, contact=linear(1e4),
        domain=domain((0.0, 0.0), (0.1, 0.1), (True, False)), gravity=np.zeros(2),
    )
    vp = np.zeros((n, 2))
    vp[:, 0] = np.linspace(-3.0, 3.0, n)
    # (the discs collide at up to 6 m/s through soft contacts, deeper than the overlap guard
    # allows; only the books are checked here)
    sim_p = Simulation(sc_p, x, vp, device=device, max_overlap_error=None)
    sim_p.run_until(0.05)
    assert sim_p.removed_count == 0 and sim_p.n == n
    assert np.all((sim_p.positions()[:, 0] >= 0.0) & (sim_p.positions()[:, 0] < 0.1))



@pytest.mark.parametrize(("rolling", "force_pass"), [("none", "scatter"), ("epsd", "scatter"), ("none", "full"),
                                                     ("none", "gather")])
def test_a_particle_that_left_is_out_of_every_contact_until_removed(device, rolling, force_pass):
    """A disc leaving through the floor is not removed at once: it is frozen, its radius negated
    (then GONE_RADIUS), out of every contact, until the next rebuild or the last step of the advance
    (so it forces no rebuild of its own; kernels.integrate, change 80). Disc B rides on disc A
    (overlap 0.1 r) as both fall out at 0.5 m/s: once A is out, B must move as if A were gone.
    One advance of 1800 steps (A removed at its end) against 1800 advances of one step (A
    removed at the step after it left, as before change 80): the same B, bit for bit on the
    CPU, the same books, and fewer rebuilds. With A still pushing, B would run into A's frozen
    centre (the overlap guard stops the run). A wall 0.2 r beside both is a candidate of A's
    after it left (with EPSD rolling resistance the wall law at A's radius would not be finite:
    the books would turn NaN). The scatter pass tests the pair inline, the full and the gather
    passes through pair_eval."""
    r = 1e-3
    law = LinearContact(kn=1e4, damping_ratio=0.1, friction=0.5, rolling_friction=0.1 if rolling == "epsd" else 0.0)
    sc = Scene(
        dim=2, radius=np.full(2, r), density=2500.0, contact=law,
        domain=domain((-0.01, 0.0), (0.01, 0.02), (False, False)),
        walls=(Segment([-2.2 * r, -0.01], [-2.2 * r, 0.02], name="side"),),
        **({"rolling_model": "epsd"} if rolling == "epsd" else {}),
    )
    x = np.array([[-r, 0.2 * r], [-r, 2.1 * r]])  # (0.2 r from the wall: a candidate, not a contact)
    v = np.array([[0.0, -0.5], [0.0, -0.5]])
    kw = {"device": device, "precision": "float32", "dt": 2e-6, "track_energy": True, "force_pass": force_pass}
    one, many = Simulation(sc, x, v, **kw), Simulation(sc, x, v, **kw)
    one.advance(1800, store=True)
    for k in range(1800):
        many.advance(1, store=k == 1799)
    for sim in (one, many):
        assert sim.n == 1 and sim.removed_count == 1 and list(sim.ids()) == [1]
    assert one.positions()[0, 1] < r  # B went through where A froze (A left at step ~200, at y = 0)
    if device == "cpu":
        np.testing.assert_array_equal(one.positions(), many.positions())
        np.testing.assert_array_equal(one.velocities(), many.velocities())
        assert one.removed_energy == many.removed_energy
        assert one.diagnostics()["energy_total_J"] == many.diagnostics()["energy_total_J"]
        assert np.isfinite(one.diagnostics()["friction_dissipated_J"])
    else:
        np.testing.assert_allclose(one.positions(), many.positions(), rtol=0, atol=1e-12)
    assert one.rebuild_count < many.rebuild_count


# ----------------------------------------------------------------------------- neighbour list
def _brute_pairs(x: np.ndarray, r: np.ndarray, ids: np.ndarray, box: np.ndarray, periodic) -> set:
    d = x[:, None, :] - x[None, :, :]
    for a, p in enumerate(periodic):
        if p:
            d[..., a] -= box[a] * np.round(d[..., a] / box[a])
    dist = np.sqrt((d * d).sum(-1))
    over = dist < r[:, None] + r[None, :]
    i, j = np.nonzero(np.triu(over, 1))
    return {(min(a, b), max(a, b)) for a, b in zip(ids[i].tolist(), ids[j].tolist(), strict=True)}


@pytest.mark.parametrize("sizes", ["1:10", "mono"])
@pytest.mark.parametrize("dim", [2, 3])
def test_contact_list_equals_brute_force_for_1_to_10_sizes(device, dim, sizes):
    """Radii log-uniform over 1:10 (the extremes included), or all equal (``mono``: every row of the
    pair search skips the cells before its own), random overlapping placement; 2D fully
    periodic, 3D periodic along x and y between two Planes (one-sided: nothing escapes). The pairs
    and wall contacts in sim.contacts() are exactly the overlaps found by an O(n^2) numpy search,
    after one step and after the particles moved through several neighbour rebuilds."""
    rng = np.random.default_rng(21 + dim)
    n, size = (500, 0.05) if dim == 2 else (1000, 0.03)
    r = 0.2e-3 * 10 ** rng.uniform(0.0, 1.0, n)
    r[0], r[1] = 0.2e-3, 2e-3  # ratio 10
    if sizes == "mono":
        r[:] = 1.2e-3 if dim == 2 else 0.9e-3
    box = np.full(dim, size)
    x = rng.uniform(0.0, 1.0, (n, dim)) * box
    if dim == 2:
        periodic, walls, planes = (True, True), (), []
    else:
        periodic = (True, True, False)
        walls = tuple(w for w in box_3d_planes(np.zeros(3), box) if abs(w.normal[2]) > 0.5)
        planes = [(2, float(w.point[2]), float(w.normal[2])) for w in walls]  # (axis, position, inward sign)
        x[:, 2] = np.clip(x[:, 2], 0.5 * r, size - 0.5 * r)  # some start overlapping a wall
    pad_hi = np.array([0.0] * (dim - 1) + [0.0 if dim == 2 else 0.01])  # domain beyond the planes
    pad_lo = -pad_hi
    sc = Scene(dim=dim, radius=r, density=2500.0, contact=linear(50.0 if dim == 3 else 5e3, 0.5, 0.3),
               domain=domain(pad_lo, box + pad_hi, periodic), walls=walls, gravity=np.zeros(dim))
    v = rng.normal(size=(n, dim)) * 0.3
    # random placement: small grains sit deep inside big ones (no overlap guard)
    sim = Simulation(sc, x, v, device=device, precision="float64", max_overlap_error=None)
    n_wall = 0
    for steps in (1, 400):
        sim.advance(steps, store=True)
        c = sim.contacts()
        xs, rs, ids = sim.positions(), sim.radii(), sim.ids()
        pair = c["j"] >= 0
        got = {(min(a, b), max(a, b)) for a, b in zip(c["i"][pair].tolist(), c["j"][pair].tolist(), strict=True)}
        want = _brute_pairs(xs, rs, ids, box, periodic)
        assert len(want) > 100
        assert got == want, f"missing {sorted(want - got)[:5]}, extra {sorted(got - want)[:5]}"
        got_w = set(zip(c["i"][~pair].tolist(), (-1 - c["j"][~pair]).tolist(), strict=True))
        want_w = {(int(ids[k]), code) for code, (axis, pos, sign) in enumerate(planes)
                  for k in np.flatnonzero(rs - sign * (xs[:, axis] - pos) > 0)}
        assert got_w == want_w
        n_wall += len(want_w)
    assert sim.rebuild_count >= 3 and sim.removed_count == 0
    assert dim == 2 or n_wall > 10, "wall contacts were checked"
    assert any(1 in p for p in got), "the largest particle has contacts"


def test_contact_list_with_grains_added_below_the_smallest_radius(device):
    """A monodisperse 2D box (periodic along x, open below) whose rows all skip the cells before their own in
    the pair search, then 12 grains of a smaller radius added in the rows of 12 that left: the larger grains
    own their pairs with them, wherever they lie, so the search must stop skipping (``add_particles`` lowers
    the smallest radius on the device). The pairs equal the O(n^2) search's after the adding step and
    through several rebuilds."""
    rng = np.random.default_rng(7)
    n, r0, size = 240, 1e-3, 0.04
    r = np.full(n, r0)
    x = rng.uniform(0.0, 1.0, (n, 2)) * size
    v = rng.normal(size=(n, 2)) * 0.3
    x[:12, 1] = -0.0095  # these 12 leave through the open bottom within a few steps: free rows
    v[:12, 1] = -1.0
    sc = Scene(dim=2, radius=r, density=2500.0, contact=linear(5e3, 0.5, 0.3),
               domain=domain(np.array([0.0, -0.01]), np.array([size, size]), (True, False)), walls=(),
               gravity=np.zeros(2))
    sim = Simulation(sc, x, v, device=device, precision="float64", max_overlap_error=None)
    sim.advance(20)
    assert sim.n == n - 12
    gone = np.concatenate(sim.removed_ids)
    sim.add_particles(rng.uniform(0.1, 0.9, (12, 2)) * size, np.full(12, 0.4 * r0), gone)
    box = np.array([size, size])
    small = set(gone.tolist())
    for steps in (1, 200):
        sim.advance(steps, store=True)
        c = sim.contacts()
        pair = c["j"] >= 0
        got = {(min(a, b), max(a, b)) for a, b in zip(c["i"][pair].tolist(), c["j"][pair].tolist(), strict=True)}
        ids = sim.ids()
        inside = sim.positions()[:, 1] >= 0.0  # (the brute force knows no open bottom: pairs above it only)
        want = _brute_pairs(sim.positions()[inside], sim.radii()[inside], ids[inside], box, (True, False))
        got = {p for p in got if all(q in set(ids[inside].tolist()) for q in p)}
        assert sum(1 for p in want if small & set(p)) > 5, "pairs with the added grains are checked"
        assert got == want, f"missing {sorted(want - got)[:5]}, extra {sorted(got - want)[:5]}"
    assert sim.rebuild_count >= 3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_contact_list_on_the_shortest_periodic_grid(device, seed):
    """A fully periodic 2D box just over twice the reach of the largest grain (2 r_max + skin, the
    shortest the grid allows): 5 cells a side, 3 cells per reach for the largest grains, so the search's
    neighbour cells wrap by up to 3 on both sides of a 5-cell axis (kernels' wrap_cell: one
    compare-and-shift, docs/performance.md, change 69). The pairs equal the O(n^2) search's, after one
    step and through several rebuilds."""
    rng = np.random.default_rng(seed)
    n, rmin, rmax = 24, 1e-3, 3e-3
    r = rng.uniform(rmin, rmax, n)
    r[0], r[1] = rmin, rmax
    skin = 0.5 * rmin  # (the Simulation's default)
    size = 2.02 * (2 * rmax + skin)
    box = np.full(2, size)
    x = rng.uniform(0.0, 1.0, (n, 2)) * box
    sc = Scene(dim=2, radius=r, density=2500.0, contact=linear(5e3, 0.5, 0.3),
               domain=domain(np.zeros(2), box, (True, True)), walls=(), gravity=np.zeros(2))
    sim = Simulation(sc, x, rng.normal(size=(n, 2)) * 0.3, device=device, precision="float64",
                     max_overlap_error=None)
    assert list(sim._dims)[:2] == [5, 5]
    for steps in (1, 300):
        sim.advance(steps, store=True)
        c = sim.contacts()
        pair = c["j"] >= 0
        got = {(min(a, b), max(a, b)) for a, b in zip(c["i"][pair].tolist(), c["j"][pair].tolist(), strict=True)}
        want = _brute_pairs(sim.positions(), sim.radii(), sim.ids(), box, (True, True))
        assert len(want) > 10
        assert got == want, f"missing {sorted(want - got)[:5]}, extra {sorted(got - want)[:5]}"
    assert sim.rebuild_count >= 3


# ----------------------------------------------------------------------------- history carry-over
@pytest.mark.parametrize("dim", [2, 3])
def test_rebuilds_carry_tangential_history(device, dim):
    """The same collapsing frictional pile run twice: a thin skin (neighbour rebuilds every few
    steps, particles reordered) and a skin so large that the list is never rebuilt. Per-contact
    tangential forces agree at every step; a history lost or mismatched at a rebuild would reset a
    loaded spring (a jump of order mu F_n)."""
    sc, x = _pile(dim, 40, 0.5, True, seed=3)
    v = np.random.default_rng(8).normal(size=x.shape) * 0.3  # collide from the start
    runs = [Simulation(sc, x, v, device=device, precision="float64", skin=2e-5),  # rebuild every 10 um
            Simulation(sc, x, v, device=device, precision="float64", skin=0.05)]
    worst = 0.0
    loaded = 0
    for _ in range(60):
        for s in runs:
            s.advance(25, store=True)
        ca, cb = (s.contacts() for s in runs)
        key = [{(i, j): k for k, (i, j) in enumerate(zip(c["i"].tolist(), c["j"].tolist(), strict=True))}
               for c in (ca, cb)]
        assert set(key[0]) == set(key[1])
        scale = max(float(np.max(ca["fn"], initial=0.0)), 1e-30)
        for p, ka in key[0].items():
            kb = key[1][p]
            worst = max(worst, float(np.max(np.abs(ca["ft"][ka] - cb["ft"][kb]))) / scale)
            loaded += int(np.linalg.norm(ca["ft"][ka]) > 0.05 * scale)
    assert runs[0].rebuild_count >= 10 and runs[1].rebuild_count == 1
    assert not np.array_equal(runs[0].ids(), np.arange(sc.count)), "particles were reordered"
    assert loaded >= 50, "sheared (loaded) tangential springs were present"
    # the two runs can differ only in summation order (rounding 1e-16, amplified by the pile's
    # dynamics over 1500 steps; measured 0: bit-identical on CPU); a spring reset at a rebuild
    # is a jump of order mu = 0.5 (measured 3.2 in 2D, 1.4 in 3D with the carry-over disabled)
    assert worst <= 1e-6, f"tangential force mismatch {worst:.3g} of max F_n"


# ----------------------------------------------------------------------------- NaN guard
def test_nan_guard_names_step_and_particle(device, tmp_path):
    sc, x = _pile(2, 30, 0.5, True)
    v = np.zeros_like(x)
    v[7, 1] = np.nan
    with pytest.raises(SimulationError, match=r"particle id 7 at step 0"):
        Simulation(sc, x, v, device=device, state_dir=tmp_path)
    # mid-run: poison one particle's velocity after an output step. inf moves the particle by inf,
    # which triggers a neighbour rebuild at the very next step (checked there); NaN compares false
    # against the skin, so it is caught at the next output step
    for value, pid, expect_step, where in ((np.inf, 12, 101, "neighbour rebuild"), (np.nan, 5, 150, "output step")):
        sim = Simulation(sc, x, device=device, state_dir=tmp_path)
        sim.advance(100, store=True)
        row = int(np.flatnonzero(sim.ids() == pid)[0])
        vel = sim.v.numpy()
        vel[row, 0] = value
        sim.v.assign(vel)
        with pytest.raises(SimulationError, match=rf"particle id {pid} at step {expect_step} .*{where}") as err:
            sim.advance(50, store=True)
        assert sim.step_count == expect_step
        assert "last_good_state.npz" in str(err.value)
        saved = np.load(tmp_path / "last_good_state.npz")
        assert int(saved["step"]) == 100 and np.all(np.isfinite(saved["position"]))
        assert sorted(saved["id"].tolist()) == list(range(30))


# ----------------------------------------------------------------------------- issue 7 features
@pytest.mark.parametrize("dim", [2, 3])
def test_contact_model_features_compile_out(device, dim):
    """A linear scene without Hertz, local damping, rolling resistance or moving walls (the seed
    scene's feature set) gets none of their code (their law functions are not even defined for
    its kernels), arrays or arguments' data; each feature switched on alone turns on only itself."""
    from dataclasses import replace

    from warpdem.engine.laws import make_laws
    from warpdem.engine.scene import HertzContact
    from warpdem.walls import Cylinder, Motion, Rotation

    sc, x = _pile(dim, 60, 0.5, True)
    sim = Simulation(sc, x, device=device)
    sim.advance(50)
    f = sim.features
    new = ("hertz", "local_damping", "rolling", "epsd", "moving_walls", "rotating_walls", "cylinders")
    assert not any(getattr(f, k) for k in new)
    laws = make_laws(dim, sim.k.scalar, f.clip_normal, f.friction, f.tangential_damping, f.damping)
    assert all(getattr(laws, k) is None for k in ("hertz_response", "hertz_window", "local_damping_force",
                                                  "rolling_torque", "epsd_torque"))
    for name in ("w_mur", "w_vel", "w_amp", "w_om", "wall_work", "rhist", "old_rhist", "wrhist", "old_wrhist",
                 "w_rot", "w_rax", "cy_p", "cy_a", "cy_r"):
        assert getattr(sim, name).shape[0] == 0, name
    sim.advance(1, store=True)
    assert "wall_work_J" not in sim.diagnostics()
    # one feature at a time
    c = sc.contact
    cases = {
        "local_damping": replace(sc, local_damping=0.2),
        "rolling": replace(sc, contact=replace(c, rolling_friction=0.1)),
        "epsd": replace(sc, contact=replace(c, rolling_friction=0.1), rolling_model="epsd"),
        "moving_walls": replace(sc, walls=(replace(sc.walls[0], motion=Motion((0.0,) * dim)),) + sc.walls[1:]),
    }
    drum = Cylinder((0.01,) * dim, 0.05, None if dim == 2 else (0.0, 0.0, 1.0))
    cases["cylinders"] = replace(sc, walls=sc.walls + (drum,))
    if dim == 3:  # a plane turning about its normal (2D segments cannot rotate onto themselves)
        rot = Rotation(1.0, (0.0, 0.0, 0.0), tuple(sc.walls[0].normal))
        cases["rotating_walls"] = replace(sc, walls=(replace(sc.walls[0], rotation=rot),) + sc.walls[1:])
    if dim == 3:
        cases["hertz"] = replace(sc, contact=HertzContact(1e7, 0.3, 0.5, friction=0.5), wall_contacts={},
                                 impact_speed_m_s=1.0)
    for key, scene in cases.items():
        feat = Simulation(scene, x, device=device).features
        on = {k for k in new if getattr(feat, k)}
        assert on == ({"rolling", "epsd"} if key == "epsd" else {key}), (key, on)


@pytest.mark.parametrize("force_pass", ["scatter", "pairs"])
def test_pooled_launches_equal_fresh_recordings(monkeypatch, force_pass):
    _pooled_equal_fresh(monkeypatch, force_pass, pool_once=False)


def test_pooled_rebuild_launches_equal_fresh(monkeypatch):
    """The rebuild's own launches from the pool (CUDA's default, forced here on CPU): bit for bit
    the run of fresh launches, with far fewer argument packings."""
    _pooled_equal_fresh(monkeypatch, "scatter", pool_once=True)


@pytest.mark.parametrize("dim", [2, 3])
def test_steady_rebuilds_record_no_launch(monkeypatch, dim):
    """Once both buffer parities are pooled, a rebuild of a scene with fixed walls and a fixed
    particle count packs no kernel arguments at all (its launches and the per-step ones come from
    the pool): no value that changes every rebuild, e.g. the time, may reach a pooled launch's key
    unless the scene needs it (moving walls). Measured: the wall search was packed again at
    every rebuild through the time, ~60 us of host time per rebuild on this CPU."""
    from warpdem.bench import build

    monkeypatch.setattr(Simulation, "POOL_ONCE", True)
    sim = build(dim, 300, "cpu", "float32")
    for _ in range(6):  # both parities of every double buffer recorded
        sim._flags.fill_(1)
        sim.advance(2)
    recorded = []
    orig = wp.launch

    def counting(*a, **kw):
        if kw.get("record_cmd", False):
            recorded.append(a[0].key if a else kw.get("kernel"))
        return orig(*a, **kw)

    monkeypatch.setattr(wp, "launch", counting)
    before = sim.rebuild_count
    for _ in range(10):
        sim._flags.fill_(1)
        sim.advance(2)
    monkeypatch.setattr(wp, "launch", orig)
    assert sim.rebuild_count - before == 10 and sim.features.walls
    assert recorded == [], recorded


def _pooled_equal_fresh(monkeypatch, force_pass, pool_once):
    """The per-step launches kept across rebuilds (``Simulation._pooled_launch``: reused when the
    arrays and values match, with the row count and launch size set anew) give the run of fresh
    recordings after every rebuild, bit for bit, through a gate opening, rebuilds that change the
    particle count (grains leave) and output steps; the pool is used (hits) and bounded. (The pair
    pass reads its pair count through the row count argument: a stale one would show there.)"""
    from tests.verification.helpers import silo_2d
    from warpdem.engine import LinearContact

    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)

    def run(pool: int):
        monkeypatch.setattr(Simulation, "LAUNCH_POOL", pool)
        monkeypatch.setattr(Simulation, "POOL_ONCE", pool_once)
        sc, x, v, gauge = silo_2d(law)
        sim = Simulation(sc, x, v, precision="float64", dt_fraction=0.2, gauge=gauge, force_pass=force_pass)
        recorded = []
        orig = wp.launch

        def counting(*a, **kw):
            # every launch packs its arguments (recorded, or plain); without pool_once the rebuild's
            # launches are plain in both runs, so count the recordings only
            recorded.append(True if pool_once else kw.get("record_cmd", False))
            return orig(*a, **kw)

        monkeypatch.setattr(wp, "launch", counting)
        for _ in range(4):
            sim.advance(300, store=True)
        monkeypatch.setattr(wp, "launch", orig)
        return sim, sum(recorded)

    fresh, rec_fresh = run(0)
    pooled, rec_pooled = run(4)
    assert pooled.removed_count == fresh.removed_count > 0 and pooled.rebuild_count == fresh.rebuild_count > 5
    assert pooled.positions().tobytes() == fresh.positions().tobytes()
    assert pooled.velocities().tobytes() == fresh.velocities().tobytes()
    assert pooled.diagnostics() == fresh.diagnostics()
    np.testing.assert_array_equal(pooled.crossings()[0], fresh.crossings()[0])
    # reused, not packed again (per-step launches after each rebuild, and the rebuild's own launches)
    assert rec_pooled < rec_fresh / 2, (rec_pooled, rec_fresh)
    assert all(len(p) <= 4 for p in pooled._launch_pool.values())


@pytest.mark.parametrize("queued", [False, True])
def test_sync_runs_once_per_state(device, queued):
    """A sample reads the synchronised velocities, then the diagnostics, of one state: the sync
    (``particle_energy`` and the reduction) runs once for both, and again after an advance; the memo
    gives the values a fresh sync gives. (Counted from before the advance: where the advance's last step and its
    output are queued, ``queue_output``, change 91, on CUDA, the sync runs inside the advance, not at the first
    read; ``queued``: asked for here, on the CPU too.)"""
    sc, x = _pile(2, 40, 0.4, True)
    kw = dict(queue_blocks=True, sync_every=8, queue_output=True) if queued else {}
    sim = Simulation(sc, x, device=device, precision="float64", **kw)
    assert not queued or sim.queue_output
    before = sim.launched["particle_energy"]
    sim.advance(50, store=True)
    v1, d1 = sim.velocities(), sim.diagnostics()
    assert sim.launched["particle_energy"] == before + 1
    np.testing.assert_array_equal(sim.velocities(), v1)
    assert sim.diagnostics() == d1 and sim.launched["particle_energy"] == before + 1
    sim.advance(5, store=True)
    v2 = sim.velocities()
    assert sim.launched["particle_energy"] == before + 2 and not np.array_equal(v2, v1)
    sim._synced = False  # (a fresh sync of the same state: the memo returned what it gives)
    np.testing.assert_array_equal(sim.velocities(), v2)


def test_search_skip_knob_keeps_every_row_reading_every_cell(device, monkeypatch):
    """WARPDEM_SEARCH_SKIP=0 (a measurement knob for change 75) puts a smallest radius of 0 on the device, so
    no row skips a cell. By default it is the scene's smallest radius."""
    law = linear(5e3, 0.5, 0.3)
    sc = Scene(dim=2, radius=np.full(4, 1e-3), density=2500.0, contact=law,
               domain=domain(np.zeros(2), np.full(2, 0.02), (True, True)), walls=(), gravity=np.zeros(2))
    x = np.array([[0.003, 0.003], [0.008, 0.003], [0.003, 0.008], [0.008, 0.008]])
    assert Simulation(sc, x, device=device)._r_min_dev.numpy()[0] == np.float32(1e-3)
    monkeypatch.setenv("WARPDEM_SEARCH_SKIP", "0")
    assert Simulation(sc, x, device=device)._r_min_dev.numpy()[0] == 0.0
