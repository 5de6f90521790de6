"""Issue 8: the CPU threads' hand-off (:class:`warpdem.engine.cpu_team.CpuTeam`).

The threaded force pass, integrate and searches give the serial physics (tests/verification/
test_cpu_threads.py, which runs them through this team). Here the hand-off itself:
- every call of every :meth:`CpuTeam.run` runs exactly once, on its rows, before ``run`` returns
  (a lost, doubled or late job leaves a row count off its expected value);
- a job sees what the host wrote before ``run`` (the flags' release/acquire order);
- a parked worker (idle past ``park_s``) wakes for its next job, as does a team that never spins
  (more threads than cores);
- a wait orders a step after another thread's signal, on the workers and on the host's thread
  (where calls that are not direct kernel calls run the whole section);
- a dropped team's workers end, and a forked child (no workers there) runs its sections itself.
Speed (the hand-off's round trip against ``concurrent.futures``) is timed by tools/cpu_team_probe.py.
"""

from __future__ import annotations

import gc
import threading
import time

import numpy as np
import pytest
import warp as wp

from warpdem.engine.cpu_team import CpuTeam
from warpdem.engine.simulation import _cpu_call


@wp.kernel
def _add(n: int, i0: int, a: wp.array(dtype=wp.int32), val: int):
    i = wp.tid() + i0
    a[i] = a[i] + val


@wp.kernel
def _copy_from(n: int, i0: int, src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32)):
    i = wp.tid() + i0
    dst[i] = src[0]


def _calls(kernel, rows: int, parts: int, *args):
    """``parts`` direct calls of ``kernel`` over consecutive row blocks of ``rows``."""
    cuts = [k * rows // parts for k in range(parts + 1)]
    return [
        _cpu_call(wp.launch(kernel, cuts[k + 1] - cuts[k], inputs=[cuts[k + 1], cuts[k], *args], device="cpu",
                            record_cmd=True))
        for k in range(parts)
    ]


@pytest.mark.parametrize("workers, park_s", [(1, None), (2, None), (1, 0.0), (3, 0.0)])
def test_every_job_runs_once_per_run(workers, park_s):
    a = wp.zeros(3000, dtype=wp.int32, device="cpu")
    calls = [_calls(_add, 3000, workers + 1, a, k + 1)[k] for k in range(workers + 1)]  # block k adds k + 1
    team = CpuTeam(workers, park_s=park_s)
    rounds = 2000 if team.park_s > 0 else 200
    for r in range(rounds):
        team.run(calls if r % 3 else calls[: 1 + r % (workers + 1)])  # some runs use fewer workers
    team.close()
    per_block = np.array([sum(1 for r in range(rounds) if r % 3 or k < 1 + r % (workers + 1))
                          for k in range(workers + 1)])
    cuts = [k * 3000 // (workers + 1) for k in range(workers + 2)]
    expected = np.concatenate([np.full(cuts[k + 1] - cuts[k], (k + 1) * per_block[k]) for k in range(workers + 1)])
    np.testing.assert_array_equal(a.numpy(), expected)  # exact: integer adds, each job once


def test_a_job_sees_the_hosts_writes_before_run():
    src = wp.zeros(1, dtype=wp.int32, device="cpu")
    dst = wp.zeros(2000, dtype=wp.int32, device="cpu")
    calls = _calls(_copy_from, 2000, 2, src, dst)
    s, d = src.numpy(), dst.numpy()
    team = CpuTeam(1)
    for r in range(1, 3001):
        s[0] = r
        team.run(calls)
        assert d[0] == r and d[-1] == r, (r, d[0], d[-1])  # the worker's block is d[1000:]
    team.close()


def test_a_parked_worker_wakes_for_its_next_job():
    a = wp.zeros(100, dtype=wp.int32, device="cpu")
    calls = _calls(_add, 100, 2, a, 1)
    team = CpuTeam(1, park_s=1e-4)
    for _ in range(5):
        team.run(calls)
        deadline = time.perf_counter() + 2.0
        while not team._sh.parked[0] and time.perf_counter() < deadline:
            time.sleep(1e-3)
        assert team._sh.parked[0], "the idle worker did not park"
    team.run(calls)
    team.close()
    np.testing.assert_array_equal(a.numpy(), np.full(100, 6))


def test_calls_that_are_not_kernel_calls_run_here_in_order():
    seen = []
    team = CpuTeam(2)
    team.run([lambda: seen.append(threading.get_ident()), lambda: seen.append(1), lambda: seen.append(2)])
    team.close()
    assert seen == [threading.get_ident(), 1, 2]


def test_more_calls_than_threads_is_an_error():
    team = CpuTeam(1)
    with pytest.raises(ValueError, match="3 calls for 2 threads"):
        team.run([lambda: None] * 3)
    team.close()
    with pytest.raises(ValueError, match="at least one worker"):
        CpuTeam(0)


def test_a_dropped_team_stops_its_workers():
    team = CpuTeam(2)
    threads = list(team._threads)
    del team
    gc.collect()
    for t in threads:
        t.join(timeout=5.0)
    assert not any(t.is_alive() for t in threads)


def test_a_wait_orders_a_step_after_another_threads_signal():
    """Worker 0 copies src into dst only after the host's first call wrote src and raised signal 0:
    every round the copy sees the round's value (the host's second call also writes it first)."""
    src = wp.zeros(1, dtype=wp.int32, device="cpu")
    dst = wp.zeros(1000, dtype=wp.int32, device="cpu")
    bump = _calls(_add, 1, 1, src, 1)[0]  # src[0] += 1
    copy = _calls(_copy_from, 1000, 1, src, dst)[0]
    team = CpuTeam(1)
    for r in range(1, 2001):
        team.run_ops([[("call", bump), ("signal", 0)], [("wait", 0), ("call", copy)]])
        assert dst.numpy()[-1] == r, r
    team.close()


def test_programs_run_here_in_an_order_their_waits_allow():
    order = []

    class Call:  # not a direct kernel call: the section runs on the host's thread
        def __init__(self, tag):
            self.tag = tag

        def __call__(self):
            order.append(self.tag)

    team = CpuTeam(1)
    team.run_ops([[("call", Call("a0")), ("wait", 1), ("call", Call("a1"))],
                  [("call", Call("b0")), ("signal", 1), ("call", Call("b1"))]])
    assert order.index("a1") > order.index("b0") and order[0] == "a0"
    with pytest.raises(RuntimeError, match="none raises"):
        team.run_ops([[("wait", 1)], [("call", Call("c"))]])
    team.close()


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_a_forked_process_runs_the_section_itself():
    """A forked child has no worker threads: its sections run on its own thread (no hang)."""
    import os

    a = wp.zeros(100, dtype=wp.int32, device="cpu")
    calls = _calls(_add, 100, 2, a, 1)
    team = CpuTeam(1)
    team.run(calls)
    pid = os.fork()
    if pid == 0:  # the child: exit status 0 if its run completed with the right sums
        import signal

        signal.alarm(20)  # a child that hangs on the parent's workers dies instead
        try:
            team.run(calls)
            os._exit(0 if np.all(a.numpy() == 2) else 1)
        except BaseException:
            os._exit(2)
    _, status = os.waitpid(pid, 0)
    team.close()
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
    np.testing.assert_array_equal(a.numpy(), np.ones(100))  # the parent's array is its own
