"""Worker threads for the CPU backend's parallel launches, handed their work by spin flags.

Warp's CPU kernels are serial loops, and a direct call of one's entry point releases the GIL,
so the Simulation runs a kernel over disjoint row ranges on several threads at once (see
:meth:`warpdem.engine.simulation.Simulation._init_threads`). A hand-off through
``concurrent.futures`` (a queue, a condition variable, a futex wake of a sleeping core, and the
GIL taken back by the woken thread) costs ~60-70 us a round trip on the 2-core VM: as much as
the work of a 12,000-disc step's phase. Here a worker stays in native code: it spins on its
"go" flag (an acquire load and a pause per iteration), calls the kernel entry point whose
address the host wrote into its job slot, and increments its "done" flag (release order).
Neither side takes a lock or the GIL for a hand-off (``tools/cpu_team_probe.py`` times one).

A worker that finds no job for :attr:`CpuTeam.park_s` returns to Python and parks on an Event,
so an idle Simulation costs no CPU; the host sets the Event when it posts to a parked worker.
With more threads than cores a spinner would take the core from the thread with the work, so
such a team parks at once (the hand-off then costs what the futures' does).

A section is one program per thread (:meth:`CpuTeam.run_ops`): kernel calls, and signals that
one program raises and another waits for, so a thread can start on rows that another thread's
first calls must have finished first (the force pass's zones, see Simulation._plan_chunks).

Flags are int32, one 64-byte line each (no false sharing): line 2k is worker k's "go" counter,
line 2k + 1 its "done" counter, lines 2W + s the signals (W workers, s = 0..W); ``want`` holds,
on the same lines, the count the host or a worker waits for next. Job slot k (int64, 40 words): a
stop word, then up to 8 ops of 4 words (call: entry point, launch bounds and argument struct
addresses; signal: line; wait: line and count).
"""

from __future__ import annotations

import os
import threading
import time
import weakref

import numpy as np
import warp as wp

_LINE = 16  # int32 per 64-byte line
_JOB = 40  # int64 per job slot: a stop word, 7 spare, then 8 ops of 4 words
_OPS = 8
_SPIN = 1 << 14  # pause iterations a native wait spins before it returns to Python (~0.1-2 ms)

_PAUSE = """
#if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
#elif defined(__aarch64__) || defined(__arm__)
        __asm__ __volatile__("yield");
#endif
"""

_wait_snippet = (
    """
#if !defined(__CUDA_ARCH__)
const int at = slot * 16;
const int target = want.data[at];
for (int i = 0; i < spins; ++i) {
    if (__atomic_load_n(&flags.data[at], __ATOMIC_ACQUIRE) >= target) { ok.data[at] = 1; return; }
"""
    + _PAUSE
    + """
}
ok.data[at] = 0;
#endif
"""
)

_post_snippet = """
#if !defined(__CUDA_ARCH__)
__atomic_fetch_add(&flags.data[slot * 16], 1, __ATOMIC_RELEASE);
#endif
"""

_serve_snippet = (
    """
#if !defined(__CUDA_ARCH__)
typedef void (*entry_t)(void*, void*);
const int go = 2 * k * 16, done = (2 * k + 1) * 16;
int idle = 0;
while (idle < spins) {
    const int target = want.data[go] + 1;
    if (__atomic_load_n(&flags.data[go], __ATOMIC_ACQUIRE) < target) {
        ++idle;
"""
    + _PAUSE
    + """
        continue;
    }
    want.data[go] = target;
    idle = 0;
    const long long* job = (const long long*)jobs.data + k * 40;
    if (job[0]) return;  // stop
    for (int o = 0; o < 8; ++o) {
        const long long* op = job + 8 + 4 * o;
        if (op[0] == 1) {
            ((entry_t)op[1])((void*)op[2], (void*)op[3]);
        } else if (op[0] == 2) {
            __atomic_fetch_add(&flags.data[op[1] * 16], 1, __ATOMIC_RELEASE);
        } else if (op[0] == 3) {
            while (__atomic_load_n(&flags.data[op[1] * 16], __ATOMIC_ACQUIRE) < (int)op[2]) {
"""
    + _PAUSE
    + """
            }
        } else {
            break;
        }
    }
    __atomic_fetch_add(&flags.data[done], 1, __ATOMIC_RELEASE);
}
#endif
"""
)


@wp.func_native(_wait_snippet)
def _wait_flag(
    flags: wp.array(dtype=wp.int32), want: wp.array(dtype=wp.int32), ok: wp.array(dtype=wp.int32), slot: int, spins: int
): ...


@wp.func_native(_post_snippet)
def _post_flag(flags: wp.array(dtype=wp.int32), slot: int): ...


@wp.func_native(_serve_snippet)
def _serve_jobs(
    flags: wp.array(dtype=wp.int32), want: wp.array(dtype=wp.int32), jobs: wp.array(dtype=wp.int64), k: int, spins: int
): ...


