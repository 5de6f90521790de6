"""Where the seed hopper's CPU discharge step goes (session 35): host timers around Simulation methods.

Runs ``tools/compare_lammps.py``'s warpdem side of ``--scene hopper`` (10,000 steps of the flowing state) with
each named method wrapped in a timer; on the CPU every launch returns when its kernel is done, so a method's
time is its kernels' time plus its host work. Environment: STATE (the flowing state, .npz; made if missing),
THREADS (2), BOOKS (1: the energy books on), METHODS (space-separated method names),
SEARCH_ROWS_PER_THREAD and INTEGRATE_ROWS_PER_THREAD (Simulation's thresholds for threading the rebuild's searches
and integrate; a large value runs them on one thread).

    python3 docs/cpu_s35/hprof.py
    METHODS="_rebuild _rebuild_count _rebuild_fill _plan_chunks _build_list" python3 docs/cpu_s35/hprof.py
"""

from __future__ import annotations

import collections
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import compare_lammps as cl  # noqa: E402

from warpdem.engine import simulation as S  # noqa: E402

METHODS = "_integrate _forces _rebuild _read_flag _read_status _drain_events"


def main() -> None:
    books = os.environ.get("BOOKS", "1") == "1"
    threads = int(os.environ.get("THREADS", "2"))
    total: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()

    def wrap(name: str) -> None:
        f = getattr(S.Simulation, name)

        def timed(self, *a, **k):
            t0 = time.perf_counter()
            try:
                return f(self, *a, **k)
            finally:
                total[name] += time.perf_counter() - t0
                calls[name] += 1

        setattr(S.Simulation, name, timed)

    for m in os.environ.get("METHODS", METHODS).split():
        wrap(m)
    for attr in ("SEARCH_ROWS_PER_THREAD", "INTEGRATE_ROWS_PER_THREAD"):  # the threads' thresholds, to try others
        if attr in os.environ:
            setattr(S.Simulation, attr, int(os.environ[attr]))
    st = cl.hopper_state(os.environ.get("STATE", "/tmp/hop/state.npz"), 1.0)
    r = cl.run_warpdem_hopper(st, 10000, threads, books)
    print(r["label"], f"{r['particle_steps_per_s']:.3e}", f"loop {r['loop_s']:.2f} s", "rebuilds", r["rebuilds"])
    for k in sorted(total, key=total.get, reverse=True):
        print(f"{k:22s} {calls[k]:7d} calls {total[k]:8.3f} s {1e6 * total[k] / max(calls[k], 1):9.1f} us/call "
              f"{100 * total[k] / r['loop_s']:5.1f} %")


if __name__ == "__main__":
    main()
