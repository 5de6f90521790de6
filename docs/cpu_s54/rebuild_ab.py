"""Session 54's rebuild A/B: two Simulations that differ in class switches, set on the instance, in one process from
the same discharge state of the seed hopper (or CONFIG), STEPS steps each in turn, ROUNDS rounds, the order
alternating; each arm's rebuilds are timed too (host wall time of Simulation._rebuild). ARM_A and ARM_B are
comma-separated NAME=0|1 switches of Simulation:

- SPLIT_REBUILD (change 111): the rebuild's gather into cell order (``reorder``) and ``list_span`` on the CPU threads;
- RETARGET (change 112): a pooled CPU launch whose integers or size changed keeps its direct call, set in place;
- POOL_ONCE (change 113): the rebuild's serial launches from the launch pool on the CPU too;
- SEARCH_RUNS (change 114): the pair search visits a run of cells along x as one range of rows.

    python3 docs/cpu_s54/rebuild_ab.py ARM_A ARM_B [THREADS] [ROUNDS] [STEPS] [CONFIG]

e.g. ``SPLIT_REBUILD=0 SPLIT_REBUILD=1 2 12 1000``. The ratio is A's step over B's.

The state: the fill falls and packs for 20,000 steps with the gate shut, then the gate is open for 5,000 steps.
"""

import sys
import time

import numpy as np
import warp as wp

from warpdem.config import default_config_path, load_config
from warpdem.engine import checkpoint as ckpt
from warpdem.run import build_simulation

wp.config.quiet = True


def switches(text: str) -> dict:
    out = {}
    for item in filter(None, text.split(",")):
        name, value = item.split("=")
        if name not in ("SPLIT_REBUILD", "RETARGET", "POOL_ONCE", "SEARCH_RUNS"):
            raise SystemExit(f"unknown switch {name!r}: SPLIT_REBUILD, RETARGET, POOL_ONCE or SEARCH_RUNS")
        out[name] = value == "1"
    return out


arms = {"0": switches(sys.argv[1]), "1": switches(sys.argv[2])}
thr = int(sys.argv[3]) if len(sys.argv) > 3 else 2
rounds = int(sys.argv[4]) if len(sys.argv) > 4 else 12
steps = int(sys.argv[5]) if len(sys.argv) > 5 else 1000
scene = sys.argv[6] if len(sys.argv) > 6 else default_config_path()
cfg = load_config(scene, ['numerics.device="cpu"', f"numerics.cpu_threads={thr}"])
sim, geom = build_simulation(cfg, device="cpu")
sim.advance(20000)  # (the fill falls and packs)
sim.set_wall_active("gate", False)  # (as warpdem.run opens it)
sim.advance(5000)  # (the discharge under way)
path = sim.checkpoint("/tmp/rebuild_ab.npz")
sims, rb = {}, {"0": [0.0, 0], "1": [0.0, 0]}
for arm in ("0", "1"):  # 0: A, 1: B
    sims[arm] = s = build_simulation(cfg, device="cpu")[0]
    for name, value in arms[arm].items():
        setattr(s, name, value)
    ckpt.restore(s, path)
    s.advance(200)

    def timed(f=s._rebuild, acc=rb[arm]):
        t0 = time.perf_counter()
        f()
        acc[0] += time.perf_counter() - t0
        acc[1] += 1

    s._rebuild = timed
t = {"0": [], "1": []}
for r in range(rounds):
    for arm in ("0", "1") if r % 2 == 0 else ("1", "0"):
        s = sims[arm]
        t0 = time.perf_counter()
        s.advance(steps)
        t[arm].append((time.perf_counter() - t0) / steps * 1e6)
a, b = np.array(t["0"]), np.array(t["1"])
r0, r1 = (rb[k][0] / max(rb[k][1], 1) * 1e6 for k in ("0", "1"))
print(f"{cfg.scene.name} n={sims['1'].n} threads={thr}: A {sys.argv[1]} median {np.median(a):.1f} us a step "
      f"(rebuild {r0:.0f} us, {rb['0'][1]}), B {sys.argv[2]} {np.median(b):.1f} us (rebuild {r1:.0f} us, "
      f"{rb['1'][1]}); step ratio (A / B) median {np.median(a / b):.3f} [{np.min(a / b):.3f}, {np.max(a / b):.3f}], "
      f"{int((a > b).sum())} of {rounds} rounds above 1, over {rounds} rounds of {steps} steps")
assert sims["0"].positions().tobytes() == sims["1"].positions().tobytes()  # (the same run)
