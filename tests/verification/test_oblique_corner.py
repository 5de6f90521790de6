"""Issue 3, item 7: oblique impacts with friction never gain energy (and slide exactly at the
Coulomb cap when they slide throughout); contact with a segment's end point (the slot
corner) behaves like contact with a fixed disc of zero radius.

A fixed zero-radius disc at p exerts a force along n = (x - p)/|x - p| that depends only on the
overlap r - |x - p| and the normal velocity, exactly as a flat wall does along its normal. So:
  * head-on (velocity along n): the corner impact equals a flat-wall impact at the same onset
    phase (same exit speed, exit direction reversed, no spin), to rounding;
  * oblique, frictionless: the force is central about p, so the angular momentum about p is
    conserved exactly by the leapfrog ((x_{n+1} - p) x v_{n+1/2} = (x_n - p) x v_{n+1/2}, and the
    kick is parallel to x_{n+1} - p), damping included; this fails for any other normal.
(A "tiny heavy disc" reference is not expressible: density is per scene, so mass goes with r^2.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain, kinetic_by_id, linear, state
from warpdem.walls import Plane, Segment

R = 0.01
RHO = 1000.0
V0 = 0.5
MU = 0.3
FLOOR = -0.5
ANGLES = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0)  # from the normal [deg]
SLIDING = (75.0, 85.0)  # tan(alpha) > (1 + m r^2/I) mu (1 + e): 1.8 disc, 2.1 sphere


def _kn(dim: int) -> float:
    return 1e5 if dim == 2 else 1e5 * 4.0 * R / 3.0  # same kn/m in 2D (t = 1 m) and 3D


def _oblique_sim(device: str, dim: int):
    """Rows k: particle k hits the floor at ANGLES[k]; rows K + 2k, K + 2k + 1: pair k at ANGLES[k]
    (line of centres along e_0, relative velocity at ANGLES[k] from it). zeta = 0 (elastic normal
    law: any energy gain would show), mu = 0.3, kt = kn."""
    K = len(ANGLES)
    n = 3 * K
    up = dim - 1
    if dim == 2:
        walls, lo, hi = (Segment((-0.95, FLOOR), (0.95, FLOOR)),), (-1.0, -1.0), (1.0, 1.0)
        t_dir = np.array([1.0, 0.0])
        side = np.array([0.0, 1.0])  # pair tangential direction
    else:
        walls, lo, hi = (Plane((0.0, 0.0, FLOOR), (0.0, 0.0, 1.0)),), (-1.0,) * 3, (1.0,) * 3
        t_dir = np.array([math.cos(0.5), math.sin(0.5), 0.0])  # not along an axis
        side = np.array([0.0, math.cos(0.3), math.sin(0.3)])
    sc = Scene(
        dim=dim, radius=np.full(n, R), density=RHO, contact=linear(_kn(dim), 0.0, MU), domain=domain(lo, hi),
        walls=walls, gravity=np.zeros(dim),
    )
    dt = 0.05 * sc.critical_time_step()
    x, v = np.zeros((n, dim)), np.zeros((n, dim))
    normal_e = np.zeros(dim)
    normal_e[up] = 1.0
    for k, a in enumerate(np.radians(ANGLES)):
        vn, vt = V0 * math.cos(a), V0 * math.sin(a)
        x[k, 0] = -0.8 + 0.12 * k
        x[k, up] = FLOOR + R + 3.3 * vn * dt  # contact starts after ~3 steps
        v[k] = -vn * normal_e + vt * t_dir
        i, j = K + 2 * k, K + 2 * k + 1
        x[i, 0] = -0.8 + 0.12 * k
        x[i, up] = 0.4
        x[j] = x[i]
        x[j, 0] += 2 * R + 3.3 * vn * dt
        v[i] = 0.5 * (vn * np.eye(dim)[0] + vt * side)
        v[j] = -v[i]
    sim = Simulation(sc, x, v, device=device, precision="float64", dt=dt)
    m, inertia = float(sc.mass[0]), float(sc.inertia[0])
    omega_max = math.sqrt(2 * sc.contact.kt * (1 / m + R * R / inertia))  # pair tangential mode
    return sim, v, omega_max * dt


@pytest.mark.parametrize("dim", [2, 3])
def test_oblique_frictional_impacts_never_gain_energy(device, dim):
    sim, v0, wdt = _oblique_sim(device, dim)
    K = len(ANGLES)
    e_start = kinetic_by_id(sim)
    total0 = float(e_start.sum())
    # leapfrog's in-contact energy deficit/excess and the per-collision kink error are bounded by
    # (omega dt)^2/4 of the energy involved (harmonic mode; measured ~(omega dt)^2/6 for kinks)
    tol = 0.25 * wdt * wdt
    worst = -math.inf
    sliders = {k for k, a in enumerate(ANGLES) if a in SLIDING}
    sliders |= {K + 2 * k for k in set(sliders)}  # pair owners (equal radii: the lower row owns)
    cap_checks = 0
    for _ in range(400):
        sim.advance(1, store=True)
        d = sim.diagnostics()
        e_mech = d["kinetic_energy_J"] + d["rotational_energy_J"] + d["elastic_energy_J"]
        worst = max(worst, e_mech / total0 - 1.0)
        c = sim.contacts()
        for i, j, fn, ft in zip(c["i"], c["j"], c["fn"], c["ft"], strict=True):
            if min(i, j) in sliders or (j < 0 and i in sliders):
                # gross sliding: the tangential force sits on the Coulomb cap at every contact step
                assert abs(np.linalg.norm(ft) - MU * fn) <= 1e-12 * fn, (i, j, np.linalg.norm(ft) / fn)
                cap_checks += 1
    assert cap_checks >= 4 * 20, "the sliding impacts were not seen"
    assert worst <= tol, f"mechanical energy rose by {worst:.3g} of E0 (tolerance {tol:.3g})"
    assert sim.diagnostics()["contacts"] == 0, "some impact is not over"
    e_end = kinetic_by_id(sim)
    gain = e_end / e_start - 1.0
    # every particle leaves with no more energy than it came with (friction only removes)
    assert np.all(gain <= tol), f"energy gains {gain[gain > tol]}"
    # head-on (alpha = 0): no friction work, energy kept to the kink error; oblique: friction did
    # work beyond the discretisation error (measured losses 2.3 % at 15 deg to 26 % at 60 deg)
    assert abs(gain[0]) <= tol and abs(gain[K]) <= tol and abs(gain[K + 1]) <= tol
    assert np.all(gain[1:K] < -2 * tol) and np.all(gain[K + 2 :] < -2 * tol)
    _, v, _ = state(sim)
    up = dim - 1
    for k, a in enumerate(ANGLES):
        if a not in SLIDING:
            continue
        # gross sliding on the (fixed-normal) wall: |F_t| = mu F_n at every step, so the impulses
        # obey |dv_t| = mu |dv_n| exactly (to rounding). (A pair's normal turns during contact, so
        # there only the per-step cap is exact, checked above.)
        dv = v[k] - v0[k]
        dvn = abs(dv[up])
        dvt = float(np.linalg.norm(np.delete(dv, up)))
        assert dvn > 1.5 * V0 * math.cos(math.radians(a)), "no normal rebound"
        assert abs(dvt - MU * dvn) <= 1e-9 * dvn, f"alpha {a}: dv_t/dv_n = {dvt / dvn:.12f}"


# ----------------------------------------------------------------------------- the slot corner
LEDGES = np.array([[-0.6, 0.0], [-0.3, 0.0], [0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])  # end points p [m]
HEAD_ON = (-75.0, -40.0, 0.0, 40.0, 75.0)  # approach direction from the segment's outward axis [deg]


def _corner_scene(contact, n: int) -> Scene:
    """Five ledges ending at LEDGES (each a Segment from p - (0.1, 0) to p) and a flat reference floor."""
    walls = tuple(Segment(p - np.array([0.1, 0.0]), p, name=f"ledge{k}") for k, p in enumerate(LEDGES))
    walls += (Segment((-0.9, FLOOR), (0.9, FLOOR), name="floor"),)
    return Scene(
        dim=2, radius=np.full(n, R), density=RHO, contact=contact, domain=domain((-1.0, -1.0), (1.0, 1.0)),
        walls=walls, gravity=np.zeros(2),
    )


def test_corner_head_on_equals_flat_wall_impact(device):
    """Damped (zeta = 0.3), frictional (mu = 0.3) head-on impacts on the five end points from
    five directions, and one normal impact on the flat floor with the same onset phase."""
    n = len(HEAD_ON) + 1
    sc = _corner_scene(linear(1e5, 0.3, MU), n)
    dt = 0.05 * sc.critical_time_step()
    gap = 3.3 * V0 * dt
    x, v = np.zeros((n, 2)), np.zeros((n, 2))
    dirs = np.array([[math.cos(math.radians(t)), math.sin(math.radians(t))] for t in HEAD_ON])
    x[:-1] = LEDGES + (R + gap) * dirs
    v[:-1] = -V0 * dirs
    x[-1] = (0.0, FLOOR + R + gap)
    v[-1] = (0.0, -V0)
    sim = Simulation(sc, x, v, device=device, precision="float64", dt=dt)
    sim.advance(300)
    xs, vs, ws = state(sim)
    ref_speed = vs[-1, 1]
    ref_gap = xs[-1, 1] - FLOOR - R
    assert 0.2 * V0 < ref_speed < V0, "the reference impact must have happened (damped rebound)"
    for k in range(len(HEAD_ON)):
        rel = xs[k] - LEDGES[k]
        # same exit speed, straight back along the approach line, same distance travelled since:
        # the end point pushes along (x - p) with the flat wall's law (rounding: 1e-12 of the values)
        assert abs(np.dot(vs[k], dirs[k]) - ref_speed) <= 1e-9 * V0
        assert abs(dirs[k][0] * vs[k][1] - dirs[k][1] * vs[k][0]) <= 1e-9 * V0
        assert abs(np.linalg.norm(rel) - R - ref_gap) <= 1e-9 * R
    assert np.all(np.abs(ws) <= 1e-9 * V0 / R), "head-on: no tangential force, no spin"


def test_corner_oblique_frictionless_is_central(device):
    """Frictionless, damped oblique impacts on the end points at impact parameters b = 0.2 .. 0.9 r:
    the angular momentum about the end point is conserved to rounding, the particle is deflected,
    the energy falls (damping)."""
    bs = np.array([0.2, 0.4, 0.6, 0.75, 0.9]) * R
    n = len(bs)
    sc = _corner_scene(linear(1e5, 0.3), n)
    dt = 0.05 * sc.critical_time_step()
    u = np.array([-math.cos(0.4), -math.sin(0.4)])  # incoming direction, from the upper right
    perp = np.array([-u[1], u[0]])
    x = LEDGES - (R + 5 * V0 * dt) * u + bs[:, None] * perp
    v = np.tile(V0 * u, (n, 1))
    sim = Simulation(sc, x, v, device=device, precision="float64", dt=dt)
    m = float(sc.mass[0])

    def ang_mom(xx, vv):
        rel = xx - LEDGES
        return m * (rel[:, 0] * vv[:, 1] - rel[:, 1] * vv[:, 0])

    l0 = ang_mom(x, v)
    e0 = kinetic_by_id(sim)
    sim.advance(400, store=True)
    assert sim.diagnostics()["contacts"] == 0
    xs, vs, _ = state(sim)
    l1 = ang_mom(xs, vs)
    # central force about p: L_p exact up to rounding (positions ~0.6 m carry 1e-16 relative per step)
    assert np.all(np.abs(l1 - l0) <= 1e-11 * m * V0 * R), f"dL/(m v r) = {(l1 - l0) / (m * V0 * R)}"
    cos_defl = (vs @ u) / np.linalg.norm(vs, axis=1)
    assert np.all(cos_defl < math.cos(math.radians(10.0))), "every particle was deflected"
    assert np.all(kinetic_by_id(sim) < e0), "damping removed energy"
