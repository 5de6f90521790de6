"""Issue 8, session 14: deferred-sync blocks with one block queued on the device ahead of the host's
read (``Simulation(queue_blocks=True)``, the CUDA default) are the blocks read one at a time.

A queued block starts where the one before it is planned to end: the device's step counter
carries on, and when the block before stopped for a neighbour rebuild (the live count set to 0
on the device) the queued one does nothing. The gauge's crossings are read with both blocks
when due. None of that may change a result: the same steps, rebuilds on the same steps, the same
crossings and removals, bit for bit on the CPU (serial, so any step counted twice, run with a
stale list or lost would change the trajectory). On CUDA the float atomics sum in any order,
so the comparison there runs in deterministic mode."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import Simulation, assert_same_silo_run, check_device_default, silo_2d
from warpdem.engine import LinearContact


def _silo(device: str, queue: bool, captured: bool, sync_every: int = 16, keep: str = "default",
          defer: bool | None = None, speculate: bool = False, lanes: int = 1, tail: bool = True,
          force_pass: str | None = None) -> Simulation:
    """The change-33 silo: 60 discs through a slot under a gate that opens at 1 ms, a gauge under
    it, friction history; ten of the grains that left are put back in at the top halfway. ``lanes``:
    the pair list's layout (1 CSR, 32 sliced ELL); ``tail``: the deferred rebuild's captured tail;
    ``force_pass``: None for the default (scatter)."""
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, gauge = silo_2d(law, nx=10, ny=6, slot_half=3.0, gate_open_at=1.0e-3)
    sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2, gauge=gauge,
                     sync_every=sync_every, capture_blocks=captured, queue_blocks=queue, defer_rebuild=defer,
                     capture_rebuild=True, capture_tail=tail, speculate_rebuild=speculate, list_lanes=lanes,
                     force_pass=force_pass, deterministic=device != "cpu")
    if keep == "none":  # the crossings read at every read that finds one (the queued block taken too)
        sim._ev_keep = sim._ev_seg - 1
    for _ in range(3):
        sim.advance(500)
    gone = np.concatenate(sim.removed_ids)[:10]
    assert gone.size == 10, "the slot should have let ten grains out by now"
    k = np.arange(10)
    sim.add_particles(np.stack([-0.008 + 0.004 * (k % 5), 0.030 + 0.004 * (k // 5)], 1), np.full(10, 1e-3), gone)
    for _ in range(3):
        sim.advance(500, store=True)
    return sim


def _assert_same(a: Simulation, b: Simulation) -> None:
    assert_same_silo_run(a, b, 3000)
    assert b.diagnostics() == a.diagnostics()


@pytest.mark.parametrize("captured", [False, True])
@pytest.mark.parametrize("sync_every", [2, 4])
def test_queued_blocks_are_the_blocks_read_one_at_a_time(device, captured, sync_every):
    """Blocks of 2 and 4 steps against the silo's rebuild intervals of ~5-9 steps (619 rebuilds in
    3000 steps): ~1000 and ~400 blocks queued behind one that ends before the predicted rebuild
    (blocks of 16 end at it and have none queued behind)."""
    a = _silo(device, queue=False, captured=captured, sync_every=sync_every)
    b = _silo(device, queue=True, captured=captured, sync_every=sync_every)
    assert a.queued_blocks == 0 < b.queued_blocks
    _assert_same(a, b)


def test_queued_blocks_read_the_crossings_of_both(device):
    """Crossings read at every read that finds one: each time the queued block is waited for and
    taken with the one before, so that nothing adds to the counts the drain resets."""
    a = _silo(device, queue=False, captured=True, sync_every=4, keep="none")
    b = _silo(device, queue=True, captured=True, sync_every=4, keep="none")
    assert b.queued_blocks > 0 and len(b._events_pid) > 10, (b.queued_blocks, len(b._events_pid))
    _assert_same(a, b)


def test_a_block_queued_behind_a_stop_does_nothing(device, monkeypatch):
    """Queue behind every block (the prediction bypassed): the blocks queued behind one that stopped
    for a rebuild run on the device and take no step (tick_stop counts none while the live count is
    0), so the run is still the one read block by block, with steps launched for nothing."""
    a = _silo(device, queue=False, captured=True, sync_every=8)
    monkeypatch.setattr(Simulation, "_queue_behind", lambda self, sched: True)
    b = _silo(device, queue=True, captured=True, sync_every=8)
    launched = b.launched["integrate"] - a.launched["integrate"]
    assert launched >= 8 * 20, launched  # (at least one block of 8 for nothing at most rebuilds)
    _assert_same(a, b)


@pytest.mark.parametrize("sync_every", [16, 64])
def test_queued_blocks_launch_nothing_for_nothing_when_the_prediction_holds(device, sync_every):
    """On a packing at rest with a rebuild forced every 20 steps the prediction is exact: no block is
    queued behind one that ends at the predicted rebuild, so no step is launched for nothing; with
    blocks of 16 the first of the two between rebuilds ends before the prediction and gets the
    second queued behind it."""
    from warpdem.bench import build

    sim = build(2, 400, device, "float32", sync_every=sync_every, rebuild_every=20)
    sim.queue_blocks = True
    sim.advance(100)
    launched, steps, queued = sim.launched["integrate"], sim.step_count, sim.queued_blocks
    sim.advance(400)
    empty = (sim.launched["integrate"] - launched) - (sim.step_count - steps)
    assert sim.step_count - steps == 400 and empty == 0, empty
    assert sim.rebuild_count >= 25
    if sync_every == 16:
        assert sim.queued_blocks - queued == 400 // 20, sim.queued_blocks - queued


@pytest.mark.parametrize("sync_every", [4, 16])
def test_deferred_rebuilds_are_the_rebuilds_read_at_once(device, sync_every):
    """``defer_rebuild``: the rebuild launched whole and its status read with the next block's (the
    removed rows booked then, at the rebuild's step) is the rebuild read at its own sync."""
    a = _silo(device, queue=True, captured=True, sync_every=sync_every, defer=False)
    b = _silo(device, queue=True, captured=True, sync_every=sync_every, defer=True)
    assert b.defer_rebuild and not a.defer_rebuild
    # the rebuild's tail (guard, fills, force pass) as a captured graph: one per buffer set, a few more
    # while the lists grow; one per rebuild would mean a key that changes every time
    assert 1 <= len(b._tail_graphs) <= b.TAIL_GRAPHS and b.graph_captures <= 40 < b.rebuild_count
    _assert_same(a, b)