@wp.kernel
def team_wait(
    flags: wp.array(dtype=wp.int32), want: wp.array(dtype=wp.int32), ok: wp.array(dtype=wp.int32), slot: int, spins: int
):
    """Spin until flags[line slot] >= want[line slot] (then ok = 1), at most ``spins`` pauses
    (ok = 0); dim 1, CPU only."""
    _wait_flag(flags, want, ok, slot, spins)


@wp.kernel
def team_post(flags: wp.array(dtype=wp.int32), slot: int):
    """flags[line slot] += 1, release order (what this thread wrote before is seen by the waiter); dim 1."""
    _post_flag(flags, slot)


@wp.kernel
def team_serve(
    flags: wp.array(dtype=wp.int32), want: wp.array(dtype=wp.int32), jobs: wp.array(dtype=wp.int64), k: int, spins: int
):
    """Worker k's loop: wait for a post to its go flag, call job slot k's entry point, post its
    done flag; returns after ``spins`` pauses without a post, or at a job with its stop word set
    (dim 1, CPU only)."""
    _serve_jobs(flags, want, jobs, k, spins)


def _direct(kernel, inputs: list):
    """A dim-1 CPU launch of ``kernel`` as a direct call of its entry point (no GIL held while it runs)."""
    from warpdem.engine.simulation import _cpu_call

    return _cpu_call(wp.launch(kernel, dim=1, inputs=inputs, device="cpu", record_cmd=True))


class _Shared:
    """What the host and the workers share (the workers hold this, not the team, so a dropped
    team is collected and its finalizer stops them)."""

    def __init__(self, workers: int, park_s: float):
        lines = 2 * workers + 2 * (workers + 1)  # go and done per worker, then two signal lines per thread
        self.flags = wp.zeros(lines * _LINE, dtype=wp.int32, device="cpu")
        self.want = wp.zeros(lines * _LINE, dtype=wp.int32, device="cpu")
        self.ok = wp.zeros(lines * _LINE, dtype=wp.int32, device="cpu")
        self.jobs = wp.zeros(workers * _JOB, dtype=wp.int64, device="cpu")
        self.flags_np, self.want_np, self.ok_np = self.flags.numpy(), self.want.numpy(), self.ok.numpy()
        self.jobs_np = self.jobs.numpy()
        self.park_s = park_s
        self.stop = False
        self.parked = [False] * workers
        self.events = [threading.Event() for _ in range(workers)]
        self.wait = [_direct(team_wait, [self.flags, self.want, self.ok, s, _SPIN]) for s in range(lines)]
        self.post = [_direct(team_post, [self.flags, s]) for s in range(lines)]
        self.serve = [_direct(team_serve, [self.flags, self.want, self.jobs, k, _SPIN]) for k in range(workers)]
        self.serve_once = [_direct(team_serve, [self.flags, self.want, self.jobs, k, 1]) for k in range(workers)]


def _worker(sh: _Shared, k: int) -> None:
    go, done = 2 * k * _LINE, (2 * k + 1) * _LINE
    serve = sh.serve[k] if sh.park_s > 0 else sh.serve_once[k]
    idle_from = time.perf_counter()
    while not sh.stop:
        served = sh.flags_np[done]
        serve()  # native: serves jobs until it spins idle, no GIL held
        now = time.perf_counter()
        if sh.flags_np[done] != served:
            idle_from = now
        if sh.stop or now - idle_from < sh.park_s:
            continue
        sh.parked[k] = True  # the host sets the Event after its post when it sees this
        while sh.flags_np[go] <= sh.want_np[go] and not sh.stop:
            sh.events[k].wait()
            sh.events[k].clear()
        sh.parked[k] = False


def _stop(sh: _Shared) -> None:
    sh.stop = True
    for k in range(len(sh.events)):
        sh.jobs_np[k * _JOB] = 1
        sh.post[2 * k]()
        sh.events[k].set()


def _run_here(programs: list[list[tuple]]) -> None:
    """The programs of a section on this thread: each runs until a wait whose signal is not yet
    raised, then the next, round after round. Every step that a wait orders after another runs
    after it here too, so each particle's sums come in the order of the threaded section."""
    pcs, raised = [0] * len(programs), set()
    while any(pc < len(p) for pc, p in zip(pcs, programs, strict=True)):
        moved = False
        for t, prog in enumerate(programs):
            while pcs[t] < len(prog):
                op, c = prog[pcs[t]]
                if op == "wait" and c not in raised:
                    break
                if op == "call":
                    c()
                elif op == "signal":
                    raised.add(c)
                pcs[t] += 1
                moved = True
        if not moved:
            raise RuntimeError("CpuTeam: the section's programs wait for signals that none raises")


class _Section:
    """A section's programs, with the workers' job words packed (CpuTeam.section); ``workers`` is
    None where the section runs on the host's thread."""

    def __init__(self, programs: list[list[tuple]]):
        self.programs = programs
        self.workers: list | None = []
        self.signals: list[int] = []
        self.host: list[tuple] = []


