"""Issue 7, item 3: Cundall's local (non-viscous) damping.

Closed form. A particle of mass m on a linear spring floor (wall contact stiffness k, no dashpot,
no friction) under gravity oscillates about the equilibrium overlap m g / k; with u the
displacement from it the unbalanced force is F = -k u (contact + gravity) as long as the contact
holds (|u| < m g / k). Local damping adds F_d = -alpha |F| sign(v): while the particle moves
towards equilibrium F and v have the same sign and the net force is (1 - alpha) F; past it they
are opposite and the net force is (1 + alpha) F. Energy from a turning point u = A to the next,
u = -B: (1 - alpha) k A^2 / 2 = (1 + alpha) k B^2 / 2, so every half cycle multiplies the amplitude
by r = sqrt((1 - alpha)/(1 + alpha)) and a full cycle by (1 - alpha)/(1 + alpha) (the per-cycle
amplitude ratio of PFC's local damping), independent of the amplitude: the decay is geometric,
not exponential in time at a fixed rate like a dashpot's; each quarter cycle is a harmonic arc
of stiffness (1 -+ alpha) k, so a full cycle lasts pi sqrt(m/k) (1/sqrt(1 - alpha) + 1/sqrt(1 + alpha)).

Measurement: 2D disc on a Segment and 3D sphere on a Plane, float64, dt = 0.01 (2/omega) (314 steps
per period); turning points located by a parabola through the three samples around each extremum.
Tolerance 2e-3 on each half-cycle ratio: the force direction switches where v crosses zero,
inside a step, an O(omega dt) = 0.02 event error times alpha/2 per switch (measured 6.5e-6,
3.7e-5, 2.4e-4 at alpha = 0.05, 0.2, 0.5, CPU, 2D and 3D alike).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.energy_books import assert_balance_closes, books
from tests.verification.helpers import Scene, Simulation, box_3d_planes, domain, lattice_polydisperse, linear
from warpdem.walls import Plane, Segment

R, RHO, KN, G = 0.01, 1000.0, 1e5, 9.81


def _oscillate(device, dim: int, alpha: float, half_cycles: int = 8):
    walls = (Segment((-1.0, 0.0), (1.0, 0.0)),) if dim == 2 else (Plane((0, 0, 0), (0, 0, 1)),)
    grav = np.zeros(dim)
    grav[-1] = -G
    sc = Scene(dim=dim, radius=np.array([R]), density=RHO, contact=linear(KN), walls=walls,
               domain=domain((-1.0,) * dim, (1.0,) * dim), gravity=grav, local_damping=alpha)
    m = float(sc.mass[0])
    d_eq = m * G / KN
    amp = 0.6 * d_eq  # stays in contact: |u| < m g / k
    x = np.zeros((1, dim))
    x[0, -1] = R - d_eq - amp  # compressed by amp beyond equilibrium, at rest
    sim = Simulation(sc, x, device=device, precision="float64", dt_fraction=0.01)
    omega = math.sqrt(KN / m)
    steps = int(half_cycles * math.pi / omega / sim.dt * 1.3) + 10
    u = np.empty(steps)
    for k in range(steps):
        sim.advance(1)
        u[k] = (R - sim.positions()[0, -1]) - d_eq  # overlap minus equilibrium overlap
    return sim, amp, u


def _turning_points(u: np.ndarray) -> np.ndarray:
    """|u| at the local extrema, each refined by a parabola through its three samples."""
    out = []
    for k in range(1, len(u) - 1):
        if (u[k] - u[k - 1]) * (u[k + 1] - u[k]) < 0:
            a, b, c = u[k - 1], u[k], u[k + 1]
            den = a - 2 * b + c
            out.append(abs(b - 0.125 * (c - a) ** 2 / den if den != 0 else b))
    return np.array(out)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("alpha", [0.05, 0.2, 0.5])
def test_local_damping_amplitude_ratio_per_half_cycle(device, dim, alpha):
    _sim, amp, u = _oscillate(device, dim, alpha)
    peaks = _turning_points(u)
    r = math.sqrt((1 - alpha) / (1 + alpha))
    assert len(peaks) >= 6
    ratios = peaks[1:] / peaks[:-1]
    assert np.all(np.abs(ratios / r - 1.0) < 2e-3), f"half-cycle ratios {ratios} vs {r:.6f}"
    # first turning point after the release: amp r; after a full cycle amp (1 - alpha)/(1 + alpha)
    assert peaks[0] == pytest.approx(amp * r, rel=2e-3)
    assert peaks[1] == pytest.approx(amp * (1 - alpha) / (1 + alpha), rel=4e-3)


def test_no_local_damping_keeps_the_amplitude(device):
    """Control: alpha = 0 compiles the kernels without it and the amplitude stays (leapfrog: the
    turning points of an undamped oscillator are exact to O((omega dt)^2) = 1e-4)."""
    sim, amp, u = _oscillate(device, 2, 0.0)
    assert not sim.features.local_damping
    assert np.allclose(_turning_points(u), amp, rtol=2e-4)


@pytest.mark.parametrize("combined", [False, True])
def test_local_damping_books_close(device, combined):
    """A frictional pile of spheres with local damping alone or together with the viscous dashpot:
    the work of the local damping force and moment is in the damping book; the balance closes."""
    lo, hi = np.zeros(3), np.array([0.012, 0.012, 0.03])
    x, r = lattice_polydisperse(3, 40, lo, hi, 0.8e-3, 1.2e-3, seed=5)
    sc = Scene(dim=3, radius=r, density=2500.0, contact=linear(333.0, 0.3 if combined else 0.0, 0.5),
               walls=box_3d_planes(lo, hi), domain=domain(lo - 0.01, hi + 0.01), local_damping=0.3)
    v = np.random.default_rng(4).normal(size=x.shape) * 0.2
    sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2)
    assert sim.features.local_damping and sim.features.damping == combined
    samples = books(sim, 12, 500)
    assert_balance_closes(samples)


def test_local_damping_config_key():
    """contact.local_damping is Cundall's alpha (distinct from the viscous contact.damping_ratio):
    validated by name, wired to the scene, off (no kernel code) by default."""
    from warpdem.config import ConfigError, load_config
    from warpdem.run import build_simulation

    cfg = load_config("configs/hopper2d_ci.toml", overrides=["contact.local_damping=0.3"])
    assert cfg.contact.local_damping == 0.3
    sim, _ = build_simulation(cfg, device="cpu")
    assert sim.scene.local_damping == 0.3 and sim.features.local_damping
    base = load_config("configs/hopper2d_ci.toml")
    assert base.contact.local_damping == 0.0
    assert not build_simulation(base, device="cpu")[0].features.local_damping
    with pytest.raises(ConfigError, match=r"contact\.local_damping = 1\.0: out of range"):
        load_config("configs/hopper2d_ci.toml", overrides=["contact.local_damping=1.0"])


def test_local_damping_acts_in_free_flight(device):
    """The unbalanced force of a grain in free flight is its weight, so local damping slows its fall:
    falling it accelerates at (1 - alpha) g, rising it decelerates at (1 + alpha) g (exact for the
    leapfrog: constant forces; tolerance 1e-9). The reason not to use it for discharge flows
    (docs/contact-models.md)."""
    alpha = 0.1
    sc = Scene(dim=2, radius=np.array([R, R]), density=RHO, contact=linear(KN),
               domain=domain((-10.0, -10.0), (10.0, 10.0)), local_damping=alpha)
    x = np.array([[-1.0, 0.0], [1.0, 0.0]])
    v = np.array([[0.0, -0.5], [0.0, 5.0]])  # falling; rising (stays rising for the 0.2 s)
    sim = Simulation(sc, x, v, device=device, precision="float64", dt=1e-4)
    sim.run_until(0.2)
    (vel,) = (sim.velocities()[np.argsort(sim.ids())],)
    t = sim.time
    # the first step sees sign(v_{-1/2}), the same sign here: the laws hold from t = 0
    assert vel[0, 1] == pytest.approx(-0.5 - (1 - alpha) * G * t, rel=1e-9)
    assert vel[1, 1] == pytest.approx(5.0 - (1 + alpha) * G * t, rel=1e-9)
