"""Issue 3, item 1: normal impact with the linear spring-dashpot, particle-particle and
particle-wall (2D disc on a Segment, 3D sphere on a Plane), gravity off, both normal-force
conventions (unclipped: tensile dashpot allowed; clipped: F_n >= 0, the default).

Measurement. Each simulation holds K pairs (equal discs/spheres, m_eff = m/2) and K particles
hitting the wall (m_eff = m). The K initial gaps are chosen so that the contacts begin at the
phases (k + 1/2)/K of a time step. Before and after contact a particle flies force-free, and
the leapfrog reproduces a force-free line exactly (to rounding), so:
  t_start = gap_0 / v_0 (exact), e = separation speed / v_0 from two post-contact steps, and
  t_end = the zero of the post-contact overlap line (sub-step resolution, unlike counting steps,
  whose +-dt quantisation is 2 % at dt = t_c/50).
The measured duration t_end - t_start is the overlap duration: t_c for the unclipped law, and
t_o = t_e + delta(t_e)/(e v_0) for the clipped law (closed forms in helpers.py). The time step
resolves the force-carrying time of the pair: dt = t_c/N unclipped, t_e/N clipped (t_e < t_o);
the wall impacts (m_eff = m) last sqrt 2 longer.

Method. Leapfrog is second order for the spring. A naive dashpot adds two first-order errors,
O(zeta omega0 dt): it sees v_{n+1/2} at x_{n+1} (half a step old), and its force jumps from 0 to
c v_0 when the contact starts between two steps (and off when an unclipped contact ends). The
engine removes both (warpdem.engine.laws: the estimate v_{n+1/2} + dt/2 a_n of v_{n+1} for the
dashpot, and the dashpot scaled by the fraction of the kick window during which the overlap
exists), so every impact's error converges at second order (halving dt divides it by ~4), and
the issue's target, every single impact within 0.5 % at dt = t_c/50, holds for every case
(unclipped contacts use a third-order velocity estimate, see laws). Measured worst at t_c/50
(CPU float64, 2D), naive -> now: unclipped e 9.9e-3 -> 2.3e-4 (zeta 0.1), 8.9e-2 -> 2.8e-4
(0.5), 0.19 -> 1.3e-3 (0.7), t_c <= 1.3e-2 -> 2.1e-4; clipped e 5.3e-2 -> 1.9e-3, t_o
1.3e-2 -> 1.0e-3 (zeta <= 0.8).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from tests.verification.helpers import (
    Scene,
    Simulation,
    by_id,
    clipped_impact,
    domain,
    linear,
    unclipped_impact,
)
from warpdem.walls import Plane, Segment

R = 0.01  # radius [m]
RHO = 1000.0  # density [kg/m^3]
KN = 1e5  # normal stiffness [N/m]
V0 = 0.5  # approach speed [m/s]
K = 16  # onset phases per simulation
FLOOR = -0.5  # wall position along the vertical axis [m]

ZETAS_UNCLIPPED = (0.0, 0.1, 0.3, 0.5, 0.7)
ZETAS_CLIPPED = (0.0, 0.1, 0.3, 0.5, 0.7, 0.8)  # 0.8 > 1/sqrt 2: the atan2 branch of t_e


def _scene(dim: int, clip: bool, zeta: float) -> Scene:
    if dim == 2:
        walls, lo, hi = (Segment((-0.95, FLOOR), (0.95, FLOOR)),), (-1.0, -1.0), (1.0, 1.0)
    else:
        walls, lo, hi = (Plane((0.0, 0.0, FLOOR), (0.0, 0.0, 1.0)),), (-1.0,) * 3, (1.0,) * 3
    return Scene(
        dim=dim, radius=np.full(3 * K, R), density=RHO, contact=linear(KN, zeta),
        domain=domain(lo, hi), walls=walls, gravity=np.zeros(dim), clip_normal=clip,
    )


def _closed_form(clip: bool, zeta: float, omega0: float) -> tuple[float, float]:
    """(e, overlap duration) of the convention."""
    if clip:
        e, _t_e, t_o = clipped_impact(zeta, omega0)
        return e, t_o
    return unclipped_impact(zeta, omega0)


def _initial(dim: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows 2k, 2k+1: pair k approaching along x at +-V0/2; row 2K+k: particle k falling on the wall."""
    n, up = 3 * K, dim - 1
    x, v = np.zeros((n, dim)), np.zeros((n, dim))
    gaps = V0 * dt * (3.0 + (np.arange(K) + 0.5) / K)  # contact starts between steps 3 and 4
    for k in range(K):
        a, b, c = 2 * k, 2 * k + 1, 2 * K + k
        x[a, 0] = -0.8 + 0.1 * k
        x[a, up] = 0.2
        x[b] = x[a]
        x[b, 0] += 2 * R + gaps[k]
        v[a, 0], v[b, 0] = V0 / 2, -V0 / 2
        x[c, 0] = -0.8 + 0.1 * k
        x[c, up] = FLOOR + R + gaps[k]
        v[c, up] = -V0
    return x, v, gaps


