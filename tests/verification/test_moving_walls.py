"""Issue 7, item 4: walls moving with a prescribed velocity (walls.Motion: u(t) = v0 t + A sin(w t)).
The contact is evaluated in the wall's frame (geometry at x - u(t), velocities relative to u'(t)),
and the work the wall does on the particles is booked (``wall_work_J``), so the balance closes.

1. Translating floor, constant speed v0, a particle resting on it and moving with it: in the
   floor's frame nothing happens, so the particle keeps v0 exactly and its tangential spring stays
   unloaded (with absolute instead of relative velocities the spring would load by v0 dt per step
   and friction would brake the particle at mu g).
2. Horizontally vibrating floor u = A sin(w t) x (v_f = A w cos w t), the particle started on the
   no-slip solution: a disc/sphere that does not slip rolls so that its contact point follows the floor:
   with c' = I/(m R'^2) (R' = R - delta/2, the rolling radius) the friction force is
   F = m a_f c'/(1 + c'), so the centre moves at v = v_f c'/(1 + c') (2/3 v_f for a disc, 2/7 for a
   sphere), as long as |F| <= mu m g, i.e. A w^2 c'/(1 + c') <= mu g. Above that it slips.
3. A conveyor: a particle at rest dropped onto a floor translating at v_w slides, friction mu m g driving it
   and spinning it up, until its contact point moves with the floor, at t* = v_w / (mu g (1 + 1/c')); then it
   rolls at v = v_w c'/(1 + c') with no force. Up to t* the floor did the work W = mu m g v_w t* =
   m v_w^2 c'/(1 + c'), half of it now kinetic energy and half dissipated by friction (the classic belt result).
4. Vertically vibrating floor (A w^2 > g: the particles take off) under a frictional pile: the
   energy books, with the wall work, close (1 % of the dissipated energy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.energy_books import assert_balance_closes, books
from tests.verification.helpers import Scene, Simulation, box_3d_planes, domain, lattice_polydisperse, linear
from warpdem.walls import Motion, Plane, Segment

R, RHO, G, MU = 5e-3, 2500.0, 9.81, 0.5


def _on_floor(device, dim: int, motion: Motion, v0: float = 0.0, mu: float = MU, spin=None, **kw):
    kn = 1e5 if dim == 2 else 1e3
    floor = (Segment((-0.5, 0.0), (0.5, 0.0), motion=motion) if dim == 2
             else Plane((0, 0, 0), (0, 0, 1), motion=motion))
    g = np.zeros(dim)
    g[-1] = -G
    sc = Scene(dim=dim, radius=np.array([R]), density=RHO, contact=linear(kn, 0.3, mu, zeta_t=0.3), walls=(floor,),
               domain=domain((-0.5,) + (-0.05,) * (dim - 1), (0.5,) + (0.05,) * (dim - 1)), gravity=g)
    m = float(sc.mass[0])
    delta = m * G / kn
    x = np.zeros((1, dim))
    x[0, -1] = R - delta
    v = np.zeros((1, dim))
    v[0, 0] = v0
    sim = Simulation(sc, x, v, spin, device=device, **({"precision": "float64"} | kw))
    c = 0.5 if dim == 2 else 0.4
    rp = R - 0.5 * delta
    return sim, c * R * R / (rp * rp)


@pytest.mark.parametrize("dim", [2, 3])
def test_particle_rides_a_translating_floor(device, dim):
    v0 = 0.3
    vel = (v0,) + (0.0,) * (dim - 1)
    sim, _ = _on_floor(device, dim, Motion(velocity_m_s=vel), v0=v0)
    assert sim.features.moving_walls
    x0 = sim.positions()[0].copy()
    sim.run_until(0.5, store=True)  # the floor moves 0.15 m, far beyond the neighbour skin
    assert sim.rebuild_count > 10
    x, v, w = sim.positions()[0], sim.velocities()[0], sim.spins()[0]
    # same speed, same place relative to the floor (float64 rounding of 0.15 m over 6000 steps)
    assert v[0] == pytest.approx(v0, rel=1e-9)
    assert x[0] - x0[0] == pytest.approx(v0 * sim.time, rel=1e-9)
    assert np.all(np.abs(w) < 1e-9)
    ft = sim.contacts()["ft"]
    assert ft.shape[0] == 1 and np.all(np.abs(ft) < 1e-9 * float(sim.scene.mass[0]) * G)
    d = sim.diagnostics()
    assert abs(d["wall_work_J"]) < 1e-12  # the floor's force is normal to its motion


@pytest.mark.parametrize("dim", [2, 3])
def test_rolling_follows_a_vibrating_floor_without_slip(device, dim):
    f = 5.0
    omega = 2 * math.pi * f
    cp = (0.5 if dim == 2 else 0.4) * (R / _rolling_radius(dim)) ** 2
    amp = 0.5 * MU * G * (1 + cp) / cp / omega**2  # peak acceleration at half the no-slip limit
    rr = _rolling_radius(dim)
    # start on the no-slip solution for the floor speed A w at t = 0: centre A w c'/(1 + c'),
    # spin so that the contact point moves with the floor
    spin = amp * omega / (1 + cp) / rr
    motion = Motion(velocity_m_s=(0.0,) * dim, amplitude_m=(amp,) + (0.0,) * (dim - 1), frequency_hz=f)
    sim, _ = _on_floor(device, dim, motion, v0=amp * omega * cp / (1 + cp),
                       spin=np.array([spin]) if dim == 2 else np.array([[0.0, -spin, 0.0]]))
    worst, slip = 0.0, 0.0
    for k in range(1, 41):
        sim.run_until(0.4 * k / 40)  # two periods
        vf = amp * omega * math.cos(omega * sim.time)
        v = sim.velocities()[0, 0]
        w = sim.spins()[0]
        contact_v = v + (w * rr if dim == 2 else -w[1] * rr)  # v + omega x (-R' e_up), along x
        worst = max(worst, abs(v - vf * cp / (1 + cp)))
        slip = max(slip, abs(contact_v - vf))
    # tolerance 1 % of the floor's peak speed: the tangential spring's compliance (F/kt ~ 1e-6 m)
    # lets the contact point lag by O(omega F/kt) ~ 1e-4 A w
    assert worst < 0.01 * amp * omega, f"centre speed off the no-slip closed form by {worst / (amp * omega):.3g}"
    assert slip < 0.01 * amp * omega
    # control: above the friction limit (4x the amplitude) the disc slips
    motion = Motion(velocity_m_s=(0.0,) * dim, amplitude_m=(4 * amp,) + (0.0,) * (dim - 1), frequency_hz=f)
    sim, _ = _on_floor(device, dim, motion, v0=4 * amp * omega * cp / (1 + cp),
                       spin=4 * (np.array([spin]) if dim == 2 else np.array([[0.0, -spin, 0.0]])))
    sim.run_until(0.1)
    vf = 4 * amp * omega * math.cos(omega * sim.time)
    assert abs(sim.velocities()[0, 0] - vf * cp / (1 + cp)) > 0.05 * 4 * amp * omega


def _rolling_radius(dim: int) -> float:
    m = RHO * (math.pi * R * R if dim == 2 else 4 / 3 * math.pi * R**3)
    return R - 0.5 * m * G / (1e5 if dim == 2 else 1e3)


@pytest.mark.parametrize("books", ["integrate", "split", "lanes"])
@pytest.mark.parametrize("dim", [2, 3])
def test_a_conveyor_does_m_v2_c_over_1_plus_c_of_work_half_dissipated(device, dim, books, monkeypatch):
    """Section 3 in the books: the wall-work book holds the floor's whole work W, the dissipation books W/2 and the
    particle's kinetic energy W/2, with the dissipative work booked in integrate (float64 scatter pass; "lanes":
    float32, the lane pass) or split by halves between the force pass and integrate (WARPDEM_BOOKS_IN_INTEGRATE=0).
    The slip phase ends within a step, so the books are off by at most one step of it, mu m g v_w dt = W dt/t*
    (dt/t* = 2.8e-3 in 2D, 2.5e-3 in 3D; measured: the wall's work 1.0014 W, 1.0012 W; dissipated 1.0028 W/2,
    1.0025 W/2), plus the tangential spring's energy at the stick, (mu m g)^2 / (2 kt) < 2e-3 W, which its dashpot
    then dissipates: tolerance 1 % of W. (Before change 104 the books gave the wall W/2 and friction 0.)"""
    if books == "split":
        monkeypatch.setenv("WARPDEM_BOOKS_IN_INTEGRATE", "0")
    vw = 0.3
    sim, cp = _on_floor(device, dim, Motion(velocity_m_s=(vw,) + (0.0,) * (dim - 1)),
                        **({"precision": "float32", "force_pass": "lanes"} if books == "lanes" else {}))
    assert sim.features.books_in_integrate == (books != "split")
    m = float(sim.scene.mass[0])
    t_star = vw / (MU * G * (1.0 + 1.0 / cp))
    sim.run_until(3.0 * t_star, store=True)
    d = sim.diagnostics()
    work = m * vw * vw * cp / (1.0 + cp)
    assert sim.dt < 0.01 * t_star
    assert sim.velocities()[0, 0] == pytest.approx(vw * cp / (1.0 + cp), rel=1e-2)  # (rolling with the floor)
    assert d["wall_work_J"] == pytest.approx(work, rel=1e-2)
    assert d["friction_dissipated_J"] + d["damping_dissipated_J"] == pytest.approx(0.5 * work, rel=1e-2)
    assert d["kinetic_energy_J"] + d["rotational_energy_J"] == pytest.approx(0.5 * work, rel=1e-2)


def test_vibrating_floor_books_close(device):
    lo, hi = np.zeros(3), np.array([0.012, 0.012, 0.03])
    x, r = lattice_polydisperse(3, 40, lo, hi, 0.8e-3, 1.2e-3, seed=5)
    walls = list(box_3d_planes(lo, hi))
    f, amp = 50.0, 2e-4  # A w^2 = 19.7 m/s^2 = 2 g: the floor throws the pile
    walls[0] = Plane(walls[0].point, walls[0].normal, motion=Motion((0.0, 0.0, 0.0), (0.0, 0.0, amp), f))
    sc = Scene(dim=3, radius=r, density=2500.0, contact=linear(333.0, 0.3, 0.5), walls=tuple(walls),
               domain=domain(lo - 0.01, hi + 0.01))
    sim = Simulation(sc, x, device=device, precision="float64", dt_fraction=0.2)
    samples = books(sim, 16, 500)
    assert samples[-1]["wall_work_J"] != 0.0
    assert_balance_closes(samples)
