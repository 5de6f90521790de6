"""Issue 7: the energy balance still closes with each new contact feature (the helper is in
tests/verification/energy_books.py: 1 % of the energy dissipated, at every sample).

Scene: a small frictional pile of spheres dropped into a box of six Planes (gravity on), so
contacts form, slide, roll and break all the time, particle-particle and particle-wall.
"""

from __future__ import annotations

import math

import numpy as np

from tests.verification.energy_books import assert_balance_closes, books
from tests.verification.helpers import Scene, Simulation, box_3d_planes, domain, lattice_polydisperse
from warpdem.engine.scene import HertzContact

LO, HI = np.zeros(3), np.array([0.012, 0.012, 0.03])


def _pile(contact, wall_contact, **scene_kw):
    x, r = lattice_polydisperse(3, 40, LO, HI, 0.8e-3, 1.2e-3, seed=5)
    sc = Scene(dim=3, radius=r, density=2500.0, contact=contact, walls=box_3d_planes(LO, HI),
               wall_contacts={"wall": wall_contact}, domain=domain(LO - 0.01, HI + 0.01), **scene_kw)
    v = np.random.default_rng(4).normal(size=x.shape) * 0.2
    return sc, x, v


def test_hertz_mindlin_books_close(device):
    """Damped (e = 0.5), frictional (mu = 0.5) Hertz-Mindlin spheres on rigid walls: the damping book
    (dashpot, clipped spring, onset windows) and the friction book (sliding, tangential dashpot and
    the Mindlin stiffness-change term) close the balance."""
    mat = HertzContact(youngs_modulus_Pa=1e7, poisson_ratio=0.3, restitution=0.5, friction=0.5,
                       tangential_damping_ratio=0.2)
    wall = HertzContact(youngs_modulus_Pa=math.inf, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    sc, x, v = _pile(mat, wall, impact_speed_m_s=1.0)
    sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2)
    samples = books(sim, 12, 500)
    last = samples[-1]
    assert last["friction_dissipated_J"] > 0.01 * last["damping_dissipated_J"] > 0
    assert sim.removed_count == 0
    assert_balance_closes(samples)


def test_all_new_features_together_books_close(device):
    """Hertz-Mindlin with the dashpot, Cundall local damping, EPSD rolling resistance and a vertically
    vibrating floor at once: every book (damping, friction incl. rolling, elastic incl. the rolling
    springs, wall work) together still closes the balance."""
    from warpdem.walls import Motion, Plane

    mat = HertzContact(youngs_modulus_Pa=1e7, poisson_ratio=0.3, restitution=0.7, friction=0.5, rolling_friction=0.1)
    wall = HertzContact(youngs_modulus_Pa=math.inf, poisson_ratio=0.3, restitution=0.7, friction=0.5,
                        rolling_friction=0.1)
    sc, x, v = _pile(mat, wall, impact_speed_m_s=1.0, local_damping=0.05, rolling_model="epsd")
    w = list(sc.walls)
    w[0] = Plane(w[0].point, w[0].normal, motion=Motion((0.0, 0.0, 0.0), (0.0, 0.0, 2e-4), 50.0))
    from dataclasses import replace

    sc = replace(sc, walls=tuple(w))
    sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2)
    f = sim.features
    assert f.hertz and f.local_damping and f.epsd and f.moving_walls and f.damping
    samples = books(sim, 12, 500)
    assert samples[-1]["wall_work_J"] != 0.0
    assert_balance_closes(samples)
