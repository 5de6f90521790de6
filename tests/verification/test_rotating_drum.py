"""Issue 7, the rotating walls: a drum (walls.Cylinder; a circle for discs in 2D) and its end caps
(walls.Plane) turning at a constant angular velocity omega about the drum axis (walls.Rotation).
The geometry does not change; the wall's surface velocity at the contact point p,
v_s = omega x (p - axis point), enters the contact's relative velocity (normal dashpot, tangential
spring and friction, and the rolling resistance sees the spin relative to the wall's omega), and
the work the wall does on the particles is booked (``wall_work_J``).

Notation: drum radius R, particle radius r, overlap delta, branch length r' = r - delta/2 (centre
to contact point), the contact point at p = x - r' n (n the wall normal into the drum), so at
distance R_c = R + delta/2 from the axis; centre at L = R - r + delta from the axis; I = c m r^2
(c = 1/2 disc, 2/5 sphere) and c' = I/(m r'^2).

1. A particle rolling without slip on the inside of a turning drum, rolling resistance model A
   (constant torque mu_r r |F_n| against the spin relative to the wall): with the centre at angle
   phi from the bottom (positive in the direction the bottom of the drum moves), no slip means
   L phi' + r' w = omega R_c, and (for phi' < omega, the relative spin w - omega = L (omega - phi')/r'
   keeps its sign) the tangential and spin equations give

       L (1 + c') phi'' = -g sin phi + k (g cos phi + L phi'^2),      k = mu_r r / r'.

   a. Steady state: the particle sits still at tan(theta*) = k, spinning at w = omega R_c / r'
      (friction carries it up until its torque r' F_t balances the rolling torque). Started there
      with the tangential spring unloaded, it sags by the spring's compliance F_t/kt = 3e-7 m (2D),
      an angle error (F_t/kt)/L = 1.7e-4 of theta*, and swings about theta* by as much (the
      dashpots damp the contact's fast modes, not the rolling swing); tolerance 1e-3 of theta*, and
      1e-3 on the spin (the swing's L phi'/r' is smaller still).
   b. Started at the bottom at rest on the no-slip spin, it is carried up without slip to
      phi_max, the first root phi > 0 of (u = phi'^2 is linear in phi: the equation integrates to)

          e^{-a phi} ((1 - k a) cos phi + (k + a) sin phi) = 1 - k a,      a = 2 k / (1 + c'),

      about 2 theta*. The closed form holds delta fixed (the load changes it by ~2 % over the swing,
      which moves r' and k by 2 % of delta/(2 r) ~ 2e-5) and the contact rigid in shear (elastic
      slip F_t/kt ~ 3e-7 m, 2e-5 rad); tolerance 1e-3 of phi_max. The slip speed, once the contact's
      shear mode started by the unloaded spring has decayed (10 time constants 1/(zeta_t omega_t)),
      is the spring's creep dF_t/dt / kt ~ m g k omega_p / kt ~ 6e-6 m/s (omega_p the pendulum's
      frequency): under 1e-4 of the wall speed omega R = 0.1 m/s.
2. The surface velocity law, exactly: a particle sliding on the drum or on a turning end cap at the
   first force pass (velocities as given, tangential spring empty, so one step's increment
   vt dt reaches the Coulomb cap) gets F_t = -mu F_n vt/|vt| with vt the tangential part of
   v + w x (-r' n) - omega x (p - a). Float64 rounding only: rtol 1e-8 (the overlap 1e-6 m is
   computed from 3e-2 m coordinates: 1e-11 relative). The friction direction without the
   omega x r term is checked to be far from it (the test sees the wall's motion).
3. Energy books close in a short tumbling run of a few dozen particles (damped, frictional, rolling
   resistance A or C; 3D drum with turning end caps, 2D circle): |E(t) - E(0)| within 1 % of the
   energy dissipated (the shared target, tests/verification/energy_books.py; step-centred books,
   O(dt^2)), and the wall work is a real part of it (over 3 % of the dissipated energy while the
   bed is still falling in).
4. omega = 0 reproduces the static drum bit for bit (positions, velocities, spins, energies).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.energy_books import assert_balance_closes, books, dissipated
from tests.verification.helpers import Scene, Simulation, domain, lattice_polydisperse, state
from warpdem.engine import LinearContact
from warpdem.walls import Cylinder, Plane, Rotation

RHO, G = 2500.0, 9.81
RD, RP = 0.02, 0.002  # drum and particle radius [m]
MU, MU_R, OMEGA = 0.5, 0.1, 5.0  # friction, rolling friction, drum speed [rad/s] (> the oscillation's phi')


# ----------------------------------------------------------------------------- one particle in a drum
def _kn(dim: int) -> float:
    return 1e5 if dim == 2 else 1e3


def _drum_walls(dim: int, omega: float | None, length: float = 0.0):
    """The drum (axis z in 2D, y in 3D, through the origin) and, with ``length`` > 0 (3D), end caps at
    y = 0 and y = length, all turning at ``omega`` (None: static walls)."""
    if dim == 2:
        rot = None if omega is None else Rotation(omega, (0.0, 0.0))
        return (Cylinder((0.0, 0.0), RD, rotation=rot, name="drum"),)
    rot = None if omega is None else Rotation(omega, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    walls = [Cylinder((0.0, 0.0, 0.0), RD, (0.0, 1.0, 0.0), rotation=rot, name="drum")]
    if length > 0:
        walls.append(Plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), rotation=rot, name="cap0"))
        walls.append(Plane((0.0, length, 0.0), (0.0, -1.0, 0.0), rotation=rot, name="cap1"))
    return tuple(walls)


def _one_in_drum(device, dim: int, phi: float, spin_factor: float = 1.0):
    """A particle at angle ``phi`` from the bottom at its static overlap, centre at rest, spinning on the
    no-slip condition w r' = omega R_c (times ``spin_factor``). In 2D the bottom moves along +x (omega
    about +z), in 3D along -x (omega about +y): phi is measured that way. Returns (sim, closed-form
    numbers)."""
    # dashpots (normal and tangential, zeta 0.3) damp the contact's own fast modes, excited because the
    # particle starts with the tangential spring unloaded; they do no work in steady rolling (v_rel = 0)
    contact = LinearContact(kn=_kn(dim), damping_ratio=0.3, tangential_damping_ratio=0.3, friction=MU,
                            rolling_friction=MU_R)
    g = np.zeros(dim)
    g[-1] = -G
    if dim == 2:
        dom = domain((-0.03, -0.03), (0.03, 0.03))
    else:
        dom = domain((-0.03, -0.01, -0.03), (0.03, 0.01, 0.03), (False, True, False))
    sc = Scene(dim=dim, radius=np.array([RP]), density=RHO, contact=contact, walls=_drum_walls(dim, OMEGA),
               domain=dom, gravity=g)
    m = float(sc.mass[0])
    c = 0.5 if dim == 2 else 0.4
    delta = m * G * math.cos(phi) / _kn(dim)
    rp = RP - 0.5 * delta
    sgn = 1.0 if dim == 2 else -1.0  # direction of the bottom's motion along x
    q = RD - RP + delta
    x = np.zeros((1, dim))
    x[0, 0] = sgn * q * math.sin(phi)
    x[0, -1] = -q * math.cos(phi)
    w_mag = spin_factor * OMEGA * (RD + 0.5 * delta) / rp
    spin = np.array([w_mag]) if dim == 2 else np.array([[0.0, w_mag, 0.0]])
    sim = Simulation(sc, x, None, spin, device=device, precision="float64", dt_fraction=0.2)
    return sim, {"m": m, "c": c, "delta": delta, "rp": rp, "L": q, "k": MU_R * RP / rp, "sgn": sgn}


def _angle(sim, sgn: float) -> float:
    p = sim.positions()[0]
    return math.atan2(sgn * p[0], -p[-1])


def _spin_axial(sim, dim: int) -> float:
    w = sim.spins()[0]
    return float(w) if dim == 2 else float(w[1])


def _theta_star(dim: int) -> tuple[float, float]:
    """tan(theta*) = mu_r r / r' with delta = m g cos(theta*)/kn (fixed point); returns (theta*, delta)."""
    m = RHO * (math.pi * RP**2 if dim == 2 else 4.0 / 3.0 * math.pi * RP**3)
    th = math.atan(MU_R)
    for _ in range(50):
        delta = m * G * math.cos(th) / _kn(dim)
        th = math.atan(MU_R * RP / (RP - 0.5 * delta))
    return th, delta


