"""Issue 8: the CPU force pass on several threads (``Simulation(cpu_threads=T)``,
``numerics.cpu_threads``) is the serial pass with the same physics.

The rows (cell order) are cut into one block per thread; the blocks' interiors run at the same
time, then the zones around the cuts, so no two threads write one particle. What must hold, and
why the tolerances are what they are:
- the plan is valid: the ranges cover every row once, and no two launches of one phase add
  forces to the same particle (otherwise two threads could add to one particle at once);
- a threaded run is bit-identical to a rerun with the same count (no thread-timing dependence);
- against one thread only the order of some force sums differs: float64 positions agree to
  round-off grown over the run (1e-12 m after 400 steps of a dense pile, as for the gather pass
  in test_force_pass.py), books to 1e-9 relative;
- a scene whose half list spans the whole row range (periodic along the slowest cell axis)
  falls back to one thread instead of racing;
- a checkpoint of a threaded run restores and continues bit for bit with the saved count.
The speed-up is measured by ``warpdem bench --threads 1 2`` and tools/compare_lammps.py, not here.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import (
    Scene,
    Simulation,
    assert_same_run_up_to_rounding,
    domain,
    linear,
    silo_2d,
)
from warpdem.bench import build, step_loop
from warpdem.engine import LinearContact


@pytest.fixture(autouse=True)
def _split_integrate_at_any_size(monkeypatch):
    """These scenes are small: split integrate anyway, so its threaded path is what they test."""
    monkeypatch.setattr(Simulation, "INTEGRATE_ROWS_PER_THREAD", 0)


def test_integrate_is_split_only_above_its_threshold(monkeypatch):
    monkeypatch.setattr(Simulation, "INTEGRATE_ROWS_PER_THREAD", 1000)
    small, large = _bed(2, n=1500), _bed(2, n=3000)
    for sim in (small, large):
        _run(sim, 40)
    assert small._rows is None and small._chunks is not None  # the force pass is still split
    assert large._rows == [(0, large.n // 2), (large.n // 2, large.n)]


def _bed(threads: int, n: int = 3000, precision: str = "float64"):
    return build(2, n, "cpu", precision, track_energy=True, cpu_threads=threads, rebuild_every=20)


def _run(sim, steps: int = 400) -> None:
    step_loop(sim, steps, output_every=100)  # rebuilds (forced every 20) and output steps, as a hopper run


def _steps_before(plan):
    """(row range, signals raised after it, waits passed before it) for every rows step of a program."""
    out, waited = [], set()
    for i, step in enumerate(plan):
        if step[0] == "wait":
            waited.add(step[1])
        elif step[0] == "rows":
            later = {s[1] for s in plan[i + 1 :] if s[0] == "signal"}
            out.append(((step[1], step[2]), later, set(waited)))
    return out


def _span(sim) -> int:
    start = sim.pair_start.numpy()[: sim.n + 1]
    return int(np.abs(sim.pj.numpy()[: sim.n_pairs] - np.repeat(np.arange(sim.n), np.diff(start))).max())


def _span_sliced(sim) -> int:
    """The span of a sliced list (row i's slot k at start[i] + L k, k < pair_cnt[i])."""
    n, lanes = sim.n, sim.list_lanes
    start, cnt = sim.pair_start.numpy()[:n].astype(np.int64), sim.pair_cnt.numpy()[:n].astype(np.int64)
    rows = np.repeat(np.arange(n), cnt)
    k = np.arange(rows.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return int(np.abs(sim.pj.numpy()[start[rows] + lanes * k] - rows).max())


@pytest.mark.parametrize("force_pass", ["scatter", "lanes"])
def test_plan_span_is_the_lists_largest_partner_distance(force_pass):
    """The plan's span (the ``list_span`` kernel, session 50) is max |j - i| over the list just built, read as
    the force pass reads it: a CSR list (scatter) or a sliced one (lanes, slots L apart). Exact integers."""
    sim = build(2, 3000, "cpu", "float32", track_energy=True, cpu_threads=2, rebuild_every=20, force_pass=force_pass)
    _run(sim, 45)  # (the last rebuild at step 40: the list the plan saw)
    assert sim._chunks is not None and sim.list_lanes == (8 if force_pass == "lanes" else 1)
    want = _span_sliced(sim) if sim.list_lanes > 1 else _span(sim)
    assert want > 0 and int(sim._span.numpy().max()) == want


@pytest.mark.parametrize(("threads", "n"), [(2, 4000), (3, 4000), (2, 700)])
def test_chunk_plan_is_race_free(threads, n):
    """Every row once; two steps of different threads that may run at once (no signal raised after
    the one and waited for before the other) add forces to disjoint particles. n = 700 on two threads:
    blocks between 2 span and 4 span long, which only the end blocks' rule splits (change 67)."""
    sim = _bed(threads, n=n)
    _run(sim, 40)
    assert sim._chunks is not None and len(sim._chunks) == threads  # one program per thread
    if n == 700:
        assert 2 * _span(sim) + 1 < n / 2 < 4 * _span(sim) + 1  # the case the end blocks' rule opened
    start = sim.pair_start.numpy()[: sim.n + 1]
    pj = sim.pj.numpy()[: sim.n_pairs]
    rows = np.zeros(sim.n, dtype=int)
    steps = []
    for t, plan in enumerate(sim._chunks):
        for (a, b), later, waited in _steps_before(plan):
            rows[a:b] += 1
            written = set(range(a, b)) | set(pj[start[a] : start[b]].tolist())  # rows the step adds forces to
            steps.append((t, written, later, waited))
    assert np.all(rows == 1)  # every row once
    ordered = 0
    for k, (t1, w1, later1, waited1) in enumerate(steps):
        for t2, w2, later2, waited2 in steps[:k]:
            if t1 == t2:
                continue  # one thread: in program order
            if later1 & waited2 or later2 & waited1:
                ordered += 1  # one waits for a signal the other raises after it
                continue
            assert not w1 & w2, "two steps that may run at once write the same particle"
    assert ordered == threads - 1  # one ordered pair per cut: a zone after the next block's first rows
    assert sim.launched["forces"] > 0


@pytest.mark.parametrize("n", [3000, 700])
def test_threads_bit_reproducible_and_equal_to_serial_up_to_rounding(n):
    a, b, s = _bed(2, n=n), _bed(2, n=n), _bed(1, n=n)
    for sim in (a, b, s):
        _run(sim)
    assert a.cpu_threads == 2 and a._chunks is not None and s.cpu_threads == 1 and s._chunks is None
    for f in ("positions", "velocities", "spins"):
        assert getattr(a, f)().tobytes() == getattr(b, f)().tobytes(), f
    assert_same_run_up_to_rounding(s, a)


def test_span_too_long_falls_back_to_one_thread():
    """Few rows: the list's span leaves no room for two blocks longer than 2 span each (two end blocks)."""
    sim = _bed(2, n=60)
    _run(sim, 40)
    assert 2 * (2 * _span(sim) + 1) >= sim.n  # no plan can hold it
    assert sim._chunks is None
    ref = _bed(1, n=60)
    _run(ref, 40)
    assert sim.positions().tobytes() == ref.positions().tobytes()  # the serial path, bit for bit


def test_threaded_integrate_records_the_serial_gauge_crossings():
    """A small silo (gate opens at step ~200, grains leave through the gauge): integrate runs on
    2 threads with the gauge's events in per-block segments; drained in row order, the crossings
    are the serial run's, grain for grain and step for step (the runs agree to round-off)."""
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    runs = []
    for threads in (1, 2):
        sc, x, v, gauge = silo_2d(law)
        sim = Simulation(sc, x, v, device="cpu", precision="float64", dt_fraction=0.2, gauge=gauge,
                         cpu_threads=threads)
        sim.advance(1500)
        runs.append(sim)
    serial, threaded = runs
    assert threaded._rows is not None and threaded._ev_blocks == 2
    pid_s, t_s = serial.crossings()
    pid_t, t_t = threaded.crossings()
    assert len(pid_s) > 10  # grains did leave
    assert np.array_equal(pid_s, pid_t) and np.array_equal(t_s, t_t)
    assert serial.removed_count == threaded.removed_count


def test_gauge_checkpoint_restores_with_another_thread_count(tmp_path):
    """Saved on 2 threads (two event segments), restored on 1 and on 3: the buffers are laid out
    for the new count, and the crossings continue as in the uninterrupted run."""
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    sc, x, v, gauge = silo_2d(law)
    run = Simulation(sc, x, v, device="cpu", precision="float64", dt_fraction=0.2, gauge=gauge, cpu_threads=2)
    run.advance(900)
    path = run.checkpoint(tmp_path / "g.npz")
    run.advance(600)
    pid_ref, t_ref = run.crossings()
    for threads in (1, 3):
        back = Simulation.from_checkpoint(path, cpu_threads=threads)
        assert back._ev_blocks == threads and back.ev_count.shape[0] == threads
        back.advance(600)
        pid, t = back.crossings()
        assert len(pid_ref) > 10 and np.array_equal(pid, pid_ref) and np.array_equal(t, t_ref), threads


def test_empty_and_single_particle_scenes_run_threaded():
    """No rows or one row: no plan, the serial path (nothing to split, nothing to fail)."""
    for n in (0, 1):
        sc = Scene(dim=2, radius=np.full(n, 1e-3), density=2500.0, contact=linear(1e5, 0.1, 0.5),
                   walls=(), domain=domain(np.array([-0.05, -0.05]), np.array([0.05, 0.05])))
        sim = Simulation(sc, np.zeros((n, 2)), device="cpu", cpu_threads=2)
        sim.advance(50)
        assert sim._chunks is None and sim.n == n
        if n:  # free fall under gravity: v = g t exactly in leapfrog (float32 round-off)
            assert sim.velocities()[0, 1] == pytest.approx(-9.81 * 50 * sim.dt, rel=1e-5)


def test_threaded_checkpoint_restarts_bit_identically(tmp_path):
    run = _bed(2)
    _run(run, 100)
    path = run.checkpoint(tmp_path / "t.npz")
    _run(run, 100)
    back = Simulation.from_checkpoint(path)
    assert back.cpu_threads == 2 and back._chunks is not None
    _run(back, 100)
    for f in ("positions", "velocities", "spins"):
        assert getattr(run, f)().tobytes() == getattr(back, f)().tobytes(), f


def test_cpu_threads_refused():
    with pytest.raises(Exception, match="cpu_threads"):
        _bed(-1)
    with pytest.raises(Exception, match="cpu_threads"):
        build(2, 100, "cpu", "float32", cpu_threads=1.5)


@pytest.mark.parametrize("threads", [1, 2])
def test_direct_cpu_calls_are_the_plain_launches(monkeypatch, threads):
    """The recorded CPU launches are called through their kernel entry point with a struct packed
    once (_cpu_call); a run is bit for bit the run through Warp's Launch.launch."""
    import warpdem.engine.simulation as simulation

    fast = _bed(threads, n=1500)
    _run(fast, 200)
    assert any(getattr(getattr(c, "call", None), "launch", None) is c for c in fast._hot.values())  # direct
    monkeypatch.setattr(simulation, "_cpu_call", lambda cmd: cmd.launch)
    plain = _bed(threads, n=1500)
    _run(plain, 200)
    for f in ("positions", "velocities", "spins"):
        assert getattr(fast, f)().tobytes() == getattr(plain, f)().tobytes(), f
    assert fast.diagnostics() == plain.diagnostics()


def test_threaded_neighbour_search_builds_the_serial_lists(monkeypatch):
    """The rebuild's pair and wall searches in row blocks write only their own rows, so the lists
    (offsets, partners, carried-over tangential history) are those of the serial search, to the
    bit: the same positions and histories rebuilt on one thread and on two."""
    # the wall search splits from INTEGRATE_ROWS_PER_THREAD rows (0 here: the fixture)
    monkeypatch.setattr(Simulation, "SEARCH_ROWS_PER_THREAD", 100)
    serial, threaded = _bed(1), _bed(2)
    _run(serial, 60)  # contacts form and carry history into the next rebuild
    assert threaded._search_blocks("wall_search") is not None and serial._search_blocks() is None
    for name in ("x", "v", "w", "rad", "inv_m", "inv_i", "pid", "vd", "pair_start", "pj", "hist",
                 "wall_start", "cw", "whist"):
        getattr(threaded, name).assign(getattr(serial, name))
    threaded.n, threaded.n_pairs, threaded.n_wall_contacts = serial.n, serial.n_pairs, serial.n_wall_contacts
    threaded._n_old = serial._n_old
    for sim in (serial, threaded):
        sim.x.assign(sim.x.numpy() + 2e-4)  # move everything: new cells, pairs and wall candidates
        sim._rebuild()
    assert threaded.n_pairs == serial.n_pairs > 0 and threaded.n_wall_contacts == serial.n_wall_contacts > 0
    rows = serial.n + 1
    np.testing.assert_array_equal(threaded.pair_start.numpy()[:rows], serial.pair_start.numpy()[:rows])
    for name, m in (("pj", serial.n_pairs), ("hist", serial.n_pairs), ("cw", serial.n_wall_contacts),
                    ("whist", serial.n_wall_contacts)):
        np.testing.assert_array_equal(getattr(threaded, name).numpy()[:m], getattr(serial, name).numpy()[:m])
    assert np.abs(serial.hist.numpy()[: serial.n_pairs]).max() > 0  # histories were carried (the test can see them)
    assert threaded.launched["pair_search"] > 0


def test_plan_speedup_model():
    """The plan's predicted speedup on uniform rows (work 1 a row): blocks of 4 span or more run fully in parallel
    (2x on two threads); shorter ones make the zone wait for the next block's near rows: n / (4 span)."""
    from warpdem.engine.simulation import Simulation

    cum = np.arange(1, 1001, dtype=np.float64)
    full = [[("rows", 0, 300), ("wait", 1), ("rows", 300, 500)],
            [("rows", 500, 700), ("signal", 1), ("rows", 700, 1000)]]
    assert Simulation._plan_speedup(full, cum) == pytest.approx(2.0)  # span 100: blocks of 5 span
    tight = [[("rows", 0, 100), ("wait", 1), ("rows", 100, 500)],
             [("rows", 500, 900), ("signal", 1), ("rows", 900, 1000)]]
    assert Simulation._plan_speedup(tight, cum) == pytest.approx(1000 / 800)  # span 200: zone starts at 400


def test_small_tight_scene_stays_serial():
    """A bed whose blocks are under 4 span and whose predicted speedup is under FORCES_MIN_SPEEDUP runs the serial
    pass (2D, 300 discs, 2 threads: predicted ~1.2x; such plans measured slower than one thread)."""
    sim = _bed(2, n=300)
    _run(sim, 40)
    assert 2 * _span(sim) + 1 < sim.n / 2 < 4 * _span(sim) + 1  # a plan is race-free here ...
    assert sim._chunks is None  # ... but not worth its waits


def test_the_rebuild_gather_on_the_threads_is_the_serial_gather(monkeypatch):
    """Change 111: the rebuild's gather into cell order (``reorder``) and ``list_span`` run in row blocks on the
    threads (each row writes only its own outputs; list_span a slot a block): a threaded run with them split is the
    run with them on one thread, to the bit, through rebuilds (forced every 20 steps) and output steps. Fails if a
    block gathers the wrong rows (a dropped ``i0``) or a block's span is lost (the plan then cuts too close)."""
    runs = []
    for split in (False, True):
        monkeypatch.setattr(Simulation, "SPLIT_REBUILD", split)  # (from the first rebuild, in build)
        sim = _bed(2)
        _run(sim, 200)
        runs.append(sim)
    one, split = runs
    assert ("reorder@split.1" in split._launch_pool) and ("reorder@split.1" not in one._launch_pool)
    assert "list_span@split.1" in split._launch_pool
    assert int(split._span.numpy().max()) == _span(split) > 0
    for f in ("positions", "velocities", "spins"):
        assert getattr(one, f)().tobytes() == getattr(split, f)().tobytes(), f
    assert one.diagnostics() == split.diagnostics()


def test_a_pooled_cpu_call_set_in_place_is_a_fresh_launch():
    """Change 112: a pooled CPU launch whose row count and launch size change keeps its direct call, its struct
    and bounds set in place (_retarget_call): each call gives what a fresh wp.launch of those inputs gives, growing
    and shrinking, and the call object stays the same. Fails if the bounds are not set (the old row count runs)."""
    import warp as wp

    sim = _bed(2)
    n = 1000  # a CSR list where row i's one partner is row 0: the span of rows 0 .. m-1 is m - 1
    start, pj = wp.array(np.arange(n + 1, dtype=np.int32), device="cpu"), wp.zeros(n, dtype=wp.int32, device="cpu")
    calls = set()
    for m in (n // 7, n, 3, n // 2, n):
        inputs = [m, 0, start, start, pj, 1, sim._span, 0]
        sim._span.zero_()
        call = sim._search_call("list_span", "list_span@test", inputs, m)
        call()
        calls.add(id(call))
        assert int(sim._span.numpy()[0]) == m - 1, m
        sim._span.zero_()
        wp.launch(sim.k.list_span, dim=m, inputs=inputs, device="cpu")
        assert int(sim._span.numpy()[0]) == m - 1, m
    assert len(calls) == 1  # (set in place: never packed again)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_draining_silo_is_the_same_with_pooled_calls_set_in_place(monkeypatch, threads):
    """Changes 112-113: with the rebuild's serial launches from the launch pool on the CPU (POOL_ONCE) and the pooled
    calls whose row count changed set in place (RETARGET), a silo that drains (the live count falls at rebuilds) runs
    bit for bit as with both off (the calls packed afresh, the plain launches), and the crossings are the same."""
    import warpdem.engine.simulation as simulation

    seen = []
    real = simulation._retarget_call

    def counted(cmd, changed, dim):
        ok = real(cmd, changed, dim)
        seen.append(ok)
        return ok

    monkeypatch.setattr(simulation, "_retarget_call", counted)
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    runs = []
    for on in (False, True):
        monkeypatch.setattr(Simulation, "RETARGET", on)
        monkeypatch.setattr(Simulation, "POOL_ONCE", on)
        sc, x, v, gauge = silo_2d(law)
        sim = Simulation(sc, x, v, device="cpu", precision="float64", dt_fraction=0.2, gauge=gauge,
                         cpu_threads=threads)
        sim.advance(2500)
        runs.append(sim)
    off, on = runs
    assert on.removed_count == off.removed_count > 10  # grains left: the row counts changed
    assert sum(seen) > 10  # calls were set in place
    for f in ("positions", "velocities", "spins"):
        assert getattr(off, f)().tobytes() == getattr(on, f)().tobytes(), f
    for a, b in zip(off.crossings(), on.crossings(), strict=True):
        assert np.array_equal(a, b)
