"""The pair search's memo (the count pass keeps each row's first partners, the fill pass reads them
instead of searching the cells again; docs/performance.md, change 26) and its skipping of the cells
before a row's own (change 75) build the same lists as searching every cell twice: bit-identical
states and lists after forced neighbour rebuilds, also where rows overflow the memo and fall back to
the search (width 2: most rows), in both memo layouts (by row: the CPU's, by column: CUDA's), for the
half and the full list, CSR and sliced ELL, and the CPU threads' search blocks. On CUDA the scatter
pass runs in Warp's deterministic mode (float atomics otherwise sum in any order, and two runs differ
in the last bit whatever the lists)."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.bench import build

CASES = [  # dim, force pass, list lanes, CPU threads
    (2, "scatter", 1, 1),
    (3, "scatter", 32, 1),
    (3, "full", 32, 1),
    (2, "full", 1, 1),
    (3, "scatter", 1, 2),
]


def _run(device: str, dim: int, force_pass: str, lanes: int, threads: int, width: int | None,
         by_column: bool = False, skip: bool = True) -> list[np.ndarray]:
    if threads > 1 and not device.startswith("cpu"):
        pytest.skip("CPU threads are a CPU feature")
    # (on CUDA the scatter pass adds the partner's share with float atomics, summed in any order: two runs
    # are bit-identical only with Warp's deterministic reductions; the full pass has no float atomics.
    # Seen on an H200: x differs at the last bit between two runs without it)
    det = force_pass == "scatter" and not device.startswith("cpu")
    sim = build(dim, 800, device, "float32", force_pass=force_pass, list_lanes=lanes, cpu_threads=threads,
                deterministic=det)
    if not skip:  # no row skips the cells before its own (change 75 off: a smallest radius of 0)
        sim._r_min_dev.fill_(0.0)
    if width is not None:  # (the widths of this Simulation only)
        sim.MEMO_WIDTH = dict.fromkeys(sim.MEMO_WIDTH, width)
    if by_column:  # the CUDA layout (a row's k-th partner at i + k rows) on any device
        layout = sim._search_memo

        def column(rows: int):
            memo, w, _, _ = layout(rows)
            return memo, w, 1, rows

        sim._search_memo = column
    for _ in range(4):
        sim.advance(6)
        sim._flags.fill_(1)  # a rebuild at the next step
    sim.advance(2)
    assert sim.rebuild_count >= 5
    n = sim.n_pairs
    return [a.numpy() for a in (sim.x, sim.v, sim.w, sim.f)] + [sim.pj.numpy()[: max(n, 1)], sim.hist.numpy()]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}d-{c[1]}-L{c[2]}-T{c[3]}")
def test_memo_lists_equal_searching_twice(device, case):
    searched = _run(device, *case, width=0)  # every row searched twice, as before the memo
    memo = _run(device, *case, width=None)  # the default widths: every row from the memo here
    overflow = _run(device, *case, width=2)  # rows with more than 2 partners searched again
    column = _run(device, *case, width=None, by_column=True)
    # the count and the fill searches reading every cell, as before change 75 (the bench packing is monodisperse:
    # by default every row skips the cells before its own)
    unskipped = _run(device, *case, width=0, skip=False)
    for got, what in ((memo, "memo"), (overflow, "memo overflow"), (column, "memo by column"),
                      (unskipped, "every cell read")):
        for a, b, name in zip(searched, got, ("x", "v", "w", "f", "pj", "hist"), strict=True):
            assert a.shape == b.shape and a.tobytes() == b.tobytes(), f"{what}: {name} differs from searching twice"
