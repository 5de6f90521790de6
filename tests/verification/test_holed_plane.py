"""The 3D floor with a circular hole (:class:`warpdem.walls.HoledPlane`): face contact away from
the hole, free fall through it, a sphere larger than the hole seated on the sharp rim, and
frictional oblique impacts on the rim (never an energy gain).

Contact rule (see ``HoledPlane``): centre outside the hole cylinder -> the face (normal n,
overlap r - s); inside -> the nearest rim point. A sphere larger than the hole resting on the
axis therefore touches one rim point at a time: the horizontal part of the force (mg a/s) flips
side every step while the sphere stays on the axis (a chatter of ~1e-7 m), so the seat is checked
on averages over a window of steps (the vertical force and the height; the horizontal mean ~ 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain, kinetic_by_id, linear, state
from warpdem.walls import HoledPlane

A = 0.02  # hole radius [m]
RHO = 1000.0
G = 9.81
BOX = domain((-0.5,) * 3, (0.5,) * 3)


def _floor() -> HoledPlane:
    return HoledPlane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), A, name="floor")


def _sim(device, radius, x0, v0=None, *, kn=1e4, zeta=0.5, mu=0.0, gravity=True):
    sc = Scene(
        dim=3, radius=np.asarray(radius, float), density=RHO, contact=linear(kn, zeta, mu), domain=BOX,
        walls=(_floor(),), gravity=np.array([0.0, 0.0, -G if gravity else 0.0]),
    )
    return Simulation(sc, np.asarray(x0, float), v0, device=device, precision="float64")


def test_holed_plane_validation():
    with pytest.raises(ValueError, match="hole_radius_m"):
        HoledPlane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.0)
    with pytest.raises(ValueError, match="normal"):
        HoledPlane((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.01)
    hp = HoledPlane((0.0, 0.0, 0.0), (0.0, 0.0, 2.0), 0.01)
    assert np.allclose(hp.normal, (0.0, 0.0, 1.0))


def test_sphere_rests_on_the_face_away_from_the_hole(device):
    r, kn = 0.01, 1e4
    sim = _sim(device, [r], [[0.2, 0.05, r]], kn=kn)
    m = float(sim.scene.mass[0])
    mg = m * G
    omega, zeta = math.sqrt(kn / m), 0.5
    t = 0.2
    sim.advance(int(t / sim.dt), store=True)
    x, v, _ = state(sim)
    # settling residual: the initial offset mg/kn decays as exp(-zeta omega t) ~ 1e-67; the
    # tolerance 1e-6 mg/kn is far above it and the float64 rounding of the force balance
    delta = mg / kn
    residual = math.exp(-zeta * omega * t)
    assert residual < 1e-9
    assert abs(x[0, 2] - (r - delta)) <= 1e-6 * delta
    assert np.allclose(x[0, :2], (0.2, 0.05), rtol=0, atol=1e-12)
    f = sim.wall_forces()[0]
    assert f == pytest.approx([0.0, 0.0, -mg], abs=1e-6 * mg)
    c = sim.contacts()
    assert list(c["j"]) == [-1] and c["fn"][0] == pytest.approx(mg, rel=1e-6)


def test_small_sphere_falls_through_the_hole_without_contact(device):
    # one on the axis (q == 0), one off it with A - q > r: neither ever reaches the rim
    r = 0.004
    x0 = [[0.0, 0.0, 0.03], [0.012, 0.0, 0.05]]
    v0 = [[0.0, 0.0, -0.5], [0.0, 0.0, -0.5]]
    sim = _sim(device, [r, r], x0, v0)
    steps = 0
    while True:
        sim.advance(20, store=True)
        steps += 20
        assert sim.diagnostics()["contacts"] == 0
        assert np.all(sim.wall_forces() == 0.0)
        x, _, _ = state(sim)
        if np.all(x[:, 2] < -2 * r):
            break
        assert steps < 100000
    x, v, _ = state(sim)
    t = sim.time
    # exact free fall (to rounding): no force ever acted
    assert np.allclose(v[:, 2], -0.5 - G * t, rtol=1e-12, atol=1e-12)
    assert np.allclose(x[:, :2], np.asarray(x0)[:, :2], rtol=0, atol=1e-15)


def _rim_seat_height(r: float, a: float, mg: float, kn: float) -> float:
    """Height s of a centre on the axis resting on the rim: the rim force kn (r - rho) along
    (x - c)/rho (rho = |x - c|) has the vertical part kn (r - rho) s / rho = mg, s^2 = rho^2 - a^2
    (fixed point; the horizontal parts average out, see the module doc)."""
    rho = r
    for _ in range(100):
        s = math.sqrt(rho * rho - a * a)
        rho = r - mg * rho / (kn * s)
    return math.sqrt(rho * rho - a * a)


def test_large_sphere_seats_on_the_rim(device):
    r, kn = 0.03, 1e4
    s0 = math.sqrt(r * r - A * A)
    sim = _sim(device, [r], [[0.0, 0.0, s0]], kn=kn)
    mg = float(sim.scene.mass[0]) * G
    sim.advance(int(0.5 / sim.dt))
    zs, fs = [], []
    for _ in range(40):
        sim.advance(1, store=True)
        zs.append(state(sim)[0][0])
        fs.append(sim.wall_forces()[0])
    zs, fs = np.array(zs), np.array(fs)
    s_eq = _rim_seat_height(r, A, mg, kn)
    sink = s0 - s_eq  # elastic sink below sqrt(r^2 - a^2): ~2e-4 m (1.3 x the overlap mg r/(kn s))
    assert 1e-4 < sink < 3e-4
    # averaged over the window (stationary after 0.5 s): height within 5 % of the sink (measured
    # 3.3 % high at zeta 0.5, 1.3 % at 0.2: the dashpot acting on the step-to-step chatter carries
    # part of the load), vertical force = weight (measured to 1e-15), horizontal mean ~ 0
    assert abs(zs[:, 2].mean() - s_eq) <= 0.05 * sink
    assert np.all(np.abs(zs[:, :2]) < 1e-5)
    assert abs(-fs[:, 2].mean() - mg) <= 1e-6 * mg
    assert np.linalg.norm(fs[:, :2].mean(0)) <= 1e-6 * mg


ANGLES = (0.0, 20.0, 45.0, 70.0, 85.0)  # from the contact normal [deg]


@pytest.mark.parametrize("alpha", ANGLES)
def test_oblique_frictional_rim_impact_never_gains_energy(device, alpha):
    # rim point c = (A, 0, 0); contact normal n_c at 30 deg from the vertical, towards the axis
    r, v0, mu = 0.01, 0.5, 0.3
    th = math.radians(30.0)
    nc = np.array([-math.sin(th), 0.0, math.cos(th)])
    t1 = np.array([math.cos(th), 0.0, math.sin(th)])
    tdir = 0.6 * t1 + 0.8 * np.array([0.0, 1.0, 0.0])  # unit, normal to n_c, not in a symmetry plane
    kn = 1e5 * 4.0 * r / 3.0
    a = math.radians(alpha)
    vn, vt = v0 * math.cos(a), v0 * math.sin(a)
    sc_probe = Scene(
        dim=3, radius=np.array([r]), density=RHO, contact=linear(kn, 0.0, mu), domain=BOX, walls=(_floor(),)
    )
    m, inertia = float(sc_probe.mass[0]), float(sc_probe.inertia[0])
    dt = 0.05 * sc_probe.critical_time_step()
    x0 = np.array([A, 0.0, 0.0]) + (r + 3.3 * vn * dt + 1e-9) * nc
    vel = -vn * nc + vt * tdir
    sim = _sim(device, [r], [x0], [vel], kn=kn, zeta=0.0, mu=mu, gravity=False)
    wdt = math.sqrt(kn * (1 / m + r * r / inertia)) * dt  # stiffest (tangential, spin) mode
    tol = 0.25 * wdt * wdt
    e0 = float(kinetic_by_id(sim).sum())
    worst, seen = -math.inf, 0
    for _ in range(300):
        sim.advance(1, store=True)
        d = sim.diagnostics()
        e = d["kinetic_energy_J"] + d["rotational_energy_J"] + d["elastic_energy_J"]
        worst = max(worst, e / e0 - 1.0)
        seen += int(d["contacts"])
    assert seen >= 10, "the rim impact was not seen"
    assert sim.diagnostics()["contacts"] == 0, "the impact is not over"
    assert worst <= tol, f"mechanical energy rose by {worst:.3g} of E0 (tolerance {tol:.3g})"
    gain = float(kinetic_by_id(sim).sum()) / e0 - 1.0
    assert gain <= tol
    if alpha > 0:
        assert gain < -2 * tol, "friction did no work on an oblique impact"
    _, v, _ = state(sim)
    assert v[0, 2] > 0, "no rebound off the rim"


def test_sphere_under_the_floor_is_pushed_down_not_up(device):
    # came through the hole, now drifting outwards just under the floor (q > a, s = -r/2): the
    # underside pushes it down; the face rule would give an overlap 1.5 r and shoot it up
    r = 0.004
    x0 = [[A + 0.5 * r, 0.0, -0.5 * r]]
    sim = _sim(device, [r], x0, [[0.2, 0.0, 0.0]], gravity=False)
    for _ in range(200):
        sim.advance(5, store=True)
        x, v, _ = state(sim)
        assert x[0, 2] < 0.0
        assert sim.diagnostics()["max_overlap_over_d"] <= 0.5 * r / (2 * r) + 1e-9
    assert v[0, 2] < 0.0 and sim.diagnostics()["contacts"] == 0
