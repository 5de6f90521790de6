"""Two grains pressed together fall out of the domain (session 36, docs/stability.md's known gap).

B rides on A, overlapping 0.05 r and sliding sideways (the tangential spring loads); no damping.
Prints energy_total_J - E0 before and after A leaves: the drop is the cut contact's elastic
energy, less the tangential spring's release that the friction book takes.

    python3 docs/cpu_s36/cut_two_bodies.py
"""

import numpy as np

from warpdem.engine import LinearContact, Scene, Simulation
from warpdem.engine.scene import HertzContact
from warpdem.walls import Domain

r = 1e-3
cases = [
    ("linear 2D", 2, LinearContact(kn=1e4, damping_ratio=0.0, friction=0.5), {}),
    ("hertz 3D", 3, HertzContact(youngs_modulus_Pa=1e8, poisson_ratio=0.3, friction=0.5), {"impact_speed_m_s": 1.0}),
]
for name, dim, law, extra in cases:
    lo = (-0.01, 0.0) if dim == 2 else (-0.01, 0.0, -0.01)
    hi = (0.01, 0.02) if dim == 2 else (0.01, 0.02, 0.01)
    sc = Scene(dim=dim, radius=np.full(2, r), density=2500.0, contact=law,
               domain=Domain(lo, hi, (False,) * dim), walls=(), **extra)
    h = np.sqrt((1.95 * r) ** 2 - (0.3 * r) ** 2)
    x = np.zeros((2, dim))
    x[0, :2] = [-r, 0.01 * r]
    x[1, :2] = [-r + 0.3 * r, 0.01 * r + h]
    v = np.zeros((2, dim))
    v[:, 1] = -0.5
    v[1, 0] = 0.02
    sim = Simulation(sc, x, v, device="cpu", precision="float64", dt=1e-7, track_energy=True)
    sim.advance(1, store=True)
    d0 = sim.diagnostics()
    last = None
    while sim.n == 2 and sim.step_count < 20000:
        last = sim.diagnostics()
        sim.advance(1, store=True)
    d = sim.diagnostics()
    print(f"{name}: E0 = {d0['energy_total_J']:.6e} J; before A leaves: E - E0 = "
          f"{last['energy_total_J'] - d0['energy_total_J']:.3e} J, elastic {last['elastic_energy_J']:.3e} J; "
          f"after: E - E0 = {d['energy_total_J'] - d0['energy_total_J']:.3e} J (step {sim.step_count})")
