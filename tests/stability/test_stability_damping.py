"""Issue 6, heavy stability cases: the damping-ratio limits.

* zeta = 0 over a long run: nothing is dissipated by dashpots, so the energy books (kinetic +
  rotational + gravitational + elastic + dissipated by friction) must stay constant up to the
  leapfrog's O(dt^2) error: a frictionless and a frictional bed under gravity, each at dt and
  dt/2.
* zeta near 1: a disc settling on a floor never rises above its final rest height (no
  overshoot) beyond a tolerance tied to the integrator; dropped from a height it does not
  bounce with the tensile (unclipped) law, and with the clipped law it bounces no higher than
  the closed-form restitution of the clipped dashpot allows.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, box_2d, clipped_impact, domain, lattice_polydisperse, linear
from warpdem.walls import Segment

G = 9.81
KN = 1e5  # [N/m]
R = 2e-3  # [m]


@functools.cache
def _undamped_bed(device: str, mu: float, refine: int, coarse_steps: int) -> tuple[np.ndarray, float, float]:
    """60 discs (r 1.6-2.4 mm) dropped from a loose lattice into a 3 x 6 cm box, zeta = 0,
    dt = 0.05 dt_crit / refine, for ``coarse_steps`` x dt_crit/20 of sim time. Returns the
    energy-book error E(t) - E(0) [J] every 100 coarse steps, omega_max dt, and the largest
    'active' energy (kinetic + rotational + elastic) [J] seen."""
    lo, hi = np.zeros(2), np.array([0.03, 0.06])
    x, r = lattice_polydisperse(2, 60, lo, hi, 1.6e-3, 2.4e-3, 3)
    sc = Scene(
        dim=2,
        radius=r,
        density=2500.0,
        contact=linear(KN, 0.0, mu),
        domain=domain(lo - 0.01, hi + 0.01),
        walls=box_2d(lo, hi),
        gravity=np.array([0.0, -G]),
    )
    dt = 0.05 * sc.critical_time_step() / refine
    sim = Simulation(sc, x, device=device, precision="float64", dt=dt)
    e0 = sim.diagnostics()["energy_total_J"]
    errs, active = [], 0.0
    with pytest.warns(RuntimeWarning, match="max overlap"):  # the drop's impacts reach ~6 % d
        for _ in range(coarse_steps // 100):
            sim.advance(100 * refine, store=True)
            d = sim.diagnostics()
            errs.append(d["energy_total_J"] - e0)
            active = max(active, d["kinetic_energy_J"] + d["rotational_energy_J"] + d["elastic_energy_J"])
    assert sim.removed_count == 0
    omega = math.sqrt(2.0 * KN / float(sc.mass.min()))  # stiffest mode: pair of the lightest discs
    return np.array(errs), omega * dt, active


def _check_second_order(device: str, mu: float, steps: int) -> None:
    coarse, w1, a1 = _undamped_bed(device, mu, 1, steps)
    fine, w2, a2 = _undamped_bed(device, mu, 2, steps)
    for errs, w, act in ((coarse, w1, a1), (fine, w2, a2)):
        assert np.all(np.isfinite(errs))
        # leapfrog conserves a shadow energy within (omega dt)^2 / 4 of the active energy (harmonic
        # contacts); the kinks at contact onset add a random walk of O(dt^2) steps that grows as the
        # square root of the run length: bound = the shadow band x max(1, sqrt(steps / 20,000)).
        # Measured over 6,000 steps: 0.16 (dt) and 0.36 (dt/2) of the band for mu = 0, 0.28 and 0.19
        # for mu = 0.5; over 20,000 steps 0.40 and 0.64 for mu = 0; over 100,000 steps 1.3 x the band
        # at dt/2 for mu = 0 (0.59 of this bound)
        bound = 0.25 * w * w * act * max(1.0, math.sqrt(steps / 20_000))
        assert np.max(np.abs(errs)) <= bound, f"max |dE| {np.max(np.abs(errs)):.3g} J > {bound:.3g} J"
    # order: halving dt divides the sample-to-sample increments' RMS by ~4 (p in [1.5, 2.5];
    # measured over 6,000 steps 3.9 for mu = 0 and 3.3 for mu = 0.5; over 20,000 steps 3.8 and 5.3)
    ratio = math.sqrt(np.mean(np.diff(coarse) ** 2) / np.mean(np.diff(fine) ** 2))
    assert 2**1.5 <= ratio <= 2**2.5, f"increment RMS ratio {ratio:.3g} (order {math.log2(ratio):.2f})"


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_zero_damping_conserves_energy_to_second_order(device, mu):
    _check_second_order(device, mu, 6000)


@pytest.mark.validation
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_zero_damping_conserves_energy_over_a_long_run(device, mu):
    """The same over 100,000 steps (~3 s of bouncing: the frictionless bed never comes to rest)."""
    _check_second_order(device, mu, 100_000)


def _disc_on_floor(device: str, zeta: float, clip: bool, drop: float, steps: int = 8000):
    """One disc (r = 2 mm) released at rest ``drop`` [m] above a floor, heights every 4 steps."""
    sc = Scene(
        dim=2,
        radius=np.array([R]),
        density=2500.0,
        contact=linear(KN, zeta, 0.5),
        domain=domain((-0.05, -0.05), (0.05, 0.2)),
        walls=(Segment((-0.05, 0.0), (0.05, 0.0)),),
        gravity=np.array([0.0, -G]),
        clip_normal=clip,
    )
    sim = Simulation(sc, [[0.0, R + drop]], device=device, precision="float64")
    ys = []
    for _ in range(steps // 4):
        sim.advance(4)
        ys.append(sim.positions()[0, 1])
    omega0 = math.sqrt(KN / float(sc.mass[0]))
    static = float(sc.mass[0]) * G / KN  # static overlap m g / kn [m]
    return np.array(ys), omega0, static, sim


def _overshoot(ys: np.ndarray, rest: float) -> float:
    """Largest height above ``rest`` after the disc first reaches it [m]."""
    i = int(np.argmax(ys <= rest))
    return float(ys[i:].max() - rest)


@pytest.mark.parametrize("clip", [True, False])
@pytest.mark.parametrize("zeta", [0.99, 0.999])
def test_near_critical_damping_settles_without_overshoot(device, zeta, clip):
    """Released touching the floor: a step load on a (near-)critically damped oscillator, whose
    exact response creeps to the static overlap without overshoot. Tolerance 1e-3 of the static
    overlap (the integrator's O((omega dt)^2) = 1.7e-3 relative error of the response, omega dt =
    0.041 here, is far smaller in the creeping tail)."""
    ys, _, static, sim = _disc_on_floor(device, zeta, clip, 0.0)
    rest = ys[-1]
    assert rest == pytest.approx(R - static, rel=0, abs=1e-6 * static), "did not settle to the static overlap"
    assert _overshoot(ys, rest) <= 1e-3 * static


@pytest.mark.parametrize("zeta", [0.99, 0.999])
def test_near_critical_damping_dropped_disc_does_not_bounce_above_the_closed_form(device, zeta):
    h = 5 * R
    # tensile (unclipped) law: the overdamped-ish contact swallows the impact; rebound below
    # 1e-6 of the drop height (measured 5e-14 m for zeta = 0.99)
    ys, _, static, _ = _disc_on_floor(device, zeta, False, h)
    assert _overshoot(ys, ys[-1]) <= 1e-6 * h
    # clipped law: the force is cut at zero while the dashpot still pulls, so the disc leaves
    # with e = 0.136-0.137 (closed form, independent of the speed); the apex is at most e^2 h
    # above the rest height (gravity during the contact only lowers it: measured 0.60 e^2 h)
    ys, omega0, static, _ = _disc_on_floor(device, zeta, True, h)
    e = clipped_impact(zeta, omega0)[0]
    over = _overshoot(ys, ys[-1])
    assert 0.3 * e * e * h <= over <= e * e * h + static, f"rebound {over:.3g} m vs e^2 h = {e * e * h:.3g} m"
