"""Issue 6, heavy stability cases: friction 0 and friction 10.

Fast: a polydisperse packing (radii 0.8-1.2 mm, 240 discs) settles in a 3 cm box with mu = 0
and mu = 10 (pairs and walls): finite, at rest, the walls carry its weight, and every contact
obeys its law (no tangential force at mu = 0, |ft| <= mu fn at mu = 10).
Validation: the same packing after its right wall is taken away (a dam break onto a 15 cm
floor): at mu = 10 it holds a pile with a steeper free surface than at mu = 0, where the grains
flow off the floor.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain, lattice_polydisperse, linear, wall_load_window
from warpdem.walls import Segment

G = 9.81
W = 0.03  # box width [m]
D_MEAN = 2e-3  # mean diameter [m]


def _packing(device: str, mu: float) -> tuple[Simulation, float]:
    lo, hi = np.array([0.0, 0.0]), np.array([W, 0.1])
    x, r = lattice_polydisperse(2, 240, lo, hi, 0.8e-3, 1.2e-3, 5)
    walls = (
        Segment((0.0, 0.0), (0.15, 0.0), name="floor"),
        Segment((0.0, 0.1), (0.0, 0.0), name="left"),
        Segment((W, 0.0), (W, 0.1), name="gate"),
    )
    sc = Scene(
        dim=2,
        radius=r,
        density=2500.0,
        contact=linear(1e5, 0.3, mu),
        domain=domain((-0.01, -0.01), (0.16, 0.12)),
        walls=walls,
        gravity=np.array([0.0, -G]),
    )
    sim = Simulation(sc, x, device=device, precision="float64", dt_fraction=0.1)
    return sim, float(sc.mass.sum()) * G


def _settle(sim: Simulation, weight: float, max_chunks: int, t_min: float = 0.0) -> dict:
    """Run in chunks of 1000 steps until KE < 1e-6 x weight x mean diameter (and t >= t_min)."""
    for _ in range(max_chunks):
        sim.advance(1000, store=True)
        d = sim.diagnostics()
        if d["kinetic_energy_J"] < 1e-6 * weight * D_MEAN and sim.time >= t_min:
            return d
    return d


@functools.cache
def _settled(device: str, mu: float):
    sim, weight = _packing(device, mu)
    d = _settle(sim, weight, 60)
    return sim, weight, d


@pytest.mark.parametrize("mu", [0.0, 10.0])
def test_packing_settles_at_friction_0_and_10(device, mu):
    sim, weight, d = _settled(device, mu)
    assert d["kinetic_energy_J"] < 1e-6 * weight * D_MEAN, "did not settle in 60,000 steps"
    x = sim.positions()
    assert np.all(np.isfinite(x)) and sim.removed_count == 0
    # Static equilibrium: the walls carry the weight. One step's load is W + sum m a of the remaining
    # vibration, which the settling test does not bound tightly (|sum m v| <= sqrt(2 KE m_total) = 3.7e-4 N s
    # at its KE, over a contact time of ~0.6 ms: up to 3 % of W; measured 6e-4 on the CPU, 4.6e-3 on an H100).
    # Over a window of N steps the leapfrog gives exactly sum m v_N - sum m v_0 = dt sum_k (R_k + R_{k+1})/2,
    # R_k = -(wall load)_k - W (pair forces cancel), so the window's mean load is W to within
    # |sum m v_N - sum m v_0| / (N dt W) <= 2 sqrt(2 KE_max m_total) / (N dt W): under 1e-3 for N dt >= 0.05 s
    # (measured, cpu: 1.9e-6 at mu = 0, 2.2e-5 at mu = 10; the bound from the measured KE: 7.8e-4, 7.4e-4).
    m_tot = weight / G
    n_win = int(math.ceil(0.05 / sim.dt))
    loads, p, ke = wall_load_window(sim, n_win)
    res = -loads - weight
    impulse = sim.dt * float(0.5 * (res[:-1] + res[1:]).sum())
    assert abs((p[1] - p[0]) - impulse) <= 1e-9 * weight * n_win * sim.dt, (p[1] - p[0], impulse)
    assert np.all(np.abs(p) <= np.sqrt(2.0 * ke * m_tot) * (1 + 1e-12))  # (Cauchy-Schwarz)
    mean = float(0.5 * (loads[:-1] + loads[1:]).mean())
    assert abs(mean / -weight - 1.0) <= 1e-3, f"vertical, window mean: {mean / -weight - 1:.3g}"
    c = sim.contacts()
    ft = np.linalg.norm(c["ft"], axis=1)
    if mu == 0.0:
        assert np.all(ft == 0.0)  # frictionless: the tangential law is compiled out
        assert d["friction_dissipated_J"] == 0.0
    else:
        # Coulomb cap, to float64 rounding of the projection (1e-12 relative)
        assert np.all(ft <= mu * c["fn"] * (1 + 1e-12) + 1e-15)
        assert d["friction_dissipated_J"] > 0.0


def _surface_angle_deg(sim: Simulation) -> tuple[float, float]:
    """(angle of the free surface [deg], pile height [m]): the top of each 2 d wide column of
    grains, a straight-line fit between 20 % and 80 % of the pile height."""
    x, r = sim.positions(), sim.radii()
    top = x[:, 1] + r
    bins = np.digitize(x[:, 0], np.arange(0.0, 0.15, 2 * D_MEAN))
    cols = np.array([(x[bins == b, 0].mean(), top[bins == b].max()) for b in np.unique(bins)])
    h = cols[:, 1].max()
    sel = (cols[:, 1] > 0.2 * h) & (cols[:, 1] < 0.8 * h)
    if sel.sum() < 3:
        return 0.0, h
    slope = np.polyfit(cols[sel, 0], cols[sel, 1], 1)[0]
    return math.degrees(math.atan(abs(slope))), h


@pytest.mark.validation
def test_friction_10_pile_holds_a_steeper_angle_than_friction_0(device):
    """Measured (cpu, float64): mu = 0 lost 237 of 240 grains off the floor, no pile left; mu = 10
    kept 236 with a 12.0 deg surface, 20 mm high (mu = 0.5: 5.2 deg, for reference). Discs roll
    freely (no rolling resistance), so even mu = 10 gives a low angle; the rule asserted: mu = 10
    holds a pile of at least half the box's bed height with a surface of at least 8 deg, mu = 0
    holds none (less than 20 % of the grains stay, pile under 2 d)."""
    out = {}
    for mu in (0.0, 10.0):
        sim, weight = _packing(device, mu)
        _settle(sim, weight, 60)
        h0 = float((sim.positions()[:, 1] + sim.radii()).max())
        t_open = sim.time
        sim.set_wall_active("gate", False)
        _settle(sim, weight, 150, t_min=t_open + 0.05)
        assert np.all(np.isfinite(sim.positions()))
        angle, h = _surface_angle_deg(sim)
        out[mu] = (angle, h, h0, sim.n / sim.scene.count)
    a10, h10, h0, kept10 = out[10.0]
    a0, h0_, _, kept0 = out[0.0]
    assert kept10 > 0.95 and h10 >= 0.5 * h0 and a10 >= 8.0, out
    assert kept0 < 0.2 and h0_ < 2 * D_MEAN, out
    assert a10 > a0
