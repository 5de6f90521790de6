"""Particles added during a run (reinjection): contacts, history and the energy books."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.engine import LinearContact, Scene, Simulation, SimulationError
from warpdem.walls import Domain, Segment


def _silo(device):
    r = 0.001
    nx, ny = 10, 6
    j, i = np.divmod(np.arange(nx * ny), nx)
    pos = np.stack([-0.009 + i * 2.1 * r, 0.004 + j * 2.1 * r], 1)
    walls = (
        Segment([-0.011, 0.0], [-0.002, 0.0], name="floor"),
        Segment([0.002, 0.0], [0.011, 0.0], name="floor"),
        Segment([-0.011, 0.0], [-0.011, 0.05]),
        Segment([0.011, 0.0], [0.011, 0.05]),
    )
    scene = Scene(
        dim=2, radius=np.full(len(pos), r), density=2500.0,
        contact=LinearContact(kn=1e4, damping_ratio=0.3, friction=0.4),
        domain=Domain([-0.012, -0.01], [0.012, 0.05]), walls=walls,
    )
    return Simulation(scene, pos, device=device, precision="float64")


def test_reinjected_particles_rejoin_and_energy_balance_closes(device):
    sim = _silo(device)
    sim.advance(1, store=True)
    e0 = sim.diagnostics()["energy_total_J"]
    while sim.removed_count < 10:
        sim.advance(500)
    gone = np.concatenate(sim.removed_ids)[:10]
    # put them back at the top, spaced so they do not overlap anything
    k = np.arange(10)
    x = np.stack([-0.008 + 0.004 * (k % 5), 0.040 + 0.004 * (k // 5)], 1)  # 4 mm apart, r = 1 mm
    sim.add_particles(x, np.full(10, 0.001), gone)
    assert sim.n == 60 - sim.removed_count + 10
    sim.advance(3000, store=True)
    d = sim.diagnostics()
    # the books close with the injected energy counted: the leapfrog's energy error at
    # dt = 0.05 dt_crit over a few thousand damped steps is ~1e-3 of the dissipated energy
    dissipated = d["damping_dissipated_J"] + d["friction_dissipated_J"]
    assert abs(d["energy_total_J"] - e0) < 5e-3 * dissipated
    # the re-added ids are live again and have fallen onto the pile (below their insertion height)
    ids = sim.ids()
    pos = sim.positions()
    back = np.isin(ids, gone)
    assert back.any() and np.all(pos[back, 1] < 0.040)


def test_adding_beyond_capacity_is_refused(device):
    sim = _silo(device)
    with pytest.raises(SimulationError, match="capacity"):
        sim.add_particles(np.zeros((1, 2)) + 0.04, [0.001], [999])


def test_adding_a_grain_larger_than_the_scene_s_largest_is_refused():
    """The neighbour grid's cells, its reach and the periodic-length check are made for the scene's
    largest radius: a larger added grain would miss contacts, so it is refused (naming the limit)."""
    sim = _silo("cpu")
    sim.advance(1)
    while sim.removed_count < 1:
        sim.advance(500)
    gone = np.concatenate(sim.removed_ids)[:1]
    with pytest.raises(SimulationError, match=r"at most the scene's largest radius r_max = 0\.001 m, got 0\.0011 m"):
        sim.add_particles(np.array([[0.0, 0.04]]), [0.0011], gone)
    sim.add_particles(np.array([[0.0, 0.04]]), [0.001], gone)  # the largest radius itself is fine
    assert sim.removed_count - 1 == 60 - sim.n
