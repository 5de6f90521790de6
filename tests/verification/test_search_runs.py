"""Issue 8, change 114: the pair search visits a run of cells along a non-periodic x as one range of rows.

With the counting sort by cell the cell bounds are the offsets of every cell, empty ones included, so the rows of
cells c .. c + 2k along x are one range; a row of the scene's smallest radius also starts its ranges past itself, as
it owns no row below its own. The same candidates are read in the same order, so the lists are the cell-by-cell
search's, bit for bit: the same partners, the same carried-over springs, the same run. What would show a fault: a
run cut one cell short or long at the grid's edge (a pair lost or a non-neighbour tested, which the distance test
would drop, but then the list's order or its counts differ where the memo is full), the skip of the cells below a
row's own taken wrongly (pairs lost), or the smallest-radius start taken for a larger row (its pairs with smaller
rows lost). Each case runs with the runs off and on from the same state and compares the lists and the state."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import (
    Scene,
    Simulation,
    box_2d,
    box_3d_planes,
    domain,
    lattice_polydisperse,
    linear,
    silo_2d,
)


def _scene(case: str):
    """(scene, positions, velocities) of a case: a small 2D silo (one radius), a polydisperse 2D box, the same
    periodic along y (runs along x still), periodic along x (no runs: cell by cell either way), a polydisperse
    3D box."""
    if case == "silo":
        sc, x, v, _ = silo_2d(linear(1e5, 0.2, 0.4))
        return sc, x, v
    dim = 3 if case == "box3d" else 2
    lo, hi = np.zeros(dim), np.full(dim, 0.03 if dim == 3 else 0.05)
    x, r = lattice_polydisperse(dim, 300 if dim == 3 else 400, lo, hi, 0.6e-3, 1.2e-3, seed=5)
    per = {"periodic_x": (True, False), "periodic_y": (False, True)}.get(case, (False,) * dim)
    walls = box_3d_planes(lo, hi) if dim == 3 else tuple(
        w for w in box_2d(lo, hi) if not (per[0] and w.name in ("left", "right"))
        and not (per[1] and w.name in ("floor", "top")))
    sc = Scene(dim=dim, radius=r, density=2500.0, contact=linear(1e5, 0.2, 0.4), walls=walls,
               domain=domain(lo - (0 if per[0] else 0.004), hi + (0 if per[0] else 0.004), per))
    rng = np.random.default_rng(9)
    return sc, x, rng.normal(0.0, 0.05, x.shape)


@pytest.mark.parametrize("case", ["silo", "box2d", "periodic_y", "periodic_x", "box3d"])
def test_the_search_by_runs_builds_the_cell_by_cell_lists(device, case, monkeypatch):
    monkeypatch.setenv("WARPDEM_CELL_SORT", "count")  # (the runs need the counting sort's bounds; sparse grids
    runs = []  # take the radix sort by default)
    for on in (False, True):
        monkeypatch.setattr(Simulation, "SEARCH_RUNS", on)
        sc, x, v = _scene(case)
        sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2)
        sim.advance(400)  # (rebuilds: contacts form and carry their springs over)
        runs.append(sim)
    off, on = runs
    assert on.cell_sort == "count" and on.rebuild_count == off.rebuild_count > 2
    assert on.n_pairs == off.n_pairs > 0
    rows = on.n + 1
    np.testing.assert_array_equal(on.pair_start.numpy()[:rows], off.pair_start.numpy()[:rows])
    m = int(on.pair_start.numpy()[on.n]) if on.list_lanes == 1 else on.pj.shape[0]
    for name in ("pj", "hist"):
        np.testing.assert_array_equal(getattr(on, name).numpy()[:m], getattr(off, name).numpy()[:m])
    for f in ("positions", "velocities", "spins"):
        assert getattr(on, f)().tobytes() == getattr(off, f)().tobytes(), f
