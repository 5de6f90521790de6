"""Issue 6, heavy stability cases: high-speed impacts (10 and 100 m/s) of a 4 mm disc on a wall
and on another disc, and particles created overlapping.

Impacts. A contact is never missed: with contacts stiff enough for the speed (peak overlap
v0 / omega0 below the radius) the disc rebounds with the clipped dashpot's closed-form
restitution and never passes through; where one step would carry a disc more than half the
Verlet skin, the speed guard stops the run at once with its clear error. What the engine does
when the contact is too soft for the speed (v0 / omega0 > r: kn = 1e5 N/m, the seed scene's
stiffness, at 10 m/s) is recorded too: the disc is pushed through (the overlap passes the
centre, the force then points the other way); the run only warns about the overlap.

Overlaps at creation. The engine relaxes them: the elastic energy of the overlap turns into
kinetic energy (the books close), a RuntimeWarning names the overlap; it never blows up silently.
Coincident centres (no contact normal) are refused at creation and in add_particles.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from tests.verification.helpers import by_id, clipped_impact
from warpdem.engine import LinearContact, Scene, Simulation, SimulationError
from warpdem.walls import Domain, Segment

R, RHO, ZETA = 2e-3, 2500.0, 0.1
M = RHO * math.pi * R * R  # disc mass, thickness 1 m [kg]


def _wall_scene(kn: float) -> Scene:
    return Scene(
        dim=2,
        radius=np.array([R]),
        density=RHO,
        contact=LinearContact(kn=kn, damping_ratio=ZETA),
        domain=Domain([-0.5, -0.5], [0.5, 0.5]),
        walls=(Segment([-0.5, 0.0], [0.5, 0.0]),),
        gravity=np.zeros(2),
    )


def _pair_scene(kn: float) -> Scene:
    return Scene(
        dim=2,
        radius=np.full(2, R),
        density=RHO,
        contact=LinearContact(kn=kn, damping_ratio=ZETA),
        domain=Domain([-0.5, -0.5], [0.5, 0.5]),
        gravity=np.zeros(2),
    )


def _impact(device: str, target: str, kn: float, v0: float):
    """Run one impact for 3 contact times after touching; returns (sim, omega0)."""
    if target == "wall":
        sim = Simulation(_wall_scene(kn), [[0.0, 1.001 * R]], [[0.0, -v0]], device=device, precision="float64")
        m_eff = M
    else:
        sim = Simulation(
            _pair_scene(kn),
            [[-1.001 * R, 0.0], [1.001 * R, 0.0]],
            [[v0, 0.0], [-v0, 0.0]],
            device=device,
            precision="float64",
        )
        m_eff = 0.5 * M
    omega0 = math.sqrt(kn / m_eff)
    sim.run_until(3 * math.pi / omega0, store=True)
    return sim, omega0


@pytest.mark.parametrize("target", ["wall", "particle"])
@pytest.mark.parametrize("v0", [10.0, 100.0])
def test_stiff_enough_contact_rebounds_at_high_speed(device, target, v0):
    """kn = 1e9 N/m: peak overlap v0 / omega0 = 0.028 r (wall, 10 m/s) to 0.40 r (pair, 100 m/s);
    the default step (0.05 of the critical step, t_c / 31) moves the disc 0.014-0.14 of the half
    skin per step. Restitution within 0.5 % of the closed form (the fast suite's stiffness test
    measures that accuracy at this resolution)."""
    kn = 1e9
    sim, omega0 = _impact(device, target, kn, v0)
    x, v = by_id(sim, sim.positions(), sim.velocities())
    e_ref = clipped_impact(ZETA, omega0)[0]
    if target == "wall":
        assert x[0, 1] > R and v[0, 1] > 0, "the disc went through the wall"
        e = v[0, 1] / v0
    else:
        assert x[0, 0] < 0 < x[1, 0] and v[0, 0] < 0 < v[1, 0], "the discs passed through each other"
        e = (v[1, 0] - v[0, 0]) / (2 * v0)
    assert abs(e - e_ref) / e_ref < 5e-3, f"e = {e:.4f}, closed form {e_ref:.4f}"
    assert sim.max_overlap_seen < 0.5  # (in diameters: no overlap near the centre)


@pytest.mark.parametrize("target", ["wall", "particle"])
def test_speed_guard_stops_a_100_m_s_impact_at_the_seed_stiffness(device, target, tmp_path):
    """kn = 1e5 N/m: the default step is 4e-5 s, so 100 m/s is 4 mm per step, four times the half
    skin (r / 2 = 1 mm): the guard refuses at the first check, naming the particle and the speed."""
    with pytest.raises(SimulationError, match=r"moves .* m per step \(100 m/s\), more than half the neighbour skin"):
        if target == "wall":
            Simulation(_wall_scene(1e5), [[0.0, 1.001 * R]], [[0.0, -100.0]], device=device, state_dir=tmp_path)
        else:
            Simulation(
                _pair_scene(1e5),
                [[-1.001 * R, 0.0], [1.001 * R, 0.0]],
                [[100.0, 0.0], [-100.0, 0.0]],
                device=device,
                state_dir=tmp_path,
            )


def test_too_soft_contact_is_pushed_through_but_warned(device, tmp_path):
    """kn = 1e5 N/m at 10 m/s: v0 / omega0 = 5.6 mm > r = 2 mm, so the disc's centre crosses the
    wall during the contact and the two-sided segment then pushes it out the far side (measured:
    y = -47 mm, v = -8.75 m/s after 3 contact times). The contact was not missed (the disc lost
    speed to the dashpot): the contact is too soft for the speed. The default overlap guard stops
    the run at the step the overlap passes 0.4 d, naming the particle; without it
    (``max_overlap_error=None``) the disc goes through and only the overlap warning is raised."""
    sc = _wall_scene(1e5)
    guarded = Simulation(
        sc, [[0.0, 1.001 * R]], [[0.0, -10.0]], device=device, precision="float64", state_dir=tmp_path
    )
    with pytest.raises(SimulationError, match="particle id 0 overlaps a neighbour or a wall by more than 0.4"):
        guarded.advance(2000)
    # stopped while the centre is at the wall (the flag of a force pass is read at the next
    # step's sync: one step, 10 m/s x dt = 0.1 r, of latency), not 47 mm beyond it
    assert abs(guarded.positions()[0, 1]) < 0.5 * R
    sim = Simulation(sc, [[0.0, 1.001 * R]], [[0.0, -10.0]], device=device, precision="float64", max_overlap_error=None)
    omega0 = math.sqrt(1e5 / M)
    assert 10.0 / omega0 > R  # the closed form says: too soft for this speed
    with pytest.warns(RuntimeWarning, match="max overlap"):
        for _ in range(30):
            sim.advance(max(1, int(0.1 * math.pi / omega0 / sim.dt)), store=True)
            sim.diagnostics()
    y, vy = sim.positions()[0, 1], sim.velocities()[0, 1]
    assert y < -R and vy < 0  # through the wall
    assert -10.0 < vy  # it did meet the contact: the dashpot took some of its speed


@pytest.mark.parametrize("overlap", [0.02, 0.2, 0.5, 0.9])
def test_overlapping_creation_relaxes_with_the_books_closed(device, overlap, tmp_path):
    """Two discs created with centres (1 - overlap) x 2 r apart (overlap = delta / d), zeta = 0:
    they fly apart; the elastic energy 0.5 kn delta^2 becomes
    kinetic energy, E_total conserved to 1e-3 (leapfrog: the initial half kick takes the force of
    the overlapped state exactly; measured 4e-4 at 0.2). A warning names overlaps over 5 % d.
    Over 0.4 of a diameter the default overlap guard refuses the state at the first step (with
    ``max_overlap_error=None`` it is relaxed like the others)."""
    kn = 1e5
    sc = Scene(
        dim=2,
        radius=np.full(2, R),
        density=RHO,
        contact=LinearContact(kn=kn, damping_ratio=0.0),
        domain=Domain([-1.0, -1.0], [1.0, 1.0]),
        gravity=np.zeros(2),
    )
    x0 = (1 - overlap) * R
    if overlap > 0.4:
        guarded = Simulation(sc, [[-x0, 0.0], [x0, 0.0]], device=device, precision="float64", state_dir=tmp_path)
        with pytest.raises(SimulationError, match="overlaps a neighbour or a wall by more than 0.4"):
            guarded.advance(2)
    sim = Simulation(sc, [[-x0, 0.0], [x0, 0.0]], device=device, precision="float64", max_overlap_error=None)
    if overlap < 0.05:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # below the warning threshold: no warning
            d0 = sim.diagnostics()
    else:
        with pytest.warns(RuntimeWarning, match=r"max overlap .* exceeds"):
            d0 = sim.diagnostics()
    delta = 2 * R * overlap
    assert d0["elastic_energy_J"] == pytest.approx(0.5 * kn * delta**2, rel=1e-9)
    sim.run_until(20 * math.pi / math.sqrt(kn / (0.5 * M)), store=True)
    d = sim.diagnostics()
    assert sim.removed_count == 0
    x, v = by_id(sim, sim.positions(), sim.velocities())
    assert np.all(np.isfinite(v))
    assert x[0, 0] < -R and x[1, 0] > R and d["contacts"] == 0  # apart
    assert d["elastic_energy_J"] == 0.0
    assert abs(d["energy_total_J"] / d0["energy_total_J"] - 1.0) < 1e-3
    # the speed they part with: all the elastic energy as kinetic, shared equally (momentum 0)
    assert v[1, 0] == pytest.approx(math.sqrt(0.5 * kn * delta**2 / M), rel=1e-3)
    assert abs(v[0, 0] + v[1, 0]) <= 1e-12 * abs(v[1, 0])


def test_coincident_centres_are_refused_or_pushed_apart(device):
    """A pair at distance 0 has no contact normal: the engine refuses it at creation (and in
    add_particles) with an error naming both ids."""
    def free(n: int) -> Scene:  # n discs in a 2 m box, no walls, no gravity
        return Scene(
            dim=2,
            radius=np.full(n, R),
            density=RHO,
            contact=LinearContact(kn=1e5, damping_ratio=0.1),
            domain=Domain([-1.0, -1.0], [1.0, 1.0]),
            gravity=np.zeros(2),
        )

    sc = free(2)
    with pytest.raises(ValueError, match="particles 0 and 1 have the same centre"):
        Simulation(sc, [[0.0, 0.0], [0.0, 0.0]], device=device, precision="float64")
    # float32: centres distinct in float64 but equal once rounded are refused as well
    with pytest.raises(ValueError, match="same centre"):
        Simulation(sc, [[1000.0, 0.0], [1000.0 + 1e-6, 0.0]], device=device, precision="float32")
    # add_particles: a free row (the third grain flies out of the domain), then a grain put
    # on top of a live one is refused
    sim = Simulation(free(3), [[0.0, 0.0], [0.5, 0.0], [0.99, 0.0]], [[0, 0], [0, 0], [2.0, 0.0]], device=device)
    while sim.n == 3:
        sim.advance(200)
    with pytest.raises(SimulationError, match="same centre"):
        sim.add_particles(np.array([[0.5, 0.0]]), np.array([R]), np.array([7]))