def test_deferred_rebuild_grows_an_outgrown_list(device, monkeypatch):
    """Lists sized to their total exactly (no headroom): every rebuild with more pairs or wall
    contacts than the last outgrows its arrays. Deferred, ``guard_lists`` stops the device there (the
    fill passes write nothing, the live count on the device is 0), the host grows, fills again and
    runs the step's force pass again: the same run as growing at the rebuild's own sync."""
    monkeypatch.setattr(Simulation, "LIST_HEADROOM", 1.0)
    monkeypatch.setattr(Simulation, "LIST_PAD", 0)
    a = _silo(device, queue=True, captured=True, sync_every=8, defer=False)
    b = _silo(device, queue=True, captured=True, sync_every=8, defer=True)
    assert b.list_regrows >= 5, b.list_regrows
    _assert_same(a, b)


@pytest.mark.parametrize("lanes", [1, 32])
@pytest.mark.parametrize("outgrown", [False, True])
@pytest.mark.parametrize("sync_every", [8, 16])
def test_speculative_rebuilds_are_the_deferred_rebuilds(device, monkeypatch, sync_every, outgrown, lanes):
    """``speculate_rebuild`` (session 27): the deferred rebuild queued under the rebuild flag behind a
    block that ends at the predicted rebuild, before the host reads that block, is the rebuild the
    host launches after reading it: the same run bit for bit (deterministic mode), with the lists
    also outgrowing their arrays (``guard_lists`` stops the device, the host grows and fills again), on a
    CSR and on a sliced list (``lanes`` 32, the 3D default on CUDA: change 73)."""
    if device == "cpu":
        pytest.skip("speculation needs captured graphs (CUDA); on the CPU it is off whatever is asked")
    if outgrown:
        monkeypatch.setattr(Simulation, "LIST_HEADROOM", 1.0)
        monkeypatch.setattr(Simulation, "LIST_PAD", 0)
    a = _silo(device, queue=True, captured=True, sync_every=sync_every, defer=True, lanes=lanes)
    b = _silo(device, queue=True, captured=True, sync_every=sync_every, defer=True, speculate=True, lanes=lanes)
    assert b.speculate_rebuild and not a.speculate_rebuild
    # (most rebuilds come where predicted: the silo's intervals are ~5-9 steps)
    assert b.speculated_rebuilds > b.rebuild_count // 4, (b.speculated_rebuilds, b.rebuild_count)
    assert len(b._spec_graphs) <= b.REBUILD_GRAPHS
    if outgrown:
        assert b.list_regrows >= 5, b.list_regrows
    _assert_same(a, b)


