"""Issue 3, items 4 and 8: a static polydisperse packing carries its weight on the walls, and
the energy books close over the damped settling run that builds it.

Packing: 2000 discs (radii uniform in [0.8, 1.2] mm, 25 rows; "a few thousand" in the issue,
kept at 2000 for the 2-core CPU budget), mu = 0.5 (pairs and walls), zeta = 0.9, dt = 0.9 of
the packed-region stability limit (Scene.damped_time_step_limit(packed=True)), float64,
dropped from a loose lattice into a box of four Segments.
Settled = kinetic energy below 1e-7 of (total weight x mean diameter), run in chunks of 1000
steps (at most 60 chunks: a packing that does not settle fails the precondition).
A small 3D run (200 spheres in a box of six Planes, run to KE < 1e-4 W d: most of the energy is
dissipated by then) checks the books' 3D terms (torques on 3-vector spins) as well.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.verification.helpers import (
    Scene,
    Simulation,
    box_2d,
    box_3d_planes,
    domain,
    lattice_polydisperse,
    linear,
)

G = 9.81
RMIN, RMAX = 0.8e-3, 1.2e-3


@functools.cache
def settled_packing(device: str, dim: int, n2d: int = 2000):
    """Settle the packing; returns (sim, samples) with samples = [(time, diagnostics)]."""
    if dim == 2:
        n, width, kn = n2d, 0.1 * n2d / 1000, 2.5e5  # 25 rows whatever n
        ncol = int((width - 2 * RMAX) // (2.04 * RMAX)) + 1
        height = (n // ncol + 2) * 2.04 * RMAX
        lo, hi = np.zeros(2), np.array([width, height])
        walls = box_2d(lo, (width, 1.5 * height))
        dom = domain((-0.01, -0.01), (width + 0.01, 1.6 * height))
    else:
        n, width, kn = 200, 0.016, 333.0  # kn/m as in 2D: sphere mass = (4 r/3) x disc mass (t = 1 m)
        ncol = int((width - 2 * RMAX) // (2.04 * RMAX)) + 1
        height = (n // ncol**2 + 2) * 2.04 * RMAX
        lo, hi = np.zeros(3), np.array([width, width, height])
        walls = box_3d_planes(lo, (width, width, 1.5 * height))
        dom = domain((-0.01,) * 3, (width + 0.01, width + 0.01, 1.6 * height))
    x, r = lattice_polydisperse(dim, n, lo, hi, RMIN, RMAX, seed=7)
    grav = np.zeros(dim)
    grav[-1] = -G
    sc = Scene(dim=dim, radius=r, density=2500.0, contact=linear(kn, 0.9, 0.5), domain=dom, walls=walls, gravity=grav)
    # 0.9 of the packed-region limit (dt_fraction ~0.14 at zeta = 0.9, not 0.2): above it a settled
    # packing chatters, its wall load alternating step to step (tests/stability/test_stability_chatter.py)
    sim = Simulation(sc, x, device=device, precision="float64", dt=0.9 * sc.damped_time_step_limit(packed=True))
    weight = float(sc.mass.sum()) * G
    settled = (1e-7 if dim == 2 else 1e-4) * weight * (RMIN + RMAX)
    samples = [(sim.time, sim.diagnostics())]
    for _ in range(90 if n > 2000 else 60):
        sim.advance(1000, store=True)
        samples.append((sim.time, sim.diagnostics()))
        if samples[-1][1]["kinetic_energy_J"] < settled:
            # settled also means static: the walls' net force balances the weight to half the
            # tested tolerance (a slow rocking mode can hold little kinetic energy but a net
            # force; on CUDA the float-atomic order settles the pile into another such mode)
            res = sim.wall_forces().sum(0) / weight
            res[-1] += 1.0
            if np.abs(res).max() <= 5e-4:
                break
    return sim, samples


@pytest.mark.parametrize("n", [2000, pytest.param(6000, marks=pytest.mark.validation)])
def test_static_packing_walls_carry_its_weight(device, n):
    sim, samples = settled_packing(device, 2, n)
    sc = sim.scene
    weight = float(sc.mass.sum()) * G
    d = samples[-1][1]
    assert d["kinetic_energy_J"] < 1e-7 * weight * (RMIN + RMAX), "packing did not settle"
    assert sim.removed_count == 0 and sim.n == sc.count
    f = sim.wall_forces()  # force BY the particles ON each wall [N]
    assert f.shape == (4, 2)
    # static equilibrium: sum of wall forces = total weight m g (downwards), so the floor and the
    # side walls' friction carry it: target 1e-3 (residual = sum m a of the remaining vibration;
    # measured (cpu) at 0.9 of the packed limit: 4.8e-5 vertical, 1.9e-4 horizontal)
    assert abs(f[:, 1].sum() / (-weight) - 1.0) <= 1e-3, f"vertical: {f[:, 1].sum() / -weight - 1:.3g}"
    assert abs(f[:, 0].sum()) <= 1e-3 * weight, f"horizontal: {f[:, 0].sum() / weight:.3g}"
    # the load path is the expected one: floor carries most, side walls push outwards, lid is free
    floor, right, top, left = f
    assert floor[1] < -0.5 * weight
    assert right[0] > 0 and left[0] < 0
    assert np.all(top == 0.0)
    # cross-check with the contact list: the wall contacts' forces sum to the same reactions
    # (same float64 numbers summed in another order: rounding ~1e-16 x the number of contacts)
    c = sim.contacts()
    wall = c["j"] < 0
    f_on_particles = c["fn"][wall, None] * c["normal"][wall] + c["ft"][wall]
    assert np.allclose(-f_on_particles.sum(0), f.sum(0), rtol=1e-9, atol=1e-12 * weight)


@pytest.mark.parametrize("dim", [2, 3])
def test_energy_balance_closes_over_damped_settling(device, dim):
    sim, samples = settled_packing(device, dim, 2000)
    e0 = samples[0][1]["energy_total_J"]
    last = samples[-1][1]
    dissipated = last["damping_dissipated_J"] + last["friction_dissipated_J"]
    # the run dissipated most of the potential energy released (it settled), through both books
    released = samples[0][1]["gravity_energy_J"] - last["gravity_energy_J"]
    assert dissipated > 0.9 * released > 0
    assert last["friction_dissipated_J"] > 0.01 * dissipated and last["damping_dissipated_J"] > 0.01 * dissipated
    # issue target: the balance closes within 1 %, measured relative to the energy dissipated by the end
    # of the run, at every sample. The books are step-centred (second order in dt): measured
    # 2e-3 at dt = 0.2 dt_crit (2D); it was 2e-2 at the default 0.05 dt_crit with first-order books
    worst = max(abs(d["energy_total_J"] - e0) for _, d in samples)
    assert worst <= 0.01 * dissipated, f"energy balance error {worst / dissipated:.3g} of the dissipated energy"
