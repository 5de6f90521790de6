"""Issue 6, heavy stability case: a 1:10 size-ratio packing (2D discs of r = 0.5 mm and 5 mm)
settles in a box and its walls carry exactly its weight.

The critical step is set by the small discs (100x lighter than the large ones), the neighbour
grid's cells by the small ones too, so a large disc spans many cells: the case the cell search
must get right. 12 large discs on the floor of a 6 cm box, 200 (1000: validation) small ones
poured above them.

The step is 0.9 of :meth:`Scene.damped_time_step_limit` with ``packed=True`` (dt_fraction 0.141):
at zeta = 0.9 the settled small discs form triangular crystallites whose collective normal mode
is unstable under the explicit dashpot estimate above that (dt_fraction 0.157). At the
dt_fraction 0.2 used before, they chattered (a period-2 limit cycle: per-contact forces
alternating 0 <-> 0.17 N on discs of weight 0.019 N, v_{n+1/2} alternating +-1.3 mm/s while the
synchronised velocities, and so the kinetic energy, showed 3e-5 m/s): the one-step wall load
alternated by 5.9e-4 W (200 small discs; 4e-2 W with 1000) and read 0.9997 W, 1.0039 W (CUDA),
1.020 W at the stored (even) steps. The wall books were right all along: -sum of the books =
sum of the contact forces on the particles to 1e-16, and the time-averaged load was W to 1e-6.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, box_2d, domain, linear, wall_load_window

G = 9.81
R_SMALL, R_LARGE = 0.5e-3, 5e-3
WIDTH = 0.06


def _positions(n_large: int, n_small: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Large discs side by side in a row on the floor (gap 2 %), small ones on a jittered
    square lattice above them, none overlapping."""
    rng = np.random.default_rng(seed)
    pitch_l = 2.04 * R_LARGE
    n_row = int((WIDTH - 2 * R_LARGE) // pitch_l) + 1
    xl = [(R_LARGE * 1.02 + pitch_l * (i % n_row), R_LARGE * 1.02 + pitch_l * (i // n_row)) for i in range(n_large)]
    y0 = max(y for _, y in xl) + R_LARGE + 2 * R_SMALL
    pitch_s = 2.5 * R_SMALL
    n_col = int((WIDTH - 2 * R_SMALL) // pitch_s)
    xs = [(R_SMALL * 1.2 + pitch_s * (i % n_col), y0 + pitch_s * (i // n_col)) for i in range(n_small)]
    x = np.array(xl + xs, dtype=float)
    x[n_large:] += rng.uniform(-0.1, 0.1, (n_small, 2)) * R_SMALL
    r = np.concatenate([np.full(n_large, R_LARGE), np.full(n_small, R_SMALL)])
    return x, r


@functools.cache
def _settled(device: str, n_small: int):
    x, r = _positions(12, n_small, 3)
    top = float(x[:, 1].max()) + 0.01
    lo, hi = np.zeros(2), np.array([WIDTH, top])
    sc = Scene(
        dim=2,
        radius=r,
        density=2500.0,
        contact=linear(1e5, 0.9, 0.5),
        domain=domain(lo - 0.01, hi + 0.01),
        walls=box_2d(lo, hi),
        gravity=np.array([0.0, -G]),
    )
    # (the large discs press the small ones under them ~12 % d deep: warned, expected at kn = 1e5)
    dt = 0.9 * sc.damped_time_step_limit(packed=True)
    sim = Simulation(sc, x, device=device, precision="float64", dt=dt, max_overlap_warn=0.2)
    weight = float(sc.mass.sum()) * G
    for _ in range(60):
        sim.advance(1000, store=True)
        sim.diagnostics()  # (books max_overlap_seen)
        ke, rattlers = _packing_ke(sim)
        if ke < 1e-8 * weight * 2 * R_SMALL:
            break
    return sim, weight, (ke, rattlers)


def _packing_ke(sim) -> tuple[float, int]:
    """Kinetic energy [J] (translation) of the packing without its rattlers, and the number of
    rattlers: particles with fewer than 2 contacts (walls included), e.g. a small disc rolling
    on the floor in a cavity under two large ones, trading spin and speed with their surfaces
    for 1e5 steps (measured: 2.2e-9 J, 8x the settling threshold, while the load is W to 1e-10)."""
    c = sim.contacts()
    n = sim.scene.count
    ncon = np.bincount(c["i"], minlength=n) + np.bincount(c["j"][c["j"] >= 0], minlength=n)
    v, ids = sim.velocities(), sim.ids()
    ke = np.zeros(n)
    ke[ids] = 0.5 * sim.masses() * (v * v).sum(1)
    rattler = ncon < 2
    return float(ke[~rattler].sum()), int(rattler.sum())


@pytest.mark.parametrize("n_small", [200, pytest.param(1000, marks=pytest.mark.validation)])
def test_size_ratio_10_packing_walls_carry_its_weight(device, n_small):
    sim, weight, (ke, rattlers) = _settled(device, n_small)
    sc = sim.scene
    assert ke < 1e-8 * weight * 2 * R_SMALL, "did not settle in 60,000 steps"
    assert rattlers <= 0.05 * sc.count  # measured (cpu): 4 of 212
    assert sim.removed_count == 0 and sim.n == sc.count
    x, r = sim.positions(), sim.radii()
    assert np.all(np.isfinite(x))
    # nobody escaped the box or sank into a wall by more than the largest overlap seen
    ov = sim.max_overlap_seen * 2 * r
    assert np.all(x[:, 0] - r >= -ov) and np.all(x[:, 0] + r <= WIDTH + ov)
    assert np.all(x[:, 1] - r >= -ov)
    # The books: the walls are the only external force besides gravity and pair forces cancel
    # (+f/-f from one evaluation), so over a window of N steps the leapfrog gives exactly
    # sum m v_N - sum m v_0 = dt sum_k (R_k + R_{k+1})/2, R_k = -(wall load)_k - W (synchronised
    # v_n = v_{n-1/2} + dt/2 a_n: the trapezoid of the step forces). Anything acting but not
    # booked would show here; measured (cpu) to 4e-16 W.
    f = sim.wall_forces()
    assert abs(f[:, 0].sum()) <= 1e-3 * weight
    n_win = 2000
    loads, p, _ = wall_load_window(sim, n_win)
    res = -loads - weight
    impulse = sim.dt * float(0.5 * (res[:-1] + res[1:]).sum())
    assert abs((p[1] - p[0]) - impulse) <= 1e-9 * weight * n_win * sim.dt, (p[1] - p[0], impulse)
    # Static equilibrium: the load averaged over the window is W up to the momentum change of
    # the remaining motion, -(p_N - p_0) / (N dt W): measured (cpu) -5.4e-6 (200 small discs),
    # -4.9e-6 (1000); a single step's load is within 1e-4 too (7.5e-6, 4.6e-5) and does not
    # alternate (no chatter: consecutive loads within 1e-6 W, measured 2.1e-7 and 9e-9 W).
    mean = float(0.5 * (loads[:-1] + loads[1:]).mean())
    assert abs(mean / -weight - 1.0) <= 1e-4, f"vertical, window mean: {mean / -weight - 1:.3g}"
    assert abs(loads[-1] / -weight - 1.0) <= 1e-4, f"vertical, one step: {loads[-1] / -weight - 1:.3g}"
    assert np.abs(np.diff(loads[-10:])).max() <= 1e-6 * weight, "wall load alternates: chatter"
    # the small grains found the gaps: some sit below the top of the large ones
    small = r < 2 * R_SMALL
    assert np.any(x[small, 1] < 2 * R_LARGE)
