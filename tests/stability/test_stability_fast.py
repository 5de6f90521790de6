"""Issue 6, the fast part: stiff and extreme cases that must run accurately or be refused,
never end in silent NaN. (The heavy cases of issue 6 are not here yet.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.helpers import clipped_impact
from warpdem.engine import LinearContact, Scene, SceneError, Simulation, SimulationError
from warpdem.walls import Domain, Segment

R, RHO = 0.001, 2500.0


def _speed(kn: float) -> float:
    """Impact speed giving a peak overlap of 1 % of R (v0 / omega0 = 0.01 R): a soft contact hit
    much faster would push the disc through the two-sided segment (tunnelling by softness)."""
    m = RHO * math.pi * R * R
    return 0.01 * R * math.sqrt(kn / m)


def _wall_drop(kn: float, zeta: float, *, device: str, dt=None, dt_fraction=0.05, allow=False, x0=0.0):
    """One disc flying onto a floor segment at y = 0, gravity off; x0 shifts the scene."""
    scene = Scene(
        dim=2, radius=np.array([R]), density=RHO, contact=LinearContact(kn=kn, damping_ratio=zeta),
        domain=Domain([x0 - 0.05, -0.05], [x0 + 0.05, 0.05]), walls=(Segment([x0 - 0.05, 0.0], [x0 + 0.05, 0.0]),),
        gravity=np.zeros(2),
    )
    return Simulation(scene, [[x0, 1.0001 * R]], [[0.0, -_speed(kn)]], device=device, precision="float64", dt=dt,
                      dt_fraction=dt_fraction, allow_unstable_dt=allow)


def _restitution(sim: Simulation) -> float:
    m = sim.scene.mass[0]
    kn = sim.scene.contact.kn
    t_c = math.pi / math.sqrt(kn / m)
    v0 = _speed(kn)
    sim.run_until(1e-4 * R / v0 + 3 * t_c)
    v = sim.velocities()[0, 1]
    assert v > 0, "the disc did not bounce"
    return v / v0


@pytest.mark.parametrize("kn", [1e3, 1e5, 1e7, 1e9])
def test_stiffness_range_with_automatic_dt(device, kn):
    """kn from 1e3 to 1e9 N/m with the automatic step: finite, and e matches the clipped closed
    form. The default dt is 0.05 of 2/omega0, i.e. t_c/31 for this wall mode: the scheme's
    second-order error there is ~ (50/31)^2 x 5e-4 (measured at t_c/50 for zeta = 0.1), so 0.5 %
    holds."""
    zeta = 0.1
    sim = _wall_drop(kn, zeta, device=device)
    e = _restitution(sim)
    e_ref = clipped_impact(zeta, 1.0)[0]
    assert abs(e - e_ref) / e_ref < 5e-3


@pytest.mark.parametrize(("factor", "tol"), [(0.5, 0.09), (0.9, 0.35)])
def test_user_dt_below_the_limit_runs(device, factor, tol):
    """Below the stable limit the run is finite and bounded (zeta = 0, e = 1), but NOT accurate
    near the limit: a contact lasts pi/(omega dt) = 3.1 steps at 0.5x and 1.7 steps at 0.9x, so
    the exit speed depends on the onset phase. Measured single-impact errors 6.0e-2 (0.5x) and
    0.23 (0.9x); bounds = 1.5x those, recorded to catch regressions. Accuracy needs the default
    dt (0.05x: e within 5e-3, test above)."""
    probe = _wall_drop(1e5, 0.0, device=device)
    sim = _wall_drop(1e5, 0.0, device=device, dt=factor * probe.dt_critical)
    e = _restitution(sim)
    assert math.isfinite(e) and abs(e - 1.0) < tol


@pytest.mark.parametrize("factor", [1.1, 2.0])
def test_user_dt_above_the_limit_is_refused_naming_it(device, factor):
    probe = _wall_drop(1e5, 0.0, device=device)
    limit = probe.dt_critical
    with pytest.raises(SceneError, match=r"exceeds the stability limit") as err:
        _wall_drop(1e5, 0.0, device=device, dt=factor * limit)
    assert f"{limit:.4g}" in str(err.value)


def test_forced_unstable_dt_stops_with_a_named_error(device, tmp_path):
    """Forced past the limit (allow_unstable_dt), a resting packing blows up; the guard stops it
    at the first non-finite state naming the step and the particle, never silently."""
    n = 20
    x = np.stack([np.arange(n) * 2 * R * 0.999, np.full(n, R * 0.999)], 1)
    scene = Scene(
        dim=2, radius=np.full(n, R), density=RHO, contact=LinearContact(kn=1e5),
        domain=Domain([-0.01, -0.01], [0.05, 0.05], periodic=(False, False)),
        walls=(Segment([-0.01, 0.0], [0.05, 0.0]),),
    )
    probe = Simulation(scene, x, device=device)
    sim = Simulation(scene, x, device=device, dt=4.0 * probe.dt_critical, allow_unstable_dt=True, state_dir=tmp_path)
    with pytest.raises(SimulationError, match=r"particle id \d+ .* at step \d+") as err:
        for _ in range(200):
            sim.advance(50, store=True)
    assert "last good state written to" in str(err.value)


def test_rebuild_guard_names_the_particle_not_its_row(device, tmp_path):
    """The neighbour rebuild checks positions and speeds in the same device pass as its sort (one
    host read-back per rebuild): a disc made too fast between rebuilds is named by its id, which
    differs from its row once the rows are in cell order; a NaN position is named the same way."""
    n = 12
    rng = np.random.default_rng(3)
    x = np.stack([rng.permutation(n) * 2.5 * R, np.full(n, 3 * R)], 1)  # ids not in cell order
    scene = Scene(
        dim=2, radius=np.full(n, R), density=RHO, contact=LinearContact(kn=1e5),
        domain=Domain([-0.01, -0.01], [0.05, 0.05]), walls=(Segment([-0.01, 0.0], [0.05, 0.0]),),
        gravity=np.zeros(2),
    )
    nonfinite = r"non-finite position or velocity of particle id 7"
    for what, value, pattern in (("v", 1e3, r"particle id 7 moves .* more than half"), ("x", np.nan, nonfinite),
                                 ("x", -np.inf, nonfinite), ("v", np.inf, nonfinite)):
        sim = Simulation(scene, x, device=device, state_dir=tmp_path)
        sim.advance(3)
        row = int(np.flatnonzero(sim.pid.numpy()[: sim.n] == 7)[0])
        assert row != 7, "the test needs the id and the row to differ"
        a = getattr(sim, what).numpy()
        a[row, 0] = value
        getattr(sim, what).assign(a)
        sim._flags.fill_(1)  # a rebuild at the next step
        with pytest.raises(SimulationError, match=pattern + r".* at step 4 .*neighbour rebuild"):
            sim.advance(1)


def test_large_coordinates_float32_loses_float64_keeps(device):
    """A scene 1 km from the origin: float32 positions there resolve 1000 m * 2^-24 = 6e-5 m
    (6 % of the radius), so the bounce differs from the same scene at the origin; float64
    resolves 1e-13 m and agrees with it to the integrator's rounding."""
    ref = _restitution(_wall_drop(1e5, 0.1, device=device))
    far64 = _restitution(_wall_drop(1e5, 0.1, device=device, x0=1000.0))
    assert abs(far64 - ref) < 1e-9
    scene = Scene(
        dim=2, radius=np.array([R]), density=RHO, contact=LinearContact(kn=1e5, damping_ratio=0.1),
        domain=Domain([999.95, -0.05], [1000.05, 0.05]), walls=(Segment([999.95, 0.0], [1000.05, 0.0]),),
        gravity=np.zeros(2),
    )
    far32 = Simulation(scene, [[1000.0, 1.0001 * R]], [[0.0, -_speed(1e5)]], device=device, precision="float32")
    # the vertical axis is near 0 here, so the precision loss is in x only and the bounce stays
    # vertical: the restitution itself survives (this documents where float32 is still fine)
    assert abs(_restitution(far32) - ref) < 1e-3
    x = far32.positions()[0, 0]
    assert abs(x - 1000.0) <= 1000.0 * 2.0**-23  # x is held only to float32 resolution


def test_empty_scene_and_single_particle_run(device):
    scene0 = Scene(dim=2, radius=np.zeros(0), density=RHO, contact=LinearContact(kn=1e5),
                   domain=Domain([0, 0], [1, 1]))
    sim0 = Simulation(scene0, np.zeros((0, 2)), device=device)
    sim0.advance(10, store=True)
    assert sim0.diagnostics()["energy_total_J"] == 0.0
    sim1 = _wall_drop(1e5, 0.3, device=device)
    sim1.advance(100, store=True)
    assert np.all(np.isfinite(sim1.positions()))
