"""Captured step blocks (``Simulation(graphs=True)``) against stepping one by one.

A block is the same launches in the same order, so on CPU (serial, deterministic) the two
schedules must agree bit for bit through everything a hopper run does: neighbour rebuilds
triggered on the device, a gate that opens at a scheduled time inside what would be a block,
gauge crossings stamped with their step, and particles removed when they leave the domain.
On CUDA float atomics sum in any order, so there the trajectories agree to rounding growth
only; the books (crossings, removals) are compared with a tolerance there.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import silo_2d
from warpdem.engine import LinearContact, Simulation
from warpdem.engine.scene import SceneError

R = 1.0e-3
DT = 1.0e-5


def _silo(device: str, graphs: bool, block: int, sync_every: int = 1, rebuild_every: int = 0,
          capture_blocks: bool = False) -> Simulation:
    """60 discs dropped into a 2D silo with a 5 d slot under a gate that opens at 2 ms (deferred
    blocks launched step by step unless ``capture_blocks``)."""
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    scene, pos, vel, gauge = silo_2d(law)
    return Simulation(
        scene, pos, vel, device=device, dt=DT, gauge=gauge, graphs=graphs, graph_block=block, sync_every=sync_every,
        rebuild_every=rebuild_every, capture_blocks=capture_blocks,
    )


def _ticks(sim: Simulation) -> int:
    """Deferred-sync steps ticked on the device: by ``tick_stop`` launches, or by the force pass itself
    (the fused tick, change 74)."""
    return sim.launched["tick_stop"] + sim.launched["tick_fused"]


def _trace(sim: Simulation) -> dict:
    for _ in range(6):
        sim.advance(1000, store=True)
        sim.diagnostics()
    order = np.argsort(sim.ids())
    pid, t = sim.crossings()
    return {
        "x": sim.positions()[order],
        "v": sim.velocities()[order],
        "ids": sim.ids()[order],
        "crossed": (pid, t),
        "removed": sim.removed_count,
        "rebuilds": sim.rebuild_count,
        "steps": sim.step_count,
        "energy": sim.diagnostics()["energy_total_J"],
    }


def _assert_same_run(device: str, eager: dict, other: dict) -> None:
    """The same 6000 steps: bit-identical on CPU (serial execution); on CUDA atomics sum in any
    order and a granular flow amplifies rounding, so the books are compared loosely."""
    assert eager["steps"] == other["steps"] == 6000
    if device == "cpu":
        assert other["rebuilds"] == eager["rebuilds"]
        assert other["removed"] == eager["removed"]
        for key in ("ids", "x", "v"):
            np.testing.assert_array_equal(other[key], eager[key])
        np.testing.assert_array_equal(other["crossed"][0], eager["crossed"][0])
        np.testing.assert_array_equal(other["crossed"][1], eager["crossed"][1])
        assert other["energy"] == eager["energy"]
    else:
        assert abs(other["removed"] - eager["removed"]) <= max(2, 0.2 * eager["removed"])
        assert abs(other["energy"] - eager["energy"]) <= 1e-3 * abs(eager["energy"]) + 1e-12


@pytest.mark.parametrize("block", [7, 32])
def test_blocks_equal_single_steps(device, block):
    eager = _trace(_silo(device, graphs=False, block=block))
    sim = _silo(device, graphs=True, block=block)
    graph = _trace(sim)
    assert sim.graph_captures >= 1, "no block was captured: the test would not test blocks"
    # the captured launches cover the capacity and read the live count on the device: grains leaving
    # (a new count at most rebuilds) need no new capture; two buffer parities (and a regrown list) do
    # (measured: 6 captures for block 32 with 9 removals in 119 rebuilds; 24 when the count was baked in)
    assert sim.graph_captures <= 8, sim.graph_captures
    # the scene does what it should: the gate opened, grains crossed the gauge and left the domain
    assert len(eager["crossed"][0]) >= 5 and eager["removed"] >= 5, (len(eager["crossed"][0]), eager["removed"])
    _assert_same_run(device, eager, graph)


@pytest.mark.parametrize("captured", [False, True])
@pytest.mark.parametrize("sync_every", [7, 32])
def test_deferred_sync_blocks_equal_single_steps(device, sync_every, captured):
    """Blocks of steps launched without a host sync between them (``sync_every``): the step
    that needs a rebuild zeroes the live count on the device, so its force pass and the rest
    of the block do nothing until the host has rebuilt. The same launches in the same order
    as one by one: bit-identical on CPU (a force pass run with the stale list, or a step
    counted twice, would change the trajectory), books within rounding growth on CUDA. ``captured``:
    the blocks as captured graphs of 2^k steps (change 34), the same launches."""
    eager = _trace(_silo(device, graphs=False, block=32))
    sim = _silo(device, graphs=False, block=32, sync_every=sync_every, capture_blocks=captured)
    deferred = _trace(sim)
    assert _ticks(sim) >= 1000, "no deferred block ran: the test would not test them"
    assert (sim.graph_captures > 0) == captured
    assert len(eager["crossed"][0]) >= 5 and eager["removed"] >= 5, (len(eager["crossed"][0]), eager["removed"])
    _assert_same_run(device, eager, deferred)


@pytest.mark.parametrize("force_pass", ["scatter", "full"])
@pytest.mark.parametrize("rebuild_every", [0, 20])
def test_fused_tick_is_the_tick_stop_launch(device, monkeypatch, rebuild_every, force_pass):
    """The fused tick (change 74): the force pass counts a deferred-sync step and stops the block where
    integrate flagged a rebuild (a rebuild forced every 20 steps flagged by integrate's row 0), with no
    ``tick_stop`` launch. The same run as with the launch (env WARPDEM_FUSED_TICK=0), bit for bit on the
    CPU, with the same rebuilds on the same steps; blocks of 7 steps, captured (the CPU records them too)."""
    def run(fused: bool):
        monkeypatch.setenv("WARPDEM_FUSED_TICK", "1" if fused else "0")
        law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
        scene, pos, vel, gauge = silo_2d(law)
        sim = Simulation(scene, pos, vel, device=device, dt=DT, gauge=gauge, sync_every=7, rebuild_every=rebuild_every,
                         capture_blocks=True, force_pass=force_pass, deterministic=device != "cpu")
        assert sim._fuse_tick == fused
        return sim, _trace(sim)

    a, fused = run(True)
    b, launched = run(False)
    assert a.launched["tick_stop"] == 0 and a.launched["tick_fused"] >= 5000, a.launched["tick_fused"]
    assert b.launched["tick_fused"] == 0 and b.launched["tick_stop"] >= 5000, b.launched["tick_stop"]
    assert a.launched["integrate"] == b.launched["integrate"]
    if rebuild_every:
        assert a.rebuild_count >= 6000 // 20
    assert fused["rebuilds"] == launched["rebuilds"] and fused["steps"] == launched["steps"] == 6000
    assert fused["removed"] == launched["removed"] >= 5
    for key in ("ids", "x", "v"):
        np.testing.assert_array_equal(fused[key], launched[key], err_msg=key)
    for u, w in zip(fused["crossed"], launched["crossed"], strict=True):
        np.testing.assert_array_equal(u, w)
    assert fused["energy"] == launched["energy"]


def test_fused_tick_default(device, monkeypatch):
    """The fused tick is on by default on every device (tested bit for bit above on the CPU; on CUDA since it
    ran there, session 31); env WARPDEM_FUSED_TICK=0 turns it off; never with the CPU threads or the passes
    that launch more than one force kernel."""
    monkeypatch.delenv("WARPDEM_FUSED_TICK", raising=False)
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    scene, pos, vel, gauge = silo_2d(law)
    assert Simulation(scene, pos, vel, device=device, dt=DT)._fuse_tick
    assert not Simulation(scene, pos, vel, device=device, dt=DT, force_pass="records")._fuse_tick
    if device == "cpu":
        assert not Simulation(scene, pos, vel, device=device, dt=DT, cpu_threads=2)._fuse_tick
    monkeypatch.setenv("WARPDEM_FUSED_TICK", "1")
    assert Simulation(scene, pos, vel, device=device, dt=DT)._fuse_tick
    monkeypatch.setenv("WARPDEM_FUSED_TICK", "0")
    assert not Simulation(scene, pos, vel, device=device, dt=DT)._fuse_tick


@pytest.mark.parametrize("keep", ["default", "none"])
def test_deferred_blocks_read_the_gauge_events_when_due(device, keep):
    """In deferred-sync blocks the gauge's crossings stay on the device until a segment has at
    most ``_ev_keep`` free slots (default n: one more crossing per row fits before the next read;
    ``Simulation._alloc_events``). Read at the end of every advance (6 here) by default, at every
    block read with crossings when no slot is kept free: the same crossings in the same order as
    one by one, which reads them at every rebuild."""
    eager = _trace(_silo(device, graphs=False, block=32))
    sim = _silo(device, graphs=False, block=32, sync_every=7)
    if keep == "none":
        sim._ev_keep = sim._ev_seg - 1  # (a segment with one crossing is read)
    other = _trace(sim)
    chunks = len(sim._events_pid)  # one per read that found crossings
    assert chunks <= 6 if keep == "default" else chunks > 6, chunks
    _assert_same_run(device, eager, other)


@pytest.mark.parametrize("schedule", ["deferred", "graphs"])
def test_forced_rebuilds_fall_on_the_same_steps_in_blocks(device, schedule):
    """``rebuild_every`` forces a rebuild at every K-th step on top of the displacement test; in a
    block the test runs on the device (``tick``/``tick_stop``), so a block stops there as it does
    for a tripped displacement test. Where the rebuilds fall sets the list order and so the
    rounding: one by one and in blocks the same run, bit for bit on CPU. K = 23 is prime against
    the blocks of 7 and 32, so the forced steps fall everywhere in a block."""
    eager_sim = _silo(device, graphs=False, block=32, rebuild_every=23)
    eager = _trace(eager_sim)
    free = _trace(_silo(device, graphs=False, block=32))
    # 6000 // 23 = 260 forced rebuilds, and the displacement test's own, some on the same steps
    assert eager["rebuilds"] >= 6000 // 23 > free["rebuilds"], (eager["rebuilds"], free["rebuilds"])
    if schedule == "deferred":
        sim = _silo(device, graphs=False, block=32, sync_every=7, rebuild_every=23)
    else:
        sim = _silo(device, graphs=True, block=32, rebuild_every=23)
    other = _trace(sim)
    assert (_ticks(sim) if schedule == "deferred" else sim.launched["tick"]) >= 100, "no block ran"
    _assert_same_run(device, eager, other)


@pytest.mark.parametrize("sync_every", [1, 16])
def test_forced_rebuilds_count_on_a_packing_at_rest(device, sync_every):
    """On a packing at rest the displacement test never trips: the rebuilds are exactly the
    forced ones, one per K steps, however the steps are grouped into blocks."""
    from warpdem.bench import build

    sim = build(2, 400, device, "float32", sync_every=sync_every, rebuild_every=20)
    still = build(2, 400, device, "float32", sync_every=sync_every)
    r0, s0 = sim.rebuild_count, still.rebuild_count
    for _ in range(3):
        sim.advance(100, store=True)  # a stored step at the end of each 100, as the bench does
        still.advance(100, store=True)
    assert still.rebuild_count - s0 == 0  # (else the count below would not be the forced one alone)
    assert sim.rebuild_count - r0 == 300 // 20


def test_deferred_blocks_end_at_the_predicted_rebuild(device):
    """A deferred-sync block ends where the next rebuild is predicted (the last one plus the
    median of the last intervals, ``Simulation._block_limit``), so few steps are launched after
    the one that trips the flag. On a packing at rest with a rebuild forced every 20 steps the
    intervals are exact: once three are known no step is launched for nothing (blocks of 16
    without the prediction launch 12 empty steps at every other rebuild: 16 - 20 mod 16)."""
    from warpdem.bench import build

    sim = build(2, 400, device, "float32", sync_every=16, rebuild_every=20)
    sim.advance(100)  # (the marks of the last rebuilds fill: 5 forced rebuilds)
    launched, ticks, steps = sim.launched["integrate"], _ticks(sim), sim.step_count
    sim.advance(400)
    empty = (sim.launched["integrate"] - launched) - (sim.step_count - steps)
    assert sim.step_count - steps == 400 and empty == 0, empty
    # every step in a block but the advance's last, taken one by one (it removes what left the domain: change 80)
    assert _ticks(sim) - ticks == 399


def test_rebuild_every_refused_when_bad():
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    scene, pos, vel, gauge = silo_2d(law)
    for bad in (-1, 2.5, True, "20"):
        with pytest.raises(SceneError, match="rebuild_every must be an integer >= 0"):
            Simulation(scene, pos, vel, dt=DT, rebuild_every=bad)


def test_sync_every_refused_when_bad():
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    scene, pos, vel, gauge = silo_2d(law)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(SceneError, match="sync_every must be an integer >= 1"):
            Simulation(scene, pos, vel, dt=DT, sync_every=bad)


def test_block_stops_at_scheduled_opening():
    """A block never runs past a wall opening: from step s0, the K steps a block may take
    all start before open_at (s dt < open_at for s in s0+1 .. s0+K-1) and step s0+K is due,
    so the opening happens at the start of that step, as when stepping one by one."""
    sim = _silo("cpu", graphs=True, block=64)
    open_at = 2.0e-3
    for s0 in (0, 1, 150, 198, 199, 200):
        sim.step_count = s0
        k = sim._steps_to_next_opening()
        assert k >= 1
        assert all(s * DT < open_at for s in range(s0 + 1, s0 + k)), (s0, k)
        assert (s0 + k) * DT >= open_at, (s0, k)
