"""Host timers around _forces and _integrate on the bench packing (2D, 12k, cpu, one thread, auto pass)."""
import sys, time, json
import warp as wp
wp.config.log_level = wp.LOG_WARNING
wp.init()
from warpdem.bench import build
books = sys.argv[1] == "on"
sim = build(2, 12000, "cpu", "float32", track_energy=books, force_pass="auto", cpu_threads=1, rebuild_every=20)
print("pass", sim.force_pass if hasattr(sim, "force_pass") else "?", file=sys.stderr)
sim.advance(200)
acc = {"f": 0.0, "i": 0.0}
of, oi = sim._forces, sim._integrate
def f(*a, **k):
    t = time.perf_counter(); of(*a, **k); acc["f"] += time.perf_counter() - t
def i(*a, **k):
    t = time.perf_counter(); oi(*a, **k); acc["i"] += time.perf_counter() - t
sim._forces, sim._integrate = f, i
t0 = time.perf_counter()
sim.advance(1000)
w = time.perf_counter() - t0
print(json.dumps({"books": books, "forces_us": acc["f"] * 1e3, "integrate_us": acc["i"] * 1e3, "step_us": w * 1e3}))
