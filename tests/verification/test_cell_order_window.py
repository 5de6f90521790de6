"""Issue 8, session 18: the tiled cell order (``Simulation(cell_tile=...)``) and the scatter pass's shared-memory
window over the packed records (``Simulation(acc_window=...)``).

The tiled order only permutes the rows at a rebuild: every particle (by id) sees the same partners, so its
force sums are those of the row-major order to float32 rounding (the terms are added in another order). The
window adds the terms for rows near the block's own into shared memory and those to the records at the
block's end: on the CPU (serial threads, no window) the run is the packed run bit for bit; on CUDA the
sums agree to float32 rounding and each run's energy balance closes.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from tests.verification.energy_books import assert_balance_closes
from tests.verification.helpers import silo_2d
from warpdem.engine import LinearContact, SceneError, Simulation
from warpdem.engine.kernels import cell_index


@wp.kernel
def _keys(dims: wp.vec3i, tile: wp.vec3i, out: wp.array3d(dtype=wp.int32)):
    x, y, z = wp.tid()
    out[x, y, z] = cell_index(wp.vec3i(x, y, z), dims, tile)


def _cell_keys(device: str, dims: tuple[int, int, int], tile: tuple[int, int, int]) -> np.ndarray:
    out = wp.zeros(dims, dtype=wp.int32, device=device)
    wp.launch(_keys, dim=dims, inputs=[wp.vec3i(*dims), wp.vec3i(*tile), out], device=device)
    return out.numpy()


@pytest.mark.parametrize(
    "dims, tile",
    [((37, 23, 1), (16, 23, 0)), ((37, 23, 1), (5, 23, 0)), ((13, 11, 7), (4, 4, 0)), ((5, 6, 5), (8, 8, 0)),
     ((9, 4, 3), (0, 0, 0))],
)
def test_cell_index_is_a_bijection_with_near_rows(device, dims, tile):
    """Every grid's keys are a permutation of 0 .. n_cells - 1 (the sort and cell_bounds rely on it), tile 0 is
    row-major, and inside a tile the cell above lies exactly the tile's width further on (3D: the cell behind,
    width x height): the locality the window needs."""
    k = _cell_keys(device, dims, tile)
    n_cells = int(np.prod(dims))
    np.testing.assert_array_equal(np.sort(k.ravel()), np.arange(n_cells))
    x, y, z = np.meshgrid(*[np.arange(d) for d in dims], indexing="ij")
    if tile[0] == 0:
        np.testing.assert_array_equal(k, x + dims[0] * (y + dims[1] * z))
        return
    sx, sy = tile[0], tile[1]
    wx = np.minimum(sx, dims[0] - (x // sx) * sx)  # the width of each cell's tile
    wy = np.minimum(sy, dims[1] - (y // sy) * sy)
    same = (y + 1 < dims[1]) & ((y + 1) // sy == y // sy)
    np.testing.assert_array_equal((np.roll(k, -1, axis=1) - k)[same], wx[same])
    if dims[2] > 1:
        deep = z + 1 < dims[2]
        np.testing.assert_array_equal((np.roll(k, -1, axis=2) - k)[deep], (wx * wy)[deep])


def _first_sums(sim: Simulation) -> dict[str, np.ndarray]:
    order = np.argsort(sim.ids())
    return {name: getattr(sim, name).numpy()[: sim.n][order] for name in ("f", "tq", "fd", "fdt")}


def _assert_close_sums(a: dict, b: dict) -> None:
    """Sums of ~12 float32 contact terms in another order: within 1e-5 of the largest (rounding ~1e-6); a
    lost or misplaced term is off by a contact force."""
    for name, fa in a.items():
        scale = float(np.abs(fa).max())
        assert scale > 0.0, name  # (the packing touches)
        np.testing.assert_allclose(b[name], fa, rtol=0.0, atol=1e-5 * scale, err_msg=name)


@pytest.mark.parametrize("dim, n, tile", [(2, 4000, 16), (3, 2000, 4)])
def test_tiled_order_gives_the_same_forces(device, monkeypatch, dim, n, tile):
    """The bench packing sorted row-major and in tiles: the same pair count, the same first force sums per
    particle to rounding, and more of the partners within a few rows of their owner's."""
    from warpdem.bench import build

    sims = []
    for t in (0, tile):
        monkeypatch.setenv("WARPDEM_CELL_TILE", str(t))
        sims.append(build(dim, n, device, "float32", force_pass="scatter"))
    a, b = sims
    assert (a.cell_tile, b.cell_tile) == (0, tile) and b.n_pairs == a.n_pairs
    _assert_close_sums(_first_sums(a), _first_sums(b))

    def near(sim):  # the share of the pairs whose partner lies within 64 rows of the owner's
        pj = sim.pj.numpy()[: sim.n_pairs]
        rows = np.repeat(np.arange(sim.n), np.diff(sim.pair_start.numpy()[: sim.n + 1]))
        return float(np.mean(np.abs(pj - rows) < 64))

    # the point of the order: more partners near (2D 4000, 16 to a tile: 0.97 against 0.61; 3D 2000, 4 x 4:
    # 0.78 against 0.63)
    assert near(b) > near(a) + 0.1


