"""Issue 6: chatter of a settled, strongly damped crystal above the packed-region step limit.

The dashpots see the explicit estimate v~_{n+1} = v_{n+1/2} + dt/2 a_n (warpdem.engine.laws).
One pair at zeta = 0.9 is stable to omega0 dt = 0.518, but the collective normal modes of a
triangular crystal are 3x stiffer (omega^2) and sqrt(3)x more damped (zeta 1.56: stable to
0.313 / sqrt(3) of the pair omega0 dt), :meth:`Scene.damped_time_step_limit` with ``packed``.
Above it a settled crystal holds a period-2 limit cycle (the clipped normal force bounds it):
contact and wall forces alternate step by step by a large fraction of the weight while the
synchronised velocities cancel the alternation, so the kinetic energy reads 1e-20 J. This is what
loaded the walls of tests/stability/test_stability_polydisperse.py with 0.9997-1.020 W at its
stored steps. The Simulation warns above the packed limit.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, box_2d, domain, linear

G = 9.81
R = 0.5e-3


def _stack(ncol: int = 10, nrow: int = 4) -> Scene:
    """ncol, ncol - 1, ... discs of radius R in a triangular stack on the floor of a box of
    width 2 R ncol (touching, no overlap), zeta 0.9, mu 0.5, kn = kt = 1e5 N/m."""
    pts = []
    for j in range(nrow):
        nc, off = (ncol, R) if j % 2 == 0 else (ncol - 1, 2 * R)
        pts += [(off + 2 * R * i, R + j * np.sqrt(3.0) * R) for i in range(nc)]
    x = np.array(pts)
    lo, hi = np.zeros(2), np.array([2 * R * ncol, x[:, 1].max() + 4 * R])
    sc = Scene(
        dim=2,
        radius=np.full(len(x), R),
        density=2500.0,
        contact=linear(1e5, 0.9, 0.5),
        domain=domain(lo - 0.01, hi + 0.01),
        walls=box_2d(lo, hi),
        gravity=np.array([0.0, -G]),
    )
    return sc, x


def _loads(sim, steps: int) -> np.ndarray:
    """Vertical wall load [N] (sum over walls) of each of the next ``steps`` steps."""
    out = []
    for _ in range(steps):
        sim.advance(1, store=True)
        out.append(float(sim.wall_forces()[:, 1].sum()))
    return np.array(out)


def test_packed_limit_value():
    """The packed limit at zeta 0.9 in 2D with friction (kt = kn): the pair mode omega0 dt =
    2 dt_fraction sqrt(2 / 6) (the tangential mode sets the critical step) must stay below
    stable_omega_dt(0.9 sqrt 3) / sqrt 3: dt_fraction 0.1565."""
    from warpdem.engine.laws import stable_omega_dt

    sc, _ = _stack()
    frac = sc.damped_time_step_limit(packed=True) / sc.critical_time_step()
    expect = stable_omega_dt(0.9 * np.sqrt(3.0)) / np.sqrt(3.0) / (2.0 * np.sqrt(2.0 / 6.0))
    assert frac == pytest.approx(expect, rel=1e-12)
    assert 0.155 < frac < 0.158
    assert sc.damped_time_step_limit(packed=True) < sc.damped_time_step_limit()


def test_crystal_chatters_above_the_packed_limit_and_not_below(device):
    sc, x = _stack()
    weight = float(sc.mass.sum()) * G
    # dt_fraction 0.2 (accepted: below the single-pair limit) is above the packed limit: warned
    with pytest.warns(RuntimeWarning, match="may chatter"):
        sim = Simulation(sc, x, device=device, precision="float64", dt_fraction=0.2)
    sim.advance(5000, store=True)
    ke = sim.diagnostics()["kinetic_energy_J"]
    loads = _loads(sim, 4)
    # settled by its kinetic energy (measured 4e-20 J), yet the one-step load alternates by
    # ~0.58 W (measured, cpu): contact forces switching on and off every other step
    assert ke < 1e-15
    assert np.abs(np.diff(loads)).min() > 0.05 * weight
    # the average of two consecutive steps is W (the limit cycle carries no net momentum)
    assert abs(0.5 * (loads[-1] + loads[-2]) / -weight - 1.0) < 1e-6

    # at 0.9 of the packed limit: no warning, and the settled crystal loads its walls with W
    # at every step (measured 1.5e-9 W after 5000 steps, the settling tail)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        sim = Simulation(sc, x, device=device, precision="float64", dt=0.9 * sc.damped_time_step_limit(packed=True))
    sim.advance(5000, store=True)
    loads = _loads(sim, 4)
    assert np.all(np.abs(loads / -weight - 1.0) < 1e-7), loads / -weight - 1.0
