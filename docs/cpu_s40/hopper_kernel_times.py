"""Session 40: where one CPU thread's time goes on the seed hopper's discharge (tools/compare_lammps.py's state,
/tmp/hop/state.npz: --flow-s 1.0, about 9,700 grains), with the energy books on and off. Each launch of the
Simulation is timed on the host (a CPU kernel runs in the launching thread, so the wall time of a launch is the
kernel's); the two untimed steps before the loop are left out.
Run: python3 docs/cpu_s40/hopper_kernel_times.py [STEPS] (default 4000)."""
import collections
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
import warp as wp  # noqa: E402

wp.config.quiet = True
from tools.compare_lammps import hopper_state, run_warpdem_hopper  # noqa: E402
from warpdem.engine import simulation  # noqa: E402

T: dict[str, float] = collections.defaultdict(float)
C: collections.Counter = collections.Counter()


def timed(fname: str) -> None:
    orig = getattr(simulation.Simulation, fname)

    def f(self, name, *a, **k):
        t = time.perf_counter()
        r = orig(self, name, *a, **k)
        if self.step_count < 2:  # (the two untimed steps: first launches, module loads)
            return r
        T[name] += time.perf_counter() - t
        C[name] += 1
        return r

    setattr(simulation.Simulation, fname, f)


timed("_launch")
timed("_launch_hot")
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 4000
st = hopper_state("/tmp/hop/state.npz", 1.0)
for books in ("on", "off"):
    T.clear()
    C.clear()
    r = run_warpdem_hopper(st, steps, 1, books == "on")
    print(f"books {books}: {r['particle_steps_per_s']:.4g} particle-steps/s, loop {r['loop_s']:.3f} s, "
          f"{r['rebuilds']} rebuilds in {steps} steps")
    print(f"  {'launch':24s} {'calls':>7s} {'ms':>9s} {'us/call':>9s} {'% loop':>7s}")
    for k, v in sorted(T.items(), key=lambda kv: -kv[1])[:10]:
        print(f"  {k:24s} {C[k]:7d} {1e3 * v:9.1f} {1e6 * v / C[k]:9.1f} {100 * v / r['loop_s']:7.1f}")