@pytest.mark.parametrize("force_pass", ["scatter", "full"])
@pytest.mark.parametrize("outgrown", [False, True])
def test_sliced_list_rebuilds_with_the_captured_tail_are_the_rebuilds_without(device, monkeypatch, outgrown,
                                                                              force_pass):
    """The captured tail on a sliced ELL list (``list_lanes`` 32, change 73): its fill passes, captured
    over the capacity, look the old list up in rows up to the capacity, so its free rows must count no
    pairs (the removed rows and those the ten grains put back in take). The same run bit for bit as
    the fills launched over the live count, lists outgrowing their arrays too, with the half list (scatter
    pass) and the full list (full pass: each row's owned slots first, ``pair_ocnt``)."""
    if outgrown:
        monkeypatch.setattr(Simulation, "LIST_HEADROOM", 1.0)
        monkeypatch.setattr(Simulation, "LIST_PAD", 0)
    a = _silo(device, queue=True, captured=True, sync_every=8, defer=True, lanes=32, tail=False, force_pass=force_pass)
    b = _silo(device, queue=True, captured=True, sync_every=8, defer=True, lanes=32, force_pass=force_pass)
    assert b.capture_tail and not a.capture_tail and b.list_lanes == a.list_lanes == 32
    assert b.force_pass == a.force_pass == force_pass
    assert 1 <= len(b._tail_graphs) <= b.TAIL_GRAPHS
    if outgrown:
        assert b.list_regrows >= 5, b.list_regrows
    _assert_same(a, b)
    # (the lookup's bound: free rows count no pairs once a list over the capacity is built, whatever they
    # held; the grains here leave in free fall, with none, so counts are put there for the check)
    cap, n, rebuilds = b.x.shape[0], b.n, b.rebuild_count
    assert cap - n >= 10, (n, cap)
    for cnt in (b.pair_cnt, b.old_pair_cnt):
        c = cnt.numpy()
        c[n:cap] = 7
        cnt.assign(c)
    b.advance(200)
    assert b.rebuild_count >= rebuilds + 2  # (both buffers of the counts filled again)
    n = b.n
    np.testing.assert_array_equal(b.pair_cnt.numpy()[n:cap], 0)
    np.testing.assert_array_equal(b.old_pair_cnt.numpy()[n:cap], 0)


