"""Issue 3, items 2 and 3: slip-to-roll on a flat floor, and a disc/sphere on an incline
(gravity tilted instead of the wall), against rigid-body closed forms
(../shared/reference/verification/dem_kinematics_closed_form.csv).

Several particles share one run, each on its own floor with its own wall material (its own
mu): 2D floors are Segments at different heights, 3D floors are side-by-side Rects (an
infinite Plane would cut through the other particles). kn is scaled with the particle mass so
2D and 3D run at the same omega_n; particles start at the static overlap m g cos(theta)/kn.

Model deviations from the rigid closed forms, all well inside the 1 % targets:
  * lever arm: the engine applies the tangential force at r - delta/2 (delta = m g/kn,
    delta/(2r) = 1.5e-3 here) - measured ~1e-3 in the disc's slip deceleration and u_final;
  * the tangential spring oscillates at omega_t = sqrt(kt (1/m + r^2/I)) after sticking
    (amplitude ~ mu g/omega_t in velocity); fits average it out.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain, linear, state
from warpdem.walls import Rect, Segment

G = 9.81
R = 0.01
RHO = 1000.0
OMEGA_N2 = 3.2e5  # kn / m [1/s^2]: omega_n = 566 rad/s in 2D and 3D
SAMPLE = 5  # steps between samples


def _rot(dim: int) -> float:
    """m r^2 / I: 2 (disc), 5/2 (sphere)."""
    return 2.0 if dim == 2 else 2.5


@functools.cache
def _run(device: str, dim: int, mus: tuple[float, ...], theta: float, u0: float, t_end: float):
    """Particles k on floor k (wall material with friction mus[k]), gravity tilted by theta
    (downslope +x), initial velocity u0 along +x, no spin. Returns (sim, mu, t, x, v, w, slip)
    sampled every SAMPLE steps; slip = velocity of the contact point along x."""
    n = len(mus)
    m_probe = RHO * (math.pi * R * R if dim == 2 else 4.0 / 3.0 * math.pi * R**3)
    kn = OMEGA_N2 * m_probe
    grav = np.zeros(dim)
    grav[0], grav[-1] = G * math.sin(theta), -G * math.cos(theta)
    lanes = [-0.6 + 0.3 * k for k in range(n)]
    if dim == 2:
        walls = tuple(Segment((-0.95, h), (0.95, h), material=f"m{k}") for k, h in enumerate(lanes))
        lo, hi = (-1.0, -1.0), (1.0, 1.0)
    else:
        walls = tuple(
            Rect((0.0, y, 0.0), (0.95, 0.0, 0.0), (0.0, 0.1, 0.0), material=f"m{k}") for k, y in enumerate(lanes)
        )
        lo, hi = (-1.0,) * 3, (1.0,) * 3
    sc = Scene(
        dim=dim, radius=np.full(n, R), density=RHO, contact=linear(kn, 0.3), domain=domain(lo, hi), walls=walls,
        wall_contacts={f"m{k}": linear(kn, 0.3, mu) for k, mu in enumerate(mus)}, gravity=grav,
    )
    sink = float(sc.mass[0]) * G * math.cos(theta) / kn  # static overlap [m]
    x = np.zeros((n, dim))
    v = np.zeros((n, dim))
    v[:, 0] = u0
    x[:, 0] = -0.5
    if dim == 2:
        x[:, 1] = np.array(lanes) + R - sink
    else:
        x[:, 1] = lanes
        x[:, 2] = R - sink
    sim = Simulation(sc, x, v, device=device, precision="float64")
    ts, xs, vs, ws = [], [], [], []
    for _ in range(int(math.ceil(t_end / (sim.dt * SAMPLE)))):
        sim.advance(SAMPLE)
        xx, vv, ww = state(sim)
        ts.append(sim.time)
        xs.append(xx)
        vs.append(vv)
        ws.append(ww)
    t, xs, vs, ws = np.array(ts), np.array(xs), np.array(vs), np.array(ws)
    # contact point at -r e_z: v + w x (-r e_z); x component: 2D u + w r, 3D u - w_y r
    slip = vs[:, :, 0] + ws * R if dim == 2 else vs[:, :, 0] - ws[:, :, 1] * R
    return sim, mus, t, xs, vs, ws, slip


@pytest.mark.parametrize("dim", [2, 3], ids=["disc", "sphere"])
def test_slip_to_roll_flat_floor(device, dim):
    u0, mus = 1.0, (0.2, 0.5)
    c = 1.0 + _rot(dim)  # slip decelerates at (1 + m r^2/I) mu g: 3 mu g disc, 3.5 mu g sphere
    frac = 1.0 / c * _rot(dim)  # u_final/u0 = (m r^2/I)/(1 + m r^2/I): 2/3 disc, 5/7 sphere
    assert math.isclose(frac, 2 / 3 if dim == 2 else 5 / 7)
    t_end = 1.4 * u0 / (c * min(mus) * G)
    sim, mus, t, _x, v, w, slip = _run(device, dim, mus, 0.0, u0, t_end)
    for k, mu in enumerate(mus):
        t_s_cf = u0 / (c * mu * G)  # disc u0/(3 mu g), sphere 2 u0/(7 mu g)
        sliding = slip[:, k] > 0.05 * u0
        fit = np.polyfit(t[sliding], slip[sliding, k], 1)
        t_s = -fit[1] / fit[0]
        # issue target 1 %; expected deviation ~ delta/(2r) = 1.5e-3 (lever arm r - delta/2)
        assert abs(t_s / t_s_cf - 1) <= 0.01, f"mu={mu}: t_s {t_s:.5g} vs {t_s_cf:.5g}"
        rolling = t > 1.1 * t_s_cf
        assert rolling.sum() >= 20  # enough of the rolling phase was run
        u_f = float(v[rolling, k, 0].mean())
        assert abs(u_f / (frac * u0) - 1) <= 0.01, f"mu={mu}: u_final {u_f:.5g} vs {frac * u0:.5g}"
        # rolling: the contact point is at rest up to the tangential spring's oscillation: it sticks
        # with the capped force mu m g, oscillating about 0 in the mode of mass m_t = m/c, so the
        # contact-point velocity amplitude is mu m g/(m_t omega_t) = c mu g/omega_t (x2 margin:
        # measured 1.2x, leapfrog's slightly shifted frequency and the last sliding step)
        m, inertia = float(sim.scene.mass[0]), float(sim.scene.inertia[0])
        kt = sim.scene.wall_contact(sim.walls[k]).kt
        omega_t = math.sqrt(kt * (1 / m + R * R / inertia))
        assert np.max(np.abs(slip[rolling, k])) <= 2.0 * c * mu * G / omega_t
        spin = w[rolling, k] if dim == 2 else w[rolling, k, 1]
        assert abs(abs(float(spin.mean())) * R / u_f - 1) <= 0.01  # rolling without slip: |w| r = u


@pytest.mark.parametrize("dim", [2, 3], ids=["disc", "sphere"])
def test_incline_roll_below_and_slip_above_critical_angle(device, dim):
    theta = math.radians(30.0)
    ratio = 1.0 + _rot(dim)  # critical tan(theta) = 3 mu (disc), 3.5 mu (sphere)
    mu_roll, mu_slip = math.tan(theta) / (0.8 * ratio), math.tan(theta) / (1.25 * ratio)
    sim, _mus, t, x, v, w, slip = _run(device, dim, (mu_roll, mu_slip), theta, 0.0, 0.15)
    gs, gc = G * math.sin(theta), G * math.cos(theta)
    # roll (tan(theta) = 0.8 of critical): a = g sin / (1 + I/(m r^2)) = 2/3 (disc), 5/7 (sphere) g sin
    a_roll = gs * _rot(dim) / ratio
    assert math.isclose(a_roll, (2 / 3 if dim == 2 else 5 / 7) * gs)
    # slip (1.25 of critical): a = g (sin - mu cos), angular acceleration mu g cos (m r^2/I) / r
    a_slip = gs - mu_slip * gc
    alpha_slip = mu_slip * gc * _rot(dim) / R  # 2 mu g cos/r (disc), 5 mu g cos/(2 r) (sphere)
    m, inertia = float(sim.scene.mass[0]), float(sim.scene.inertia[0])
    kt = sim.scene.wall_contact(sim.walls[0]).kt
    omega_t = math.sqrt(kt * (1 / m + R * R / inertia))
    for k, a_cf in ((0, a_roll), (1, a_slip)):
        # x(t) = x0 + a t^2 / 2: the quadratic fit averages the tangential spring's oscillation
        a = 2.0 * np.polyfit(t, x[:, k, 0], 2)[0]
        # 1 % (the slip-to-roll target); expected deviation O(delta/r) ~ 1e-3 for rolling, ~0 sliding
        assert abs(a / a_cf - 1) <= 0.01, f"particle {k}: a {a:.5g} vs {a_cf:.5g}"
    # rolling: the contact point does not slide (up to the spring oscillation from the unloaded
    # start, amplitude (required static force)/(m_t omega_t) <= g sin/omega_t)
    assert np.max(np.abs(slip[:, 0])) <= 2.0 * gs / omega_t
    # sliding: the contact point accelerates down the slope at a - alpha r > 0
    spin = w[:, 1] if dim == 2 else w[:, 1, 1]
    alpha = abs(np.polyfit(t, spin, 1)[0])
    assert abs(alpha / alpha_slip - 1) <= 0.01, f"alpha {alpha:.5g} vs {alpha_slip:.5g}"
    assert slip[-1, 1] >= 0.9 * (a_slip - alpha_slip * R) * t[-1]