@pytest.mark.parametrize("dim", [2, 3])
def test_particle_holds_the_steady_angle_in_a_turning_drum(device, dim):
    """Closed form 1a: tan(theta*) = mu_r r / r', spin omega R_c / r', centre at rest."""
    th, _ = _theta_star(dim)
    sim, cf = _one_in_drum(device, dim, th)
    assert sim.features.rotating_walls and sim.features.cylinders
    w_ss = OMEGA * (RD + 0.5 * cf["delta"]) / cf["rp"]
    period = 2 * math.pi * math.sqrt(cf["L"] * (1 + cf["c"] * (RP / cf["rp"]) ** 2) / G)
    worst_th, worst_w = 0.0, 0.0
    for k in range(1, 11):
        sim.run_until(0.1 * period * k)  # one pendulum period, 10 samples
        worst_th = max(worst_th, abs(_angle(sim, cf["sgn"]) - th))
        worst_w = max(worst_w, abs(_spin_axial(sim, dim) - w_ss))
    assert worst_th < 1e-3 * th, f"angle off tan(theta*) = mu_r r/r' by {worst_th / th:.3g} of theta*"
    assert worst_w < 1e-3 * w_ss, f"spin off omega R_c/r' by {worst_w / w_ss:.3g}"


def _phi_max(k: float, cp: float) -> float:
    """First root phi > 0 of exp(-a phi)((1 - k a) cos phi + (k + a) sin phi) = 1 - k a, a = 2k/(1 + c')."""
    a = 2 * k / (1 + cp)

    def fn(p):
        return math.exp(-a * p) * ((1 - k * a) * math.cos(p) + (k + a) * math.sin(p)) - (1 - k * a)

    lo, hi = 1e-3, math.pi / 2  # fn > 0 just above 0 (fn ~ k phi), < 0 at pi/2 for small k
    assert fn(lo) > 0 > fn(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fn(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("dim", [2, 3])
def test_particle_is_carried_up_without_slip(device, dim):
    """Closed form 1b: from the bottom, on the no-slip spin, the drum carries the particle up to phi_max
    (about 2 theta*) with the contact point moving with the wall."""
    sim, cf = _one_in_drum(device, dim, 0.0)
    cp = cf["c"] * (RP / cf["rp"]) ** 2
    phi_max = _phi_max(cf["k"], cp)
    assert 1.8 < phi_max / math.atan(cf["k"]) < 2.2
    period = 2 * math.pi * math.sqrt(cf["L"] * (1 + cp) / G)
    n_rp = cf["rp"]
    # the shear mode started by the unloaded spring decays at zeta_t omega_t: skip 10 of its time constants
    m = cf["m"]
    omega_t = math.sqrt(_kn(dim) * (1.0 / m + cf["rp"] ** 2 / (cf["c"] * m * RP**2)))
    t_skip = 10.0 / (0.3 * omega_t)
    best, slip = 0.0, 0.0
    steps = max(1, int(0.6 * period / sim.dt / 300))
    for _ in range(300):  # 0.6 of the period: past the first maximum (half a period)
        sim.advance(steps)
        phi = _angle(sim, cf["sgn"])
        best = max(best, phi)
        # slip: contact-point velocity v + w x (-r' n) less the wall's omega x (p - a), along the tangent
        x, v, w = sim.positions()[0], sim.velocities()[0], sim.spins()[0]
        n = -x / np.linalg.norm(x) if dim == 2 else -np.array([x[0], 0.0, x[2]]) / math.hypot(x[0], x[2])
        ci = -n_rp * n
        p = x + ci
        if dim == 2:
            vc = v + w * np.array([-ci[1], ci[0]])
            vs = OMEGA * np.array([-p[1], p[0]])
        else:
            vc = v + np.cross(w, ci)
            vs = np.cross([0.0, OMEGA, 0.0], p)
        if sim.time > t_skip:
            slip = max(slip, float(np.linalg.norm(vc - vs)))
    assert abs(best - phi_max) < 1e-3 * phi_max, f"phi_max {best:.6g} rad, closed form {phi_max:.6g} rad"
    assert slip < 1e-4 * OMEGA * RD, f"slip speed {slip:.3g} m/s against the wall speed {OMEGA * RD:.3g} m/s"


# ----------------------------------------------------------------------------- the surface velocity law
def _frame(axis):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return a, e1, np.cross(a, e1)


@pytest.mark.parametrize("dim", [2, 3])
def test_friction_opposes_the_velocity_relative_to_the_turning_surface(device, dim):
    """Section 2: sliding contacts on the drum (and, in 3D, on a turning end cap of a drum with a tilted
    axis) at the first force pass: F_t = -mu F_n vt/|vt|, vt including -omega x (p - a)."""
    kn, mu, omega, d0 = 1e3, 0.3, 20.0, 1e-6
    rng = np.random.default_rng(7)
    if dim == 2:
        centre = np.array([0.003, -0.002])
        rot = Rotation(omega, tuple(centre))
        walls = (Cylinder(centre, RD, rotation=rot),)
        betas = (0.3, 2.0, 4.4)
        x = np.array([centre + (RD - RP + d0) * np.array([math.cos(b), math.sin(b)]) for b in betas])
        normals = [-(xi - centre) / np.linalg.norm(xi - centre) for xi in x]
        spin = rng.normal(size=len(x)) * 10.0
        dom = domain((-0.03, -0.03), (0.03, 0.03))
    else:
        centre = np.array([0.002, -0.001, 0.003])
        a, e1, e2 = _frame((0.3, 1.0, 0.2))
        length = 0.03
        rot = Rotation(omega, tuple(centre + 0.37 * a), tuple(a))  # any point of the axis
        walls = (Cylinder(centre, RD, a, rotation=rot),
                 Plane(centre + length * a, -a, rotation=rot, name="cap"))
        x = [centre + 0.5 * length * a + (RD - RP + d0) * (math.cos(b) * e1 + math.sin(b) * e2)
             for b in (0.3, 2.0, 4.4)]
        normals = [-((xi - centre) - np.dot(xi - centre, a) * a) / (RD - RP + d0) for xi in x]
        cap_x = centre + (length - RP + d0) * a + 0.011 * (math.cos(1.1) * e1 + math.sin(1.1) * e2)
        x.append(cap_x)
        normals.append(-a)
        x = np.array(x)
        spin = rng.normal(size=x.shape) * 10.0
        dom = domain(centre - 0.06, centre + 0.06)
    v = rng.normal(size=x.shape) * 0.2
    sc = Scene(dim=dim, radius=np.full(len(x), RP), density=RHO, contact=LinearContact(kn=kn, friction=mu),
               walls=walls, domain=dom, gravity=np.zeros(dim))
    sim = Simulation(sc, x, v, spin, device=device, precision="float64", dt_fraction=0.2)
    c = sim.contacts()  # the first force pass (velocities as given), stored by the constructor
    order = np.argsort(c["i"])
    assert np.array_equal(c["i"][order], np.arange(len(x)))
    worst_dir = 1.0
    for k in range(len(x)):
        row = order[k]
        n = normals[k]
        np.testing.assert_allclose(c["normal"][row], n, rtol=0, atol=1e-12)
        fn = float(c["fn"][row])
        assert fn == pytest.approx(kn * d0, rel=1e-8)
        ci = -(RP - 0.5 * d0) * n
        p = x[k] + ci
        if dim == 2:
            vrel = v[k] + spin[k] * np.array([-ci[1], ci[0]]) - rot.surface_velocity(p)
        else:
            vrel = v[k] + np.cross(spin[k], ci) - rot.surface_velocity(p)
        vt = vrel - np.dot(vrel, n) * n
        assert kn * np.linalg.norm(vt) * sim.dt > mu * fn  # one step's increment reaches the cap
        expect = -mu * fn * vt / np.linalg.norm(vt)
        np.testing.assert_allclose(c["ft"][row], expect, rtol=1e-8, atol=1e-8 * mu * fn)
        # without the wall's motion the friction would point elsewhere
        vt0 = vt + rot.surface_velocity(p) - np.dot(rot.surface_velocity(p), n) * n
        worst_dir = min(worst_dir, float(np.dot(vt, vt0) / (np.linalg.norm(vt) * np.linalg.norm(vt0))))
    assert worst_dir < 0.9, "the test particles' own velocities hide the wall's motion"


# ----------------------------------------------------------------------------- books and omega = 0
def _tumbler(dim: int, omega: float | None, rolling_model: str = "constant", rolling_friction: float = 0.05):
    """30 (2D) or 40 (3D) polydisperse particles (r 0.8-1.2 mm) dropped from a lattice into a drum of radius 12 mm
    (3D: 12 mm long between turning end caps), damped, frictional, rolling resistance."""
    rd = 0.012
    s = rd / math.sqrt(2.0)
    if dim == 2:
        lo, hi = np.array([-s, -s]), np.array([s, s])
        walls = (Cylinder((0.0, 0.0), rd, rotation=None if omega is None else Rotation(omega, (0.0, 0.0))),)
        kn = 2.5e5
        dom = domain((-0.02, -0.02), (0.02, 0.02))
    else:
        lo, hi = np.array([-s, 0.0, -s]), np.array([s, 0.012, s])
        rot = None if omega is None else Rotation(omega, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        walls = (Cylinder((0.0, 0.0, 0.0), rd, (0.0, 1.0, 0.0), rotation=rot),
                 Plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), rotation=rot),
                 Plane((0.0, 0.012, 0.0), (0.0, -1.0, 0.0), rotation=rot))
        kn = 333.0
        dom = domain((-0.02, -0.01, -0.02), (0.02, 0.022, 0.02))
    x, r = lattice_polydisperse(dim, 30 if dim == 2 else 40, lo, hi, 0.8e-3, 1.2e-3, seed=5)
    contact = LinearContact(kn=kn, damping_ratio=0.3, friction=0.5, rolling_friction=rolling_friction)
    sc = Scene(dim=dim, radius=r, density=RHO, contact=contact, walls=walls, domain=dom,
               rolling_model=rolling_model)
    return sc, x


@pytest.mark.parametrize("dim,rolling_model", [(2, "constant"), (3, "constant"), (3, "epsd")])
def test_tumbling_drum_books_close(device, dim, rolling_model):
    """Section 3: the balance with the wall-work book closes within 1 % of the dissipated energy."""
    sc, x = _tumbler(dim, 6.0, rolling_model)
    sim = Simulation(sc, x, device=device, precision="float64", dt_fraction=0.2)
    samples = books(sim, 12, 500)
    last = samples[-1]
    assert sim.removed_count == 0
    assert last["wall_work_J"] > 0.03 * dissipated(last), "the drum should do real work on the bed"
    assert_balance_closes(samples)


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("dim", [2, 3])
def test_tumbling_drum_books_close_with_the_books_in_integrate(device, dim, precision):
    """Without rolling resistance the dissipative work is booked in integrate from absolute velocities
    (Features.books_in_integrate, change 104), so the force pass gives the damping and friction books back a
    turning wall's share, F_d . v_s dt, and books the wall's whole work F . v_s dt: the balance closes within 1 %
    of the dissipated energy as in section 3 (float32: the lane pass). Without the friction book's share the
    balance is off by 16 % (2D) to 61 % (3D) of the dissipated energy, so the tolerance tells the two apart."""
    sc, x = _tumbler(dim, 6.0, rolling_friction=0.0)
    sim = Simulation(sc, x, device=device, precision=precision, dt_fraction=0.2,
                     force_pass="lanes" if precision == "float32" else "scatter")
    assert sim.features.books_in_integrate
    samples = books(sim, 12, 500)
    last = samples[-1]
    assert sim.removed_count == 0
    assert last["wall_work_J"] > 0.03 * dissipated(last), "the drum should do real work on the bed"
    assert_balance_closes(samples)


@pytest.mark.parametrize("dim", [2, 3])
def test_zero_omega_is_the_static_drum_bit_for_bit(device, dim):
    """Section 4: Rotation(omega = 0) compiles the rotating-wall code and gives the same bits as the static walls."""
    sc0, x = _tumbler(dim, None)
    sc1, _ = _tumbler(dim, 0.0)
    a = Simulation(sc0, x, device=device, precision="float64", dt_fraction=0.2)
    b = Simulation(sc1, x, device=device, precision="float64", dt_fraction=0.2)
    assert not a.features.rotating_walls and b.features.rotating_walls
    a.advance(1500, store=True)
    b.advance(1500, store=True)
    assert a.rebuild_count == b.rebuild_count > 1
    for u, w in zip(state(a), state(b), strict=True):
        assert np.array_equal(u, w)
    da, db = a.diagnostics(), b.diagnostics()
    assert db["wall_work_J"] == 0.0 and "wall_work_J" not in da
    for key in ("kinetic_energy_J", "rotational_energy_J", "elastic_energy_J", "damping_dissipated_J",
                "friction_dissipated_J", "energy_total_J"):
        assert da[key] == db[key], key


def test_restart_in_a_turning_drum_is_bit_identical(tmp_path):
    """A checkpoint taken while the bed tumbles (EPSD springs on the turning walls) restarts to the same
    bits as the uninterrupted run, wall-work book included (the CPU guarantee of docs/restart.md)."""
    sc, x = _tumbler(3, 6.0, "epsd")
    a = Simulation(sc, x, device="cpu", precision="float64", dt_fraction=0.2)
    a.advance(3000)
    path = a.checkpoint(tmp_path / "drum.zip")
    a.advance(300, store=True)
    b = Simulation.from_checkpoint(path, device="cpu")
    b.advance(300, store=True)
    for u, w in zip(state(a), state(b), strict=True):
        assert np.array_equal(u, w)
    assert a.diagnostics()["wall_work_J"] == b.diagnostics()["wall_work_J"] > 0.0


def test_rotation_refused_where_it_would_move_the_wall():
    """Only rotations that map a wall onto itself: a plane about an axis off its normal, a cylinder about
    another axis, a segment, or a rotation with a translation are refused, naming the wall."""
    from warpdem.engine.scene import SceneError
    from warpdem.walls import Motion, Segment

    c = LinearContact(kn=1e3)
    dom3 = domain((-1, -1, -1), (1, 1, 1))
    bad = [
        Plane((0, 0, 0), (0, 0, 1), rotation=Rotation(1.0, (0, 0, 0), (1, 0, 0))),
        Cylinder((0, 0, 0), 0.1, (0, 1, 0), rotation=Rotation(1.0, (0, 0, 0), (0, 0, 1))),
        Cylinder((0, 0, 0), 0.1, (0, 1, 0), rotation=Rotation(1.0, (0.01, 0, 0), (0, 1, 0))),
        Plane((0, 0, 0), (0, 0, 1), motion=Motion((0, 0, 0)), rotation=Rotation(1.0, (0, 0, 0), (0, 0, 1))),
    ]
    for w in bad:
        with pytest.raises(SceneError, match=r"walls\[0\].*rotation"):
            Scene(dim=3, radius=np.array([0.01]), density=RHO, contact=c, walls=(w,), domain=dom3)
    with pytest.raises(SceneError, match="Segment is not mapped onto itself"):
        Scene(dim=2, radius=np.array([0.01]), density=RHO, contact=c, domain=domain((-1, -1), (1, 1)),
              walls=(Segment((0, 0), (1, 0), rotation=Rotation(1.0, (0, 0))),))
    with pytest.raises(ValueError, match="Rotation.axis"):
        Rotation(1.0, (0, 0, 0))
    # a cylinder about its own axis through any of its points, a cap about any axis along its normal: fine
    ok = (Cylinder((0, 0, 0), 0.1, (0, 1, 0), rotation=Rotation(1.0, (0, 0.3, 0), (0, -1, 0))),
          Plane((0.5, 0, 0), (0, 1, 0), rotation=Rotation(1.0, (0, 0, 0), (0, 1, 0))))
    assert Scene(dim=3, radius=np.array([0.01]), density=RHO, contact=c, walls=ok, domain=dom3).walls == ok


# ----------------------------------------------------------------------------- the TOML scene
def test_drum3d_scene_runs_and_books_close(device):
    """configs/drum3d.toml (300 spheres, turning end caps): it loads, runs 0.2 s with nothing lost and
    the books (with the drum's work) close within the 1 % target."""
    from pathlib import Path

    from warpdem.drum import build_drum, load_drum, run_drum

    cfg = load_drum(Path(__file__).resolve().parents[2] / "configs" / "drum3d.toml")
    scene, x = build_drum(cfg)
    assert scene.count == 300 and len(scene.walls) == 3
    assert np.all(np.hypot(x[:, 0], x[:, 2]) + scene.radius < cfg.radius_m)
    samples = run_drum(cfg, device=device, duration_s=0.2)
    assert samples[-1]["removed"] == 0.0 and samples[-1]["wall_work_J"] > 0.0
    assert_balance_closes(samples)


def test_drum_config_errors_name_key_value_and_allowed():
    from warpdem.config import ConfigError
    from warpdem.drum import drum_from_dict

    base = {
        "particles": {"count": 10, "density_kg_m3": 2500.0, "d_min_m": 0.002, "d_max_m": 0.0024},
        "contact": {"kn_N_m": 500.0},
        "drum": {"radius_m": 0.015, "length_m": 0.012, "omega_rad_s": 3.0},
        "run": {"duration_s": 0.1},
    }
    assert drum_from_dict(base).omega_rad_s == 3.0
    cases = [
        (("drum", "spin_rad_s", 1.0), "drum.spin_rad_s", "omega_rad_s"),
        (("drum", "radius_m", -1.0), "drum.radius_m", "> 0"),
        (("drum", "radius_m", 0.004), "drum.radius_m", "> 2 particles.d_max_m"),
        (("particles", "count", 100000), "particles.count", "lattice sites"),
        (("contact", "rolling_model", "spring"), "contact.rolling_model", '"constant" | "epsd"'),
        (("drum", "omega_rad_s", "fast"), "drum.omega_rad_s", "number"),
    ]
    for (table, key, value), path, allowed in cases:
        data = {k: dict(v) for k, v in base.items()}
        data[table][key] = value
        with pytest.raises(ConfigError) as err:
            drum_from_dict(data, source="t.toml")
        msg = str(err.value)
        assert path in msg and allowed in msg and "t.toml" in msg, msg
    data = {k: dict(v) for k, v in base.items()}
    del data["drum"]["omega_rad_s"]
    with pytest.raises(ConfigError, match="drum.omega_rad_s"):
        drum_from_dict(data)