@pytest.mark.parametrize("outgrown", [False, True])
def test_lists_scanned_by_tiles_are_the_lists_scanned_by_cub(device, monkeypatch, outgrown):
    """The speculative rebuild's list scans (``warpdem.engine.scan``, change 71: a conditional body may not
    allocate CUB's storage) give the rebuilds of ``wp.utils.array_scan``: the silo run with every list
    scan done by tiles is the same run bit for bit, lists outgrowing their arrays too (on every device:
    on the CPU this is the scan's only check inside a rebuild)."""
    from warpdem.engine import scan

    if outgrown:
        monkeypatch.setattr(Simulation, "LIST_HEADROOM", 1.0)
        monkeypatch.setattr(Simulation, "LIST_PAD", 0)
    a = _silo(device, queue=True, captured=True, sync_every=8, defer=True)
    calls = []

    def tile_scan(self, counts, starts):
        if not scan.enough(counts.shape[0], self._scan_sums):
            assert not self._capturing, "the scratch must be made before a capture"
            self._scan_sums = scan.scratch(counts.shape[0], self._scan_sums, self.device)
        scan.exclusive_scan(counts, starts, self._scan_sums, self.device)
        calls.append(counts.shape[0])

    monkeypatch.setattr(Simulation, "_exclusive_scan", tile_scan)
    b = _silo(device, queue=True, captured=True, sync_every=8, defer=True)
    # (each rebuild scans by tiles: launched eagerly, captured into the rebuild graphs, or replayed from them)
    assert len(calls) >= 2 and b.rebuild_captures >= 1, (len(calls), b.rebuild_captures)
    if outgrown:
        assert b.list_regrows >= 5, b.list_regrows
    _assert_same(a, b)


def test_speculation_is_off_without_captured_graphs(device, monkeypatch):
    """On the CPU (no graphs), or without the captured tail, ``speculate_rebuild=True`` is off; by default it
    is on where it applies, and env ``WARPDEM_SPECULATE_REBUILD=0`` turns it off."""
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, _ = silo_2d(law, nx=4, ny=2, slot_half=3.0, gate_open_at=1.0e-3)
    on = dict(sync_every=16, queue_blocks=True, capture_rebuild=True, capture_blocks=True)
    assert Simulation(sc, x, v, device=device, speculate_rebuild=True, **on).speculate_rebuild == (device != "cpu")
    assert not Simulation(sc, x, v, device=device, speculate_rebuild=True, capture_tail=False, **on).speculate_rebuild
    # (the default: on where it applies, session 28; env WARPDEM_SPECULATE_REBUILD=0 turns it off)
    assert Simulation(sc, x, v, device=device, **on).speculate_rebuild == (device != "cpu")
    monkeypatch.setenv("WARPDEM_SPECULATE_REBUILD", "0")
    assert not Simulation(sc, x, v, device=device, **on).speculate_rebuild


@pytest.mark.parametrize("rows", [None, 0])
def test_deferred_rebuild_packs_the_removed_rows_on_the_device(device, monkeypatch, rows):
    """The rows a deferred rebuild removed come back in its one read-back table (``pack_rebuild``:
    status, guard and up to REMOVED_ROWS_DEV removed rows), so booking them costs no second read
    and sync; with no room for them (``rows`` = 0) the host packs them after the read
    (``pack_removed``). Either way: the rebuild read at once."""
    launched = []
    launch = Simulation._launch

    def spy(self, name, *args, **kw):
        launched.append(name)
        return launch(self, name, *args, **kw)

    monkeypatch.setattr(Simulation, "_launch", spy)
    if rows is not None:
        monkeypatch.setattr(Simulation, "REMOVED_ROWS_DEV", rows)
    a = _silo(device, queue=True, captured=True, sync_every=8, defer=False)
    n_sync = launched.count("pack_removed")
    launched.clear()
    b = _silo(device, queue=True, captured=True, sync_every=8, defer=True)
    assert n_sync >= 5  # (the synced rebuilds pack their removed rows: the comparison compares removals)
    if rows is None:
        # (a rebuild that is not deferred, as the one after add_particles, still packs after its sync)
        assert launched.count("pack_removed") <= n_sync // 4 and b._rb_table.shape[0] == 1 + b.REMOVED_ROWS_DEV
    else:
        assert launched.count("pack_removed") == n_sync
    _assert_same(a, b)


