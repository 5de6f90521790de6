"""Issue 6, heavy stability case: a 1:10 size-ratio packing (2D discs of r = 0.5 mm and 5 mm)
settles in a box and its walls carry exactly its weight.

The critical step is set by the small discs (100x lighter than the large ones), the neighbour
grid's cells by the small ones too, so a large disc spans many cells: the case the cell search
must get right. 12 large discs on the floor of a 6 cm box, 400 small ones poured above them.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, box_2d, domain, linear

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
    sim = Simulation(sc, x, device=device, precision="float64", dt_fraction=0.2, max_overlap_warn=0.2)
    weight = float(sc.mass.sum()) * G
    for _ in range(60):
        sim.advance(1000, store=True)
        d = sim.diagnostics()
        if d["kinetic_energy_J"] < 1e-8 * weight * 2 * R_SMALL:
            break
    return sim, weight, d


@pytest.mark.parametrize(
    "n_small",
    [
        200,
        pytest.param(
            1000,
            marks=[
                pytest.mark.validation,
                pytest.mark.xfail(
                    strict=True,
                    reason="engine books: with 1000 small discs the settled, static packing (KE 3e-8 W d_small, "
                    "contact list = brute force, no duplicates) loads its walls with 1.020 W, not W; with 200 "
                    "small discs 0.9997 W. Reported to the engine owner.",
                ),
            ],
        ),
    ],
)
def test_size_ratio_10_packing_walls_carry_its_weight(device, n_small):
    sim, weight, d = _settled(device, n_small)
    sc = sim.scene
    assert d["kinetic_energy_J"] < 1e-8 * weight * 2 * R_SMALL, "did not settle in 60,000 steps"
    assert sim.removed_count == 0 and sim.n == sc.count
    x, r = sim.positions(), sim.radii()
    assert np.all(np.isfinite(x))
    # nobody escaped the box or sank into a wall by more than the largest overlap seen
    ov = sim.max_overlap_seen * 2 * r
    assert np.all(x[:, 0] - r >= -ov) and np.all(x[:, 0] + r <= WIDTH + ov)
    assert np.all(x[:, 1] - r >= -ov)
    # static equilibrium, as for the 1:1.5 packing of tests/verification/test_packing.py:
    # 1e-3 of the weight (residual = sum m a of the remaining vibration). Measured (cpu): KE
    # below 1e-8 W d_small after ~23,000 steps; vertical -3.8e-4, horizontal -5e-4 there. NOTE:
    # the vertical residual does not go to 0 as KE does: -2.93e-4 W at KE = 1e-17 J with every
    # disc still to 3e-10 m over 2000 steps and sum m a = 5e-7 W, so ~3e-4 of the weight is
    # carried by something the wall books do not see (reported to the engine owner).
    f = sim.wall_forces()
    assert abs(f[:, 1].sum() / -weight - 1.0) <= 1e-3, f"vertical: {f[:, 1].sum() / -weight - 1:.3g}"
    assert abs(f[:, 0].sum()) <= 1e-3 * weight
    # the small grains found the gaps: some sit below the top of the large ones
    small = r < 2 * R_SMALL
    assert np.any(x[small, 1] < 2 * R_LARGE)
