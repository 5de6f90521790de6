"""Host timers around ``Simulation._forces`` and ``_integrate`` on the bench packing (session 59's books probes).

2D, 12,000 discs, the CPU, one thread, the pass a run takes (the lane pass), a rebuild forced every 20 steps; 200
steps untimed, then 1000 timed. Prints one JSON line: the force pass, integrate and the whole step in us a step.

    PYTHONPATH=<tree> python3 docs/cpu_s59/books_timer.py on|off
"""

import json
import sys
import time

import warp as wp

from warpdem.bench import build


def main(books: bool) -> dict:
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    sim = build(2, 12000, "cpu", "float32", track_energy=books, force_pass="auto", cpu_threads=1, rebuild_every=20)
    sim.advance(200)
    acc = {"f": 0.0, "i": 0.0}
    forces, integrate = sim._forces, sim._integrate

    def timed_forces(*a, **k):
        t = time.perf_counter()
        forces(*a, **k)
        acc["f"] += time.perf_counter() - t

    def timed_integrate(*a, **k):
        t = time.perf_counter()
        integrate(*a, **k)
        acc["i"] += time.perf_counter() - t

    sim._forces, sim._integrate = timed_forces, timed_integrate
    t0 = time.perf_counter()
    sim.advance(1000)
    wall = time.perf_counter() - t0
    return {"books": books, "forces_us": acc["f"] * 1e3, "integrate_us": acc["i"] * 1e3, "step_us": wall * 1e3}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1] == "on")))