def test_deferred_rebuild_reports_a_non_finite_particle(device, tmp_path):
    """A NaN put into a live row is found by the deferred rebuild's finite check: ``guard_lists``
    stops the device at that rebuild, and the host names the particle and the rebuild's step (the last
    good state goes to ``state_dir``, not the working directory)."""
    from warpdem.engine import SimulationError

    sim = _silo(device, queue=True, captured=True, sync_every=8, defer=True)
    sim.state_dir = tmp_path
    row = 3
    pid = int(sim.ids()[row])
    x = sim.x.numpy()
    x[row] = np.nan
    sim.x.assign(x)
    sim._flags.fill_(1)  # (the next step rebuilds)
    with pytest.raises(SimulationError, match=rf"non-finite position or velocity of particle id {pid} at step 3001 "):
        sim.advance(40)
    assert sim.step_count == 3001


def test_capture_tail_follows_the_deferred_captured_rebuild(device, monkeypatch):
    """The captured tail (change 40) is on wherever the rebuild is deferred and captured on a CSR list
    (the default on CUDA since it ran there, session 15) and on a sliced list (change 73; on CUDA since it
    ran there, session 31), off elsewhere; env WARPDEM_CAPTURE_TAIL=0 turns it off."""
    monkeypatch.delenv("WARPDEM_CAPTURE_TAIL", raising=False)
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, gauge = silo_2d(law)
    on = dict(queue_blocks=True, defer_rebuild=True, capture_rebuild=True)
    assert Simulation(sc, x, v, device=device, **on).capture_tail
    assert Simulation(sc, x, v, device=device, list_lanes=32, **on).capture_tail
    assert Simulation(sc, x, v, device=device, list_lanes=32, capture_tail=True, **on).capture_tail
    assert not Simulation(sc, x, v, device=device, capture_tail=False, **on).capture_tail
    assert not Simulation(sc, x, v, device=device, queue_blocks=True, defer_rebuild=False,
                          capture_rebuild=True).capture_tail
    assert not Simulation(sc, x, v, device=device, queue_blocks=True, defer_rebuild=True,
                          capture_rebuild=False).capture_tail
    monkeypatch.setenv("WARPDEM_CAPTURE_TAIL", "0")
    assert not Simulation(sc, x, v, device=device, **on).capture_tail
    assert not Simulation(sc, x, v, device=device, list_lanes=32, **on).capture_tail


def test_queue_blocks_default_follows_the_device(device, monkeypatch):
    sc, x, v = check_device_default(monkeypatch, device, "queue_blocks", "WARPDEM_QUEUE_BLOCKS")
    assert not Simulation(sc, x, v, device=device, graphs=True, queue_blocks=True).queue_blocks


def test_block_dim_is_warps_unless_asked(device, monkeypatch):
    """Threads per block of the CUDA launches: Warp's 256 (nothing passed), or WARPDEM_BLOCK_DIM for a
    measurement, passed to the CUDA launches only; a value the launches cannot take is refused by name.
    The same run either way (the CPU ignores it; on CUDA the block size changes no arithmetic)."""
    from warpdem.engine.simulation import SimulationError

    monkeypatch.delenv("WARPDEM_BLOCK_DIM", raising=False)
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, gauge = silo_2d(law)
    a = Simulation(sc, x, v, device=device, precision="float64", deterministic=device != "cpu")
    assert a.block_dim == 256 and a._bd == {}
    monkeypatch.setenv("WARPDEM_BLOCK_DIM", "64")
    b = Simulation(sc, x, v, device=device, precision="float64", deterministic=device != "cpu")
    assert b.block_dim == 64 and b._bd == ({} if device == "cpu" else {"block_dim": 64})
    for sim in (a, b):
        sim.advance(300)
    np.testing.assert_array_equal(a.positions(), b.positions())
    monkeypatch.setenv("WARPDEM_BLOCK_DIM", "100")
    with pytest.raises(SimulationError, match="WARPDEM_BLOCK_DIM = '100'"):
        Simulation(sc, x, v, device=device)
