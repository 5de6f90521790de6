"""The first partner of each row kept beside the pair list (``Simulation.pair_first``; docs/performance.md,
change 54: the force passes load it with the particle's own state instead of waiting for the row's start).
After every neighbour rebuild ``pair_first[i]`` must be the partner in row i's first slot, ``pj[start[i]]``,
for every row that has a pair: half and full lists, CSR and sliced ELL, the CPU threads' search blocks, and
rebuilds that remove particles. The gather pass never reads it and keeps none."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.bench import build

CASES = [  # dim, force pass, list lanes, CPU threads
    (2, "scatter", 1, 1),
    (2, "scatter", 32, 1),
    (3, "scatter", 1, 2),
    (3, "full", 32, 1),
    (2, "full", 1, 1),
    (2, "records", 1, 1),
    (2, "pairs", 1, 1),
]


def _first_slots(sim) -> tuple[np.ndarray, np.ndarray]:
    """(row, partner in the row's first slot) of every row with a pair, read from the list itself."""
    n = sim.n
    start = sim.pair_start.numpy()[: n + 1].astype(np.int64)
    cnt = sim.pair_cnt.numpy()[:n] if sim.list_lanes > 1 else np.diff(start)
    rows = np.flatnonzero(cnt > 0)
    return rows, sim.pj.numpy()[start[rows]]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}d-{c[1]}-L{c[2]}-T{c[3]}")
def test_first_partner_is_the_first_slot(device, case):
    dim, force_pass, lanes, threads = case
    if threads > 1 and not device.startswith("cpu"):
        pytest.skip("CPU threads are a CPU feature")
    sim = build(dim, 600, device, "float32", force_pass=force_pass, list_lanes=lanes, cpu_threads=threads)
    checked = 0
    for r in range(4):
        if r == 2:  # move a few particles past the top of the domain: the next step removes them at a rebuild
            x = sim.x.numpy()
            x[:7, dim - 1] = sim.scene.domain.hi[dim - 1] + 1e-3
            sim.x.assign(x)
        n0 = sim.n
        sim._flags.fill_(1)  # a rebuild at the next step
        sim.advance(3)
        if r == 2:
            assert sim.n == n0 - 7, "the particles moved out were not removed"
        rows, first = _first_slots(sim)
        assert len(rows) > sim.n // 3  # (a dense packing: most rows own pairs)
        got = sim.pair_first.numpy()[rows]
        bad = np.flatnonzero(got != first)
        assert bad.size == 0, f"rebuild {r}: pair_first differs from pj[start[i]] in rows {rows[bad][:10]}"
        checked += len(rows)
    assert sim.rebuild_count >= 4 and checked > 0


def test_gather_pass_keeps_no_first_partner():
    sim = build(2, 200, "cpu", "float32", force_pass="gather")
    sim.advance(2)
    assert not sim.features.first_partner and sim.pair_first.shape[0] == 0
