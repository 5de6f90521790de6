"""Issue 8, change 90: the neighbour rebuild's counting sort by cell (``Simulation.cell_sort == "count"``).

An integer atomic a row gives it a place in its cell, one scan over the cells' counts and the removed rows' flags
gives the offsets, a scatter puts each row there and ``cell_order`` puts each cell's few rows back in their old
order. So the permutation is the stable radix sort's, row for row, whatever order the atomics took: every run is
the same bit for bit as with CUB's radix sort on the CPU, and the permutation is the same on CUDA too."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.test_packed_acc import _assert_drains_alike, _assert_restart_continues, _run, _silo
from warpdem.bench import build
from warpdem.engine import SceneError, Simulation


def test_cell_sort_default_env_and_sparse_grid(device, monkeypatch):
    monkeypatch.delenv("WARPDEM_CELL_SORT", raising=False)
    sim = build(2, 400, device, "float32")
    assert sim.cell_sort == "count" and sim._n_cells <= Simulation.CELL_SORT_MAX_RATIO * sim.n
    assert sim._cell_end.ptr == sim._cell_off.ptr + 4  # (the cell ends: a view of the offsets, one on)
    monkeypatch.setenv("WARPDEM_CELL_SORT", "radix")
    assert build(2, 400, device, "float32").cell_sort == "radix"
    monkeypatch.setenv("WARPDEM_CELL_SORT", "counting")
    with pytest.raises(SceneError, match="WARPDEM_CELL_SORT.*'count' or 'radix'.*'counting'"):
        build(2, 400, device, "float32")
    monkeypatch.setenv("WARPDEM_CELL_SORT", "count")
    assert build(2, 400, device, "float32", deterministic=True).cell_sort == "radix"  # (see _pick_cell_sort)
    monkeypatch.delenv("WARPDEM_CELL_SORT")
    monkeypatch.setattr(Simulation, "CELL_SORT_MAX_RATIO", 0)  # (every grid is "sparse": the radix sort)
    assert build(2, 400, device, "float32").cell_sort == "radix"


def _scrambled(device: str, mode: str, dim: int, monkeypatch) -> Simulation:
    """The bench packing with its rows in a random order, a few of them removed (dead), and then one rebuild."""
    monkeypatch.setenv("WARPDEM_CELL_SORT", mode)
    sim = build(dim, 3000, device, "float32")
    assert sim.cell_sort == mode
    rng = np.random.default_rng(7)
    order = rng.permutation(sim.n)
    sim.x.assign(sim.x.numpy()[order])
    dead = np.zeros(sim.dead.shape[0], dtype=np.int32)
    dead[rng.choice(sim.n, 25, replace=False)] = 1  # (removed rows go last, in row order)
    sim.dead.assign(dead)
    sim._rebuild()
    return sim


@pytest.mark.parametrize("dim", [2, 3])
def test_counting_sort_gives_the_radix_permutation(device, dim, monkeypatch):
    """The same scrambled rows, sorted both ways: the same permutation and live count, and every occupied cell
    the same bounds (an empty cell is start = end in the counting sort and start = -1 in the radix sort's)."""
    a, b = (_scrambled(device, mode, dim, monkeypatch) for mode in ("count", "radix"))
    n = 3000 if dim == 2 else a._vals.shape[0]
    perm_a, perm_b = a._vals.numpy()[:n], b._vals.numpy()[:n]
    assert sorted(perm_a) == list(range(n))  # (a permutation of the rows)
    np.testing.assert_array_equal(perm_a, perm_b)
    assert a.n == b.n == n - 25
    nc = a._n_cells
    off = a._cell_off.numpy()
    start_b, end_b = b._cell_start.numpy(), b._cell_end.numpy()
    occupied = start_b >= 0
    assert occupied.sum() > 100
    np.testing.assert_array_equal(off[:nc][occupied], start_b[occupied])
    np.testing.assert_array_equal(off[1 : nc + 1][occupied], end_b[occupied])
    assert (off[:nc][~occupied] == off[1 : nc + 1][~occupied]).all()
    np.testing.assert_array_equal(a.positions(), b.positions())  # (the rows reordered alike)


def test_cell_order_puts_each_cell_in_row_order(device):
    """``cell_order`` on cells of 0 to 9 rows in a shuffled order: each ascending, the same rows."""
    import warp as wp

    sim = build(2, 300, device, "float32")
    rng = np.random.default_rng(3)
    sizes = rng.integers(0, 10, size=500)
    off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int32)
    perm = rng.permutation(int(off[-1])).astype(np.int32)
    perm_d = wp.array(perm, dtype=wp.int32, device=device)
    wp.launch(sim.k.cell_order, dim=len(sizes), inputs=[len(sizes), wp.array(off, dtype=wp.int32, device=device),
                                                        perm_d], device=device)
    out = perm_d.numpy()
    for c in range(len(sizes)):
        np.testing.assert_array_equal(out[off[c] : off[c + 1]], np.sort(perm[off[c] : off[c + 1]]))


def test_counting_sort_drains_the_silo_as_before(device, monkeypatch):
    """The change-33 silo (rebuilds, removals, a gauge) for 3000 steps sorted both ways: bit for bit on the CPU;
    on CUDA the same discharge to its spread and each run's energy balance (test_packed_acc.py's tolerance)."""
    runs = []
    for mode in ("count", "radix"):
        monkeypatch.setenv("WARPDEM_CELL_SORT", mode)
        sim = _silo(device, True)
        assert sim.cell_sort == mode
        runs.append(_run(sim))
    _assert_drains_alike(*runs, device)


@pytest.mark.parametrize("dim", [2, 3])
def test_counting_sort_runs_the_bench_as_before(device, dim, monkeypatch):
    """The bench packing, 200 steps with a rebuild forced every 20 (captured rebuilds and blocks on CUDA): the
    same rebuilds and pairs, and the same state bit for bit on the CPU. On CUDA the float atomics add in any order:
    the positions agree to a few float32 ulp of the coordinates (1e-6 of the largest, ~8 ulp; an H100 gave 3 of
    6000 coordinates 1 ulp apart after 200 steps), where a wrong order of the rows' sums or pairs moves discs by
    the size of a contact's overlap."""
    out = []
    for mode in ("count", "radix"):
        monkeypatch.setenv("WARPDEM_CELL_SORT", mode)
        sim = build(dim, 2000, device, "float32", rebuild_every=20, sync_every=16 if device != "cpu" else 1)
        sim.advance(200, store=True)
        out.append((sim.rebuild_count, sim.n_pairs, sim.positions()[np.argsort(sim.ids())], sim.diagnostics()))
    (ra, pa, xa, da), (rb, pb, xb, db) = out
    assert ra == rb >= 10 and pa == pb > 0
    if device == "cpu":
        np.testing.assert_array_equal(xa, xb)
        assert da == db
    else:
        np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-6 * float(np.abs(xa).max()))


@pytest.mark.parametrize("write,read", [("count", "radix"), ("radix", "count")])
def test_checkpoints_do_not_depend_on_the_cell_sort(device, write, read, tmp_path, monkeypatch):
    """The sort's arrays are a rebuild's scratch, not saved: a checkpoint written under one sort restores under the
    other and the run goes on as if uninterrupted (bit for bit on the CPU)."""
    monkeypatch.setenv("WARPDEM_CELL_SORT", write)
    a = _silo(device, True)
    b = _assert_restart_continues(a, tmp_path, device, lambda: monkeypatch.setenv("WARPDEM_CELL_SORT", read))
    assert (a.cell_sort, b.cell_sort) == (write, read)