@pytest.mark.parametrize("dim, n, tile, halo", [(2, 4000, 16, 32), (2, 4000, 16, 1), (3, 2000, 4, 64)])
def test_window_gives_the_packed_sums(device, monkeypatch, dim, n, tile, halo):
    """The packed records with and without the window (16 and 8 blocks of 256 rows; halo 1 sends most partner
    terms past the window, to the direct reductions): the first force pass's sums, then 300 steps with a
    rebuild every 10: bit for bit on the CPU, each run's energy balance on CUDA."""
    from warpdem.bench import build

    monkeypatch.setenv("WARPDEM_CELL_TILE", str(tile))
    monkeypatch.setenv("WARPDEM_PACKED_ACC", "1")
    sims = []
    for h in (0, halo):
        monkeypatch.setenv("WARPDEM_ACC_WINDOW", str(h))
        sims.append(build(dim, n, device, "float32", force_pass="scatter", rebuild_every=10))
    a, b = sims
    assert a.packed_acc and b.packed_acc and (a.features.acc_window, b.features.acc_window) == (0, halo)
    sa, sb = _first_sums(a), _first_sums(b)
    if device == "cpu":
        for name in sa:
            np.testing.assert_array_equal(sb[name], sa[name], err_msg=name)
    else:
        _assert_close_sums(sa, sb)
    runs = []
    for sim in sims:
        samples = [sim.diagnostics()]
        for _ in range(3):
            sim.advance(100, store=True)
            samples.append(sim.diagnostics())
        order = np.argsort(sim.ids())
        runs.append((sim.positions()[order], sim.velocities()[order], samples))
    assert samples[-1]["contacts"] > n  # (the packing touches throughout)
    if device == "cpu":
        np.testing.assert_array_equal(runs[1][0], runs[0][0])
        np.testing.assert_array_equal(runs[1][1], runs[0][1])
        assert runs[1][2] == runs[0][2]
    else:
        assert_balance_closes(runs[0][2])
        assert_balance_closes(runs[1][2])


def test_window_drains_the_silo(device):
    """The change-33 silo (walls, a gauge, removals, friction history) draining with the tiled order and the
    window against the packed records without it: the same run bit for bit on the CPU; on CUDA the same
    discharge to its spread and each run's energy balance closes (tolerance as in test_packed_acc)."""
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    out = []
    for halo in (0, 16):
        sc, x, v, gauge = silo_2d(law, nx=10, ny=6, slot_half=3.0, gate_open_at=1.0e-3)
        sim = Simulation(sc, x, v, device=device, dt_fraction=0.2, gauge=gauge, packed_acc=True, cell_tile=2,
                         acc_window=halo)
        samples = [sim.diagnostics()]
        for _ in range(3):
            sim.advance(1000, store=True)
            samples.append(sim.diagnostics())
        order = np.argsort(sim.ids())
        out.append((sim.positions()[order], sim.removed_count, samples))
    (xa, ra, sa), (xb, rb, sb) = out
    assert ra >= 5  # (the silo drains)
    if device == "cpu":
        np.testing.assert_array_equal(xb, xa)
        assert rb == ra and sb == sa
    else:
        assert abs(rb - ra) <= max(2, 0.2 * ra)
        assert_balance_closes(sa, tol=0.03)
        assert_balance_closes(sb, tol=0.03)


@pytest.mark.parametrize("key, value", [("cell_tile", -1), ("cell_tile", 2.5), ("acc_window", 513),
                                        ("acc_window", True)])
def test_bad_order_and_window_are_refused(key, value):
    sc, x, v, _ = silo_2d(LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4))
    with pytest.raises(SceneError, match=key):
        Simulation(sc, x, v, device="cpu", **{key: value})