@functools.cache
def impact_errors(device: str, dim: int, clip: bool, zeta: float, per_tc: int) -> dict[str, np.ndarray]:
    """Relative errors (measured/closed form - 1) of e and of the overlap duration, per impact,
    for pairs and wall impacts, at dt = (pair force duration: t_c or t_e)/per_tc."""
    sc = _scene(dim, clip, zeta)
    m = float(sc.mass[0])
    w_pair, w_wall = math.sqrt(KN / (m / 2)), math.sqrt(KN / m)
    cf_pair, cf_wall = _closed_form(clip, zeta, w_pair), _closed_form(clip, zeta, w_wall)
    # resolve the force-carrying time: t_c unclipped, t_e (< t_o) clipped; the wall's is sqrt 2 longer
    t_force = clipped_impact(zeta, w_pair)[1] if clip else cf_pair[1]
    dt = t_force / per_tc
    x0, v0, gaps = _initial(dim, dt)
    sim = Simulation(sc, x0, v0, device=device, precision="float64", dt=dt)
    t_after = gaps.max() / V0 + 1.2 * cf_wall[1] + 3 * dt
    sim.advance(int(math.ceil(t_after / dt)))
    t1 = sim.time
    (x1,) = by_id(sim, sim.positions())
    sim.advance(1)
    (x2,) = by_id(sim, sim.positions())
    up = dim - 1

    def gap_pair(x):
        return np.linalg.norm(x[1 : 2 * K : 2] - x[0 : 2 * K : 2], axis=1) - 2 * R

    def gap_wall(x):
        return x[2 * K :, up] - FLOOR - R

    out = {}
    for name, gap, cf in (("pair", gap_pair, cf_pair), ("wall", gap_wall, cf_wall)):
        g1, g2 = gap(x1), gap(x2)
        assert np.all(g1 > 0), f"{name}: contact not over at the measuring step"
        v_sep = (g2 - g1) / dt
        t_end = t1 - g1 / v_sep
        out[name + "_e"] = (v_sep / V0) / cf[0] - 1.0
        out[name + "_tc"] = (t_end - gaps / V0) / cf[1] - 1.0
    return out


def _cases():
    for dim in (2, 3):
        for clip, zetas in ((False, ZETAS_UNCLIPPED), (True, ZETAS_CLIPPED)):
            for z in zetas:
                yield dim, clip, z


_CASE_PARAMS = [pytest.param(*c, id=f"{c[0]}d-{'clip' if c[1] else 'noclip'}-z{c[2]}") for c in _cases()]


def _tc50_params():
    for dim, clip, z in _cases():
        yield pytest.param(dim, clip, z, id=f"{dim}d-{'clip' if clip else 'noclip'}-z{z}")


@pytest.mark.parametrize("dim,clip,zeta", list(_tc50_params()))
def test_normal_impact_within_half_percent_at_tc_over_50(device, dim, clip, zeta):
    err = impact_errors(device, dim, clip, zeta, 50)
    for key, rel in err.items():
        # issue target: every impact's e and contact duration within 0.5 % at dt = t_c/50
        # (measured worst, CPU float64, 2D: unclipped 1.3e-3 at zeta = 0.7; clipped 1.9e-3 at 0.8)
        assert np.max(np.abs(rel)) <= 5e-3, f"{key}: worst relative error {np.max(np.abs(rel)):.3g}"


