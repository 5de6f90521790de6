"""Issue 3, item 9: CPU determinism (bit-identical reruns) and float32 vs float64 agreement on a
short dense run.

Dense run: 400 discs (r = 1 mm +- 1 %) on a hexagonal lattice 0.5 % tighter than touching, in a
box of Segments under gravity, mu = 0.5, zeta = 0.3: ~1000 contacts from the first step, the
lattice springs apart and settles; default dt (0.05 dt_crit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.helpers import EPS32, Scene, Simulation, box_2d, domain, linear, state

A = 2e-3 * 0.995  # lattice pitch [m]
NX = NY = 20


def _dense_scene() -> tuple[Scene, np.ndarray]:
    rng = np.random.default_rng(4)
    pts = [
        (1.2e-3 + i * A + (0.5 * A if j % 2 else 0.0), 1.2e-3 + j * A * math.sqrt(3) / 2)
        for j in range(NY)
        for i in range(NX)
    ]
    x = np.array(pts)
    r = 1e-3 * (1 + rng.uniform(-0.01, 0.01, len(x)))
    w, h = NX * A + 2e-3, NY * A + 5e-3
    sc = Scene(
        dim=2, radius=r, density=2500.0, contact=linear(2.5e5, 0.3, 0.5),
        domain=domain((-0.01, -0.01), (w + 0.01, h + 0.01)), walls=box_2d((0.0, 0.0), (w, h)),
    )
    return sc, x


def _run(device: str, precision: str, steps: int) -> Simulation:
    sc, x = _dense_scene()
    sim = Simulation(sc, x, device=device, precision=precision)
    sim.advance(steps, store=True)
    return sim


def test_cpu_runs_are_bit_identical(device):
    if device != "cpu":
        pytest.skip("bit-identical reruns are a CPU guarantee (CUDA float atomics sum in any order)")
    a, b = _run(device, "float32", 600), _run(device, "float32", 600)
    assert a.rebuild_count >= 3, "the run must reorder particles (neighbour rebuilds)"
    assert not np.array_equal(a.ids(), np.sort(a.ids())), "particles were reordered by cell"
    for get in (Simulation.ids, Simulation.positions, Simulation.velocities, Simulation.spins):
        assert np.array_equal(get(a), get(b)), get.__name__
    ca, cb = a.contacts(), b.contacts()
    assert ca["fn"].size > 200
    for key in ca:
        assert np.array_equal(ca[key], cb[key]), key
    assert a.diagnostics() == b.diagnostics()


def test_float32_agrees_with_float64_on_dense_run(device):
    steps = 100
    s32, s64 = _run(device, "float32", steps), _run(device, "float64", steps)
    x32, _, _ = state(s32)
    x64, _, _ = state(s64)
    sc, x0 = _dense_scene()
    assert s64.diagnostics()["contacts"] > 500, "dense: the contact network is loaded"
    # float32 error model: u = eps32/2 rounding of positions of magnitude L each step (random walk
    # sqrt(S) u L), and the same u L error in every overlap, a force noise kn u L per contact that
    # moves a particle by (omega dt)^2 S^(3/2) sqrt(z) u L over S steps (z ~ 6 contacts,
    # omega = sqrt(kn/m)); tolerance 4x this estimate (3.5e-8 m here; measured 3.2e-8 m on CPU)
    u, size = 0.5 * EPS32, float(np.max(np.abs(x0)))
    m = float(sc.mass.min())
    wdt = math.sqrt(sc.contact.kn / m) * s64.dt
    est = (math.sqrt(steps) + wdt**2 * steps**1.5 * math.sqrt(6.0)) * u * size
    dx = float(np.max(np.abs(x32 - x64)))
    assert dx <= 4.0 * est, f"float32 - float64: {dx:.3g} m > {4 * est:.3g} m"
    # meaningful: the run moved particles by >> the tolerance, and float32 did round
    moved = float(np.max(np.abs(x64 - x0)))
    assert moved > 100 * 4.0 * est and dx > 0.0
