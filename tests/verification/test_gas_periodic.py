"""Issue 3, items 5 and 6: an elastic granular gas conserves energy to O(dt^2); pair
collisions conserve momentum to rounding; a pair colliding across a periodic boundary behaves
like the same pair away from it (2D and 3D).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from tests.verification.helpers import (
    EPS64,
    Scene,
    Simulation,
    box_2d,
    box_3d_planes,
    domain,
    lattice_polydisperse,
    linear,
    state,
)

L = 0.1  # box edge [m]


def _gas_scene(dim: int, n: int, seed: int, *, periodic: bool, contact) -> tuple[Scene, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = np.zeros(dim), np.full(dim, L)
    s = 2.0 if dim == 2 else 3.0  # 2D discs r in [1.6, 2.4] mm, 3D spheres r in [2.4, 3.6] mm
    x, r = lattice_polydisperse(dim, n, lo, hi, 0.8e-3 * s, 1.2e-3 * s, seed)
    if periodic:
        dom, walls = domain(lo, hi, (True,) * dim), ()
    else:
        dom, walls = domain(lo - 0.01, hi + 0.01), (box_2d(lo, hi) if dim == 2 else box_3d_planes(lo, hi))
    sc = Scene(dim=dim, radius=r, density=1000.0, contact=contact, domain=dom, walls=walls, gravity=np.zeros(dim))
    v = rng.normal(size=(n, dim)) * 0.5  # [m/s]; kn below keeps the overlaps < 1 % d
    return sc, x, v


@functools.cache
def _elastic_gas(device: str, dim: int, refine: int) -> tuple[np.ndarray, float]:
    """Energy error (E(t) - E0)/E0 sampled at the same times (every 2 coarse steps) over
    0.02 s (~2000 contacts), dt = 0.2 dt_crit / refine. Returns (errors, omega_max dt)."""
    kn = 2e6 if dim == 2 else 8e3
    sc, x, v = _gas_scene(dim, 100, 3, periodic=False, contact=linear(kn))
    dt = 0.2 * sc.critical_time_step() / refine
    sim = Simulation(sc, x, v, device=device, precision="float64", dt=dt)
    e0 = sim.diagnostics()["energy_total_J"]
    errs = []
    for _ in range(int(round(0.02 / (2 * refine * dt)))):
        sim.advance(2 * refine, store=True)
        errs.append(sim.diagnostics()["energy_total_J"] / e0 - 1.0)
    omega = math.sqrt(2 * kn / float(sc.mass.min()))  # stiffest mode: pair of the lightest
    return np.array(errs), omega * dt


@pytest.mark.parametrize("dim", [2, 3])
def test_elastic_gas_energy_error_is_second_order(device, dim):
    coarse, wdt = _elastic_gas(device, dim, 1)
    fine, wdt2 = _elastic_gas(device, dim, 2)
    assert len(coarse) == len(fine) >= 400
    for errs, w in ((coarse, wdt), (fine, wdt2)):
        # leapfrog conserves a shadow energy E~ = E - (omega dt / 2)^2 U_el (harmonic contact),
        # so during contacts |E - E~| <= (omega dt)^2/4 x E0; the per-collision kink errors are
        # smaller (their random walk over ~2000 contacts is measured at ~1e-3 of the bound)
        assert np.max(np.abs(errs)) <= 0.25 * w * w, f"max |dE|/E0 {np.max(np.abs(errs)):.3g} > {0.25 * w * w:.3g}"
    # order: each collision's error (kink at contact onset/end, in-contact deficit) scales as
    # dt^2 with a random phase, so the run's total is a random walk; the RMS of the sample-to-
    # sample increments averages ~2000 collisions and halving dt must divide it by ~4
    # (order p = log2(ratio) in [1.6, 2.4]; measured 3.7-4.5 over 4 seeds, 2D and 3D)
    ratio = np.sqrt(np.mean(np.diff(coarse) ** 2) / np.mean(np.diff(fine) ** 2))
    assert 2**1.6 <= ratio <= 2**2.4, f"increment RMS ratio {ratio:.3g} (order {math.log2(ratio):.2f})"


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_collisions_conserve_momentum(device, dim):
    """Frictional, damped gas in a fully periodic box (no walls): total momentum is conserved
    to rounding through ~1000 contacts with normal, tangential and spin coupling."""
    kn = 2e6 if dim == 2 else 8e3
    sc, x, v = _gas_scene(dim, 100, 5, periodic=True, contact=linear(kn, 0.3, 0.5))
    rng = np.random.default_rng(11)
    spins = rng.normal(size=(100,) if dim == 2 else (100, 3)) * 200.0  # [rad/s], ~ v/r
    sim = Simulation(sc, x, v, spins, device=device, precision="float64")
    m = sc.mass
    p0 = (m[:, None] * v).sum(0)
    scale = float((m[:, None] * np.abs(v)).sum())  # sum m |v| [kg m/s]
    steps, contacts = 2000, 0
    for _ in range(steps // 100):
        sim.advance(100, store=True)
        contacts += int(sim.diagnostics()["contacts"])
    assert contacts >= 20, "the gas must actually collide"
    assert sim.n == 100 and sim.removed_count == 0
    _, vel, _ = state(sim)
    ids = np.sort(sim.ids())
    p = (m[ids, None] * vel).sum(0)
    # momentum drained into heat would show; rounding: each step rounds every v update
    # (<= eps |v| per component) and the force sums (<= eps sum |F| dt, F dt <= m |v| per
    # contact): worst case 4 eps sum m |v| per step
    assert np.all(np.abs(p - p0) <= 4 * EPS64 * steps * scale), f"dP = {p - p0}, scale {scale:.3g}"
    # and it did change the individual momenta by O(1) (so the test can fail)
    assert np.abs(vel - v[ids]).max() > 0.1


def _periodic_pair_sim(device: str, dim: int):
    """Two oblique, spinning, frictional pairs in one fully periodic box: pair A (0, 1) straddles
    the box corner (its particles sit on opposite faces along every axis), pair B (2, 3) is the
    same pair at the box centre. Particles 0 and 2 are the larger: they own the pair."""
    r1, r2 = 2.0e-3, 1.5e-3
    m_small = 1000.0 * (math.pi * r2 * r2 if dim == 2 else 4.0 / 3.0 * math.pi * r2**3)
    kn = 2e8 * m_small  # overlap < 1 % d at 0.6 m/s
    sc = Scene(
        dim=dim, radius=np.array([r1, r2, r1, r2]), density=1000.0, contact=linear(kn, 0.3, 0.4, zeta_t=0.2),
        domain=domain(np.zeros(dim), np.full(dim, L), (True,) * dim), gravity=np.zeros(dim),
    )
    sep = np.array([0.6, 0.7, 0.4][:dim])
    sep *= (r1 + r2 + 0.3e-3) / np.linalg.norm(sep)  # 0.3 mm gap along the line of centres
    rel_v = np.array([-0.6, 0.05]) if dim == 2 else np.array([-0.6, -0.1, 0.2])  # oblique approach [m/s]
    a0, a1 = 0.5 * sep, np.mod(-0.5 * sep, L)  # 1 wraps to the far side of the corner on every axis
    b0, b1 = np.full(dim, L / 2) + 0.5 * sep, np.full(dim, L / 2) - 0.5 * sep
    x = np.array([a0, a1, b0, b1])
    v = np.array([0.5 * rel_v, -0.5 * rel_v, 0.5 * rel_v, -0.5 * rel_v])
    w0 = np.array([300.0, -150.0]) if dim == 2 else np.array([[30.0, -80.0, 300.0], [-100.0, 50.0, -150.0]])
    sim = Simulation(sc, x, v, np.concatenate([w0, w0]), device=device, precision="float64")
    return sim, v


@pytest.mark.parametrize("dim", [2, 3])
def test_collision_across_periodic_boundary_matches_interior(device, dim):
    sim, v0 = _periodic_pair_sim(device, dim)
    box = np.full(dim, L)
    fn_max = 0.0
    steps_in_contact = 0
    for _ in range(700):
        sim.advance(1, store=True)
        c = sim.contacts()
        if c["fn"].size == 0:
            continue
        pairs = sorted(zip(c["i"].tolist(), c["j"].tolist(), range(c["fn"].size), strict=True))
        assert [(i, j) for i, j, _ in pairs] == [(0, 1), (2, 3)], "both pairs in contact at the same steps"
        ka, kb = pairs[0][2], pairs[1][2]
        steps_in_contact += 1
        fn_max = max(fn_max, float(c["fn"][kb]))
        # same contact at every step: the two pairs differ only in rounding (|x| ~ L vs L/2), i.e.
        # eps L ~ 2e-17 m on overlaps ~ 1e-5 m, relative 1e-12 per step; 1e-8 leaves room for its
        # growth over the ~100 contact steps
        assert abs(c["fn"][ka] - c["fn"][kb]) <= 1e-8 * fn_max
        assert np.allclose(c["ft"][ka], c["ft"][kb], rtol=0, atol=1e-8 * fn_max)
        assert np.allclose(c["normal"][ka], c["normal"][kb], rtol=0, atol=1e-10)
    assert steps_in_contact >= 20, "the pairs never collided"
    x, v, w = state(sim)
    da = (x[0] - x[1]) - box * np.round((x[0] - x[1]) / box)  # minimum image
    db = x[2] - x[3]
    assert np.allclose(da, db, rtol=0, atol=1e-9 * L)
    assert np.allclose(v[:2], v[2:], rtol=0, atol=1e-8 * np.abs(v0).max())
    assert np.allclose(w[:2], w[2:], rtol=0, atol=1e-8 * 300.0)
    # the collision really happened: the normal relative velocity reversed, spins changed
    n = db / np.linalg.norm(db)
    assert np.dot(v[2] - v[3], n) > 0 > np.dot(v0[2] - v0[3], n)
    assert np.abs(w[2:] - (np.array([300.0, -150.0]) if dim == 2 else 0.0)).max() > 1.0