@pytest.mark.parametrize("dim,clip,zeta", _CASE_PARAMS)
def test_normal_impact_converges_at_second_order(device, dim, clip, zeta):
    coarse = impact_errors(device, dim, clip, zeta, 50)
    fine = impact_errors(device, dim, clip, zeta, 100)
    for key in coarse:
        e1, e2 = float(np.max(np.abs(coarse[key]))), float(np.max(np.abs(fine[key])))
        # second order for every zeta (dashpot scheme of warpdem.engine.laws): halving dt divides the
        # worst error by ~4 (first order would be ~0.5) where the leading term dominates; below
        # ~1.5e-4 the O(dt^2) and O(dt^3) terms of either sign mix
        if e1 >= 1.5e-4:
            assert e2 <= 0.4 * e1, f"{key}: not second order: {e1:.3g} -> {e2:.3g}"
        assert e2 <= 2.5e-3, f"{key}: worst error {e2:.3g} at t_c/100"


@pytest.mark.parametrize("clip", [False, True], ids=["noclip", "clip"])
def test_normal_force_convention_from_contacts(device, clip):
    """Per-step contacts (sim.contacts()) of a zeta = 0.5 wall impact in 2D: clipped, the force
    stays >= 0 and stops t_o - t_e before the overlap ends; unclipped, the force goes tensile
    and lasts as long as the overlap."""
    zeta, per_tc = 0.5, 50
    sc = Scene(
        dim=2, radius=np.array([R]), density=RHO, contact=linear(KN, zeta),
        domain=domain((-1.0, -1.0), (1.0, 1.0)), walls=(Segment((-0.95, FLOOR), (0.95, FLOOR)),),
        gravity=np.zeros(2), clip_normal=clip,
    )
    omega0 = math.sqrt(KN / float(sc.mass[0]))
    if clip:
        e, t_force, t_overlap = clipped_impact(zeta, omega0)
    else:
        e, t_force = unclipped_impact(zeta, omega0)
        t_overlap = t_force
    dt = t_force / per_tc
    sim = Simulation(sc, [[0.0, FLOOR + R + 0.5 * V0 * dt]], [[0.0, -V0]], device=device, precision="float64", dt=dt)
    n_force = n_overlap = 0
    fn_min = math.inf
    for _ in range(int(1.5 * t_overlap / dt) + 4):
        sim.advance(1, store=True)
        c = sim.contacts()
        if c["fn"].size:
            assert c["j"][0] == -1  # wall code 0
            n_overlap += 1
            n_force += int(c["fn"][0] > 0)
            fn_min = min(fn_min, float(c["fn"][0]))
    # step counts resolve durations to +-1 step (the integration error is < 0.1 % = 0.05 step)
    assert abs(n_overlap - t_overlap / dt) <= 2, (n_overlap, t_overlap / dt)
    if clip:
        assert fn_min >= 0.0
        assert abs(n_force - t_force / dt) <= 2, (n_force, t_force / dt)
        assert t_overlap / dt - n_force >= 0.1 * per_tc  # force-free tail of the overlap: 0.41 t_e here
    else:
        # the tensile dashpot at the end of contact: F_n = -c v at zero overlap, c v = 2 zeta omega0 m e v0
        assert fn_min < -0.5 * 2 * zeta * omega0 * float(sc.mass[0]) * e * V0
        assert n_force < n_overlap


@pytest.mark.validation
@pytest.mark.parametrize(
    "dim,clip,zeta",
    [pytest.param(*c, id=f"{c[0]}d-{'clip' if c[1] else 'noclip'}-z{c[2]}") for c in _cases()],
)
def test_normal_impact_within_half_percent_at_fine_dt(device, dim, clip, zeta):
    """Converged: at dt = t_c/3200 the second-order error is ~1e-6, far under the 0.5 % target."""
    err = impact_errors(device, dim, clip, zeta, 3200)
    for key, rel in err.items():
        assert np.max(np.abs(rel)) <= 5e-3, f"{key}: worst relative error {np.max(np.abs(rel)):.3g}"
