"""The diagnostics' reduction (``Simulation._reduce_diag``): each column of the per-particle table
summed (column 1, the largest overlap, by max) in the fixed order its docstring states, to the bit,
on every device: chunks of 64 rows in row order, then the chunks' results the same way, until one
row is left. Issue 8, change 81 gave the kernel a thread per output row and column; the order, and so
every bit of the diagnostics, must not change.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain, lattice_polydisperse, linear

CHUNK = 64  # rows per thread and pass (Simulation._reduce_diag)


def tree_reduce(rows: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """The reduction's order in Python floats (IEEE double, as the kernel's float64 adds)."""
    cur = [[float(a) for a in r] for r in rows]
    while len(cur) > 1:
        nxt = []
        for a in range(0, len(cur), chunk):
            out = []
            for col in range(rows.shape[1]):
                acc = 0.0
                for r in cur[a : a + chunk]:
                    acc = max(acc, r[col]) if col == 1 else acc + r[col]
                out.append(acc)
            nxt.append(out)
        cur = nxt
    return np.array(cur[0])


@pytest.mark.parametrize("n", [300, 4_500])  # two passes (300 -> 5 -> 1), three (4,500 -> 71 -> 2 -> 1)
def test_diagnostics_reduce_in_their_fixed_order_to_the_bit(device: str, n: int) -> None:
    rng = np.random.default_rng(11)
    lo, hi = np.zeros(2), np.full(2, 6e-3 * np.ceil(np.sqrt(n)))  # [m]: a lattice of ~6 mm, discs of 3.2-4.8 mm
    x, r = lattice_polydisperse(2, n, lo, hi, 1.6e-3, 2.4e-3, 5)
    sc = Scene(dim=2, radius=r, density=1000.0, contact=linear(1e5, zeta=0.2, mu=0.5),
               domain=domain(lo, hi, (True, True)), walls=(), gravity=np.array([0.0, -9.81]))
    v = rng.normal(size=(n, 2)) * 0.3  # [m/s]: the lattice's pairs meet within the steps below
    sim = Simulation(sc, x, v, device=device, precision="float64", max_overlap_error=None)
    sim.advance(400, store=True)
    d = sim.diagnostics()
    table = sim._pdiag.numpy().T[: sim.n]  # (a column a particle, change 92)
    assert table[:, 2].sum() > 0 and table[:, 1].max() > 0, "no contacts: the test would not read those columns"
    per_chunk = np.add.reduceat(table != 0.0, np.arange(0, len(table), CHUNK), axis=0)
    chunks_with_values = np.count_nonzero(per_chunk, axis=0)
    assert np.all(chunks_with_values >= 2), f"each column must take values from 2 chunks or more: {chunks_with_values}"
    want = tree_reduce(table)
    got = sim._diag.numpy().astype(np.float64)
    np.testing.assert_array_equal(got, want)  # the same adds in the same order: equal to the bit
    assert d["kinetic_energy_J"] == want[3] and d["max_overlap_over_d"] == want[1]
