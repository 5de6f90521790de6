"""Issue 8, change 100: the pair and wall searches' count passes compiled as kernels of their own
(``Features.split_search``; ``WARPDEM_SPLIT_SEARCH=1``, opt-in until it has run on a GPU).

The count pass and the fill pass were one kernel, the pass picked by an argument, so the count pass was compiled
with the fill pass's code (the history lookup, the slot writes) and its registers (sm_90: 56, 50 % occupancy).
Split, each pass is compiled with only its own code (the count pass 38-40 registers, 75 %). Each row does the
same work in the same order, so the lists, the springs carried over and the run are the same to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.bench import build

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _bench(device, monkeypatch, on: str, dim: int, force_pass: str | None, threads: int = 1):
    from warpdem.engine import Simulation

    monkeypatch.setenv("WARPDEM_SPLIT_SEARCH", on)
    sim = build(dim, 1500 if dim == 2 else 2000, device, "float32", rebuild_every=5, deterministic=device != "cpu",
                force_pass=force_pass, cpu_threads=threads)
    assert isinstance(sim, Simulation) and sim.features.split_search == (on == "1")
    sim.advance(200, store=True)
    return sim


def _same(a, b):
    np.testing.assert_array_equal(b.positions(), a.positions())
    np.testing.assert_array_equal(b.velocities(), a.velocities())
    np.testing.assert_array_equal(b.w.numpy()[: b.n], a.w.numpy()[: a.n])
    np.testing.assert_array_equal(b.pair_start.numpy()[: b.n + 1], a.pair_start.numpy()[: a.n + 1])
    np.testing.assert_array_equal(b.hist.numpy(), a.hist.numpy())
    np.testing.assert_array_equal(b.wall_start.numpy()[: b.n + 1], a.wall_start.numpy()[: a.n + 1])
    np.testing.assert_array_equal(b.whist.numpy(), a.whist.numpy())
    assert b.diagnostics() == a.diagnostics()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("force_pass", [None, "full"])
def test_the_bench_with_a_rebuild_every_5_steps_is_the_same_to_the_bit(device, monkeypatch, dim, force_pass):
    """The bench packing (friction: springs carried over at each of 40 rebuilds in 200 steps), half and full list:
    the same positions, velocities, spins, list starts, springs and diagnostics; the split run launched the count
    kernel once a rebuild."""
    a = _bench(device, monkeypatch, "0", dim, force_pass)
    b = _bench(device, monkeypatch, "1", dim, force_pass)
    _same(a, b)
    assert a.launched["pair_count"] == a.launched["wall_count"] == 0
    assert b.launched["pair_count"] >= 40 and b.launched["wall_count"] >= 40  # (the floor: a wall list)


def test_the_cpu_threads_blocks_are_the_same_run(monkeypatch):
    """On two CPU threads the searches run in row blocks (the count kernel's own pooled launches): the same run."""
    a = _bench("cpu", monkeypatch, "0", 2, None, threads=2)
    b = _bench("cpu", monkeypatch, "1", 2, None, threads=2)
    _same(a, b)