class CpuTeam:
    """``workers`` threads that run kernel calls handed to them by :meth:`run`, the host's thread
    being one more. ``park_s``: idle seconds after which a worker stops spinning and parks
    (default 5 ms; 0, never spin, where the team has more threads than the process has cores)."""

    def __init__(self, workers: int, park_s: float | None = None):
        if workers < 1:
            raise ValueError(f"CpuTeam needs at least one worker thread, got {workers!r}")
        if park_s is None:
            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
            park_s = 5e-3 if workers + 1 <= cores else 0.0
        self.workers = workers
        self.park_s = park_s
        self._sh = sh = _Shared(workers, park_s)
        self._raised = [0] * (2 * (workers + 1))  # times each signal was raised
        self._pid = os.getpid()
        self._threads = [
            threading.Thread(target=_worker, args=(sh, k), name=f"warpdem-cpu-{k}", daemon=True) for k in range(workers)
        ]
        for t in self._threads:
            t.start()
        weakref.finalize(self, _stop, sh)

    def run(self, calls: list) -> None:
        """``calls[0]`` on this thread and ``calls[1:]`` on workers 0, 1, ... (at most ``workers``
        of them); returns when all are done. ``calls[1:]`` must be direct kernel calls
        (:func:`warpdem.engine.simulation._cpu_call`, with ``native`` addresses); where one is
        not, all run here, one after another."""
        self.run_ops([[("call", c)] for c in calls])

    def run_ops(self, programs: list[list[tuple]]) -> None:
        """One program per thread (``programs[0]`` on this thread, the others on workers 0, 1, ...),
        each a list of ops run in order: ``("call", c)`` a direct kernel call, ``("signal", s)``
        raise signal ``s`` (0 <= s <= 2 workers + 1), ``("wait", s)`` wait until signal ``s`` is raised
        in this section (by another program). A wait needs its signal in the same section, once.
        Returns when every program is done. Where a worker's call is not a direct kernel call,
        all programs run here, in an order their waits allow (:func:`_run_here`)."""
        self.run_section(self.section(programs))

    def section(self, programs: list[list[tuple]]) -> _Section:
        """``programs`` (see :meth:`run_ops`) made ready to run again and again by :meth:`run_section`:
        the workers' job words packed once (a step's section costs ~2 us of host time, not ~20)."""
        rest = programs[1:]
        if len(rest) > self.workers:
            raise ValueError(f"CpuTeam.run got {len(programs)} calls for {self.workers + 1} threads")
        if any(len(p) > _OPS for p in rest):
            raise ValueError(f"CpuTeam programs hold at most {_OPS} ops a worker")
        sec = _Section(programs)
        if not all(hasattr(c, "native") for p in rest for op, c in p if op == "call"):
            sec.workers = None  # (runs here)
            return sec
        sig = 2 * self.workers  # the signal lines
        sec.signals = [c for prog in programs for op, c in prog if op == "signal"]
        for k, prog in enumerate(rest):
            words = np.zeros(4 * _OPS, dtype=np.int64)
            waits = []
            for o, (op, c) in enumerate(prog):
                if op == "call":
                    words[4 * o : 4 * o + 4] = (1, *c.native)
                elif op == "signal":
                    words[4 * o : 4 * o + 2] = (2, sig + c)
                else:
                    words[4 * o : 4 * o + 2] = (3, sig + c)
                    waits.append((k * _JOB + 8 + 4 * o + 2, c))
            sec.workers.append((k, k * _JOB + 8, words, waits))
        sec.host = [(op, c if op == "call" else sig + c, c) for op, c in programs[0]]
        return sec

    def run_section(self, sec: _Section) -> None:
        """Run a :meth:`section`; returns when every program is done. In a process forked from the
        one that made the team (its workers are not there) the section runs on this thread."""
        if sec.workers is None or os.getpid() != self._pid:
            _run_here(sec.programs)
            return
        sh, raised = self._sh, self._raised
        for s in sec.signals:  # each signal is raised once per section: its count after this one
            raised[s] += 1
        jobs, post = sh.jobs_np, sh.post
        for k, base, words, waits in sec.workers:
            jobs[base : base + 4 * _OPS] = words
            for at, s in waits:
                jobs[at] = raised[s]
            post[2 * k]()
            if sh.parked[k]:
                sh.events[k].set()
        try:
            for op, c, s in sec.host:
                if op == "call":
                    c()
                elif op == "signal":
                    post[c]()
                else:
                    self._wait_line(c, raised[s])
        finally:
            for k, *_ in sec.workers:
                self._wait_line(2 * k + 1, sh.want_np[(2 * k + 1) * _LINE] + 1)

    def _wait_line(self, line: int, target: int) -> None:
        """Spin (natively, no GIL held) until flag ``line`` reaches ``target``."""
        sh = self._sh
        at = line * _LINE
        sh.want_np[at] = target
        wait = sh.wait[line]
        wait()
        while not sh.ok_np[at]:
            wait()

    def close(self) -> None:
        """Stop the workers (they end at their next wake-up; the team is not usable after)."""
        _stop(self._sh)


__all__ = ["CpuTeam", "team_post", "team_serve", "team_wait"]
