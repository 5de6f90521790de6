"""Issue 8, change 91: an advance's last step queued as a deferred block's step is, with its output
(``Simulation(queue_output=True)``, the default wherever the rebuild is deferred) is the last step run
one by one.

Queued, the step's force pass stops it on the device where it needs a neighbour rebuild or a particle
left the domain (the advance's last step removes it); the rebuild runs behind it (CUDA: under that flag,
speculated) and, with ``store``, the finite check and the diagnostics' sums behind that, all read back by
one wait. None of that may change a result: the same steps, rebuilds and removals on the same steps, the
same crossings, and the same sums to the bit, on the CPU (serial) and on CUDA in deterministic mode (float
atomics otherwise sum in any order). The sums are a fixed-order reduction, so the queued ones (over the
capacity on CUDA, the rows past the live count zeroed) are compared to the bit with those made again."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import Simulation, assert_same_silo_run, silo_2d
from warpdem.engine import LinearContact, SimulationError

# (the silo's grains hit the floor at up to ~0.13 d of overlap: warned, not a failure here)
pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _silo(device: str, queue_output: bool, sync_every: int = 8, store: bool = True, speculate: bool = True,
          precision: str = "float64"):
    """The change-33 silo (60 discs through a slot under a gate that opens at 1 ms, a gauge under it,
    friction history), advanced in runs of 37 steps so that the last steps fall at every phase of its
    rebuilds (~every 5-9 steps) and of the grains' leaving; ten of those that left are put back at the top
    halfway. Returns the simulation and the diagnostics after every advance (``store``)."""
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, gauge = silo_2d(law, nx=10, ny=6, slot_half=3.0, gate_open_at=1.0e-3)
    sim = Simulation(sc, x, v, device=device, precision=precision, dt_fraction=0.2, gauge=gauge,
                     sync_every=sync_every, capture_blocks=True, queue_blocks=True, defer_rebuild=True,
                     capture_rebuild=True, speculate_rebuild=speculate, queue_output=queue_output,
                     deterministic=device != "cpu")
    diags = []
    for k in range(80):
        sim.advance(37, store=store)
        if store:
            diags.append(sim.diagnostics())
        if k == 40:
            gone = np.concatenate(sim.removed_ids)[:10]
            assert gone.size == 10, "the slot should have let ten grains out by now"
            i = np.arange(10)
            sim.add_particles(np.stack([-0.008 + 0.004 * (i % 5), 0.030 + 0.004 * (i // 5)], 1),
                              np.full(10, 1e-3), gone)
    return sim, diags


def _assert_same(a: Simulation, b: Simulation) -> None:
    assert_same_silo_run(a, b, 80 * 37)


@pytest.mark.parametrize("sync_every", [4, 16])
def test_queued_output_is_the_last_step_one_by_one(device, sync_every):
    """80 store advances: the queued outputs give the diagnostics of the one-by-one last step after every
    advance, to the bit, and the run is the same run. Some last steps stopped for a rebuild (forced by a
    displacement or by a grain that left), some ran through."""
    a, da = _silo(device, queue_output=False, sync_every=sync_every)
    b, db = _silo(device, queue_output=True, sync_every=sync_every)
    assert not a.queue_output and b.queue_output and a.queued_outputs == 0
    assert 5 <= b.queued_stops <= 75, b.queued_stops  # (both kinds of last step were compared)
    # every output that did not stop came back queued; on CUDA those that stopped too (speculated rebuild)
    assert b.queued_outputs >= 80 - b.queued_stops, (b.queued_outputs, b.queued_stops)
    if device != "cpu":
        assert b.queued_outputs >= 78, b.queued_outputs  # (the first rebuilds, before the speculation is seeded)
    assert da == db
    _assert_same(a, b)


def test_queued_last_step_without_store_is_the_last_step_one_by_one(device):
    """The last step of an advance without ``store`` is queued too (no output): the same run."""
    a, _ = _silo(device, queue_output=False, store=False)
    b, _ = _silo(device, queue_output=True, store=False)
    assert b.queued_stops >= 5 and b.queued_outputs == 0
    _assert_same(a, b)


def test_queued_sums_are_the_sums_made_again(device):
    """After a queued output the diagnostics read nothing (the sums came back with the step); made again
    from the stored step they are the same to the bit, and the synchronised velocities are those made again."""
    sim, _ = _silo(device, queue_output=True)
    checked = 0
    for _ in range(16):
        queued = sim.queued_outputs
        sim.advance(23, store=True)
        before = sim.launched["particle_energy"]
        d = sim.diagnostics()
        v = sim.velocities()
        if sim.queued_outputs == queued:  # (a last step that stopped for a rebuild run by the host: the CPU)
            continue
        checked += 1
        assert sim.launched["particle_energy"] == before  # (nothing launched for them)
        sim._synced = False
        assert sim.diagnostics() == d and sim.launched["particle_energy"] == before + 1
        np.testing.assert_array_equal(sim.velocities(), v)
    assert checked >= 6, checked


@pytest.mark.parametrize("what", ["nan", "fast"])
def test_queued_output_reports_a_bad_particle(device, what, tmp_path, monkeypatch):
    """A particle made non-finite (or faster than half the skin a step) just before an output step is
    named (integrate flags a rebuild for it, whose check finds it first), and the last good state is the one
    before (as the check one by one does)."""
    monkeypatch.chdir(tmp_path)  # (the last good state is written to the working directory)
    sim, _ = _silo(device, queue_output=True)
    sim.advance(1, store=True)
    good = sim.step_count
    x_good = sim.x.numpy()[: sim.n].copy()  # (rows in the good step's order, as its copy holds them)
    row = 5
    pid = int(sim.ids()[row])
    v = sim.v.numpy()
    v[row] = np.nan if what == "nan" else 1e6
    sim.v.assign(v)
    want = f"non-finite position or velocity of particle id {pid}" if what == "nan" else f"particle id {pid} moves"
    with pytest.raises(SimulationError, match=want) as err:
        sim.advance(1, store=True)
    assert "output step" in str(err.value) or "neighbour rebuild" in str(err.value)
    assert sim._lg_step == good
    np.testing.assert_array_equal(sim._lg_x.numpy()[: sim._lg_n], x_good)  # (not the bad step's state)


def test_queued_check_keeps_no_bad_state(device, tmp_path, monkeypatch):
    """The queued output's own verdict: where the device's check finds a bad row (forced here between the check
    and ``keep_good``: a real one trips the rebuild's check first, above), the output step names it and the last
    good state keeps the output before, which ``keep_good`` decided on the device without a host read."""
    monkeypatch.chdir(tmp_path)
    sim, _ = _silo(device, queue_output=True)
    for _ in range(40):  # (an output step that does not stop for a rebuild: its check is the queued one)
        queued = sim.queued_outputs
        sim.advance(1, store=True)
        if sim.queued_outputs > queued:
            break
    sums = Simulation._queue_sums

    def bad_row_0(self, rows, live):  # (runs between first_nonfinite and keep_good)
        sums(self, rows, live)
        self._bad[0:1].fill_(0)

    monkeypatch.setattr(Simulation, "_queue_sums", bad_row_0)
    sim._out_graphs.clear()  # (CUDA: the output is a captured graph, and the speculated rebuild's holds one too:
    sim._spec_graphs.clear()  # captured again, with the bad row in them)
    with pytest.raises(SimulationError, match=r"non-finite position or velocity of particle id \d+ .*output step"):
        for _ in range(40):  # (a step that stops for a rebuild is checked by the host: passed, and kept)
            good, n = sim.step_count, sim.n
            x_good = sim.x.numpy()[:n].copy()
            stops = sim.queued_stops
            sim.advance(1, store=True)
            assert sim.queued_stops > stops, "a step that ran through must have been reported"
    assert sim._lg_step == good and sim._lg_n == n
    np.testing.assert_array_equal(sim._lg_x.numpy()[:n], x_good)


def test_queue_output_follows_the_deferred_rebuild(device, monkeypatch):
    """On wherever the rebuild is deferred (with the fused tick), off elsewhere; env WARPDEM_QUEUE_OUTPUT=0
    turns it off."""
    monkeypatch.delenv("WARPDEM_QUEUE_OUTPUT", raising=False)
    law = LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4)
    sc, x, v, _ = silo_2d(law)
    on = dict(queue_blocks=True, defer_rebuild=True, capture_rebuild=True)
    assert Simulation(sc, x, v, device=device, **on).queue_output
    assert not Simulation(sc, x, v, device=device, queue_output=False, **on).queue_output
    assert not Simulation(sc, x, v, device=device, queue_blocks=True, defer_rebuild=False).queue_output
    monkeypatch.setenv("WARPDEM_QUEUE_OUTPUT", "0")
    assert not Simulation(sc, x, v, device=device, **on).queue_output
