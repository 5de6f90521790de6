"""Change 110's A/B (session 53): the lane pass's wall rows run on its threads in its section
(Simulation.FUSED_WALLS) against after it on the host's thread (both over change 109's row list), on the quick
start's seed hopper (12,000 discs, its five walls; two threads), both Simulations in one process from the same
state, STEPS steps each in turn, ROUNDS rounds (order alternating).
The state: the fill settled for SETTLE steps with the gate shut, then the gate open for OPEN steps (discharge).

    python3 docs/cpu_s53/fused_walls_ab.py [THREADS] [ROUNDS] [STEPS] [CONFIG]

CONFIG (default: the seed hopper) is any hopper config with a gate.
"""

import os
import sys
import time

import numpy as np
import warp as wp

from warpdem.config import default_config_path, load_config
from warpdem.engine import checkpoint as ckpt
from warpdem.run import build_simulation

wp.config.quiet = True
thr = int(sys.argv[1]) if len(sys.argv) > 1 else 2
assert thr >= 2, "change 110 needs the CPU threads"
rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 12
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
scene = sys.argv[4] if len(sys.argv) > 4 else default_config_path()
cfg = load_config(scene, ['numerics.device="cpu"', f"numerics.cpu_threads={thr}"])
os.environ["WARPDEM_WALL_ROWS"] = "1"
sim, geom = build_simulation(cfg, device="cpu")
sim.advance(20000)  # (the fill falls and packs)
sim.set_wall_active("gate", False)  # (as warpdem.run opens it)
sim.advance(5000)  # (the discharge under way)
path = sim.checkpoint("/tmp/wall_rows_ab.npz")
sims = {}
for wr in ("0", "1"):
    sims[wr] = s = build_simulation(cfg, device="cpu")[0]
    s.FUSED_WALLS = wr == "1"
    ckpt.restore(s, path)
    s.advance(200)
t = {"0": [], "1": []}
for r in range(rounds):
    for wr in ("0", "1") if r % 2 == 0 else ("1", "0"):
        s = sims[wr]
        t0 = time.perf_counter()
        s.advance(steps)
        t[wr].append((time.perf_counter() - t0) / steps * 1e6)
a, b = np.array(t["0"]), np.array(t["1"])
print(f"{cfg.scene.name} n={sims['1'].n} threads={thr} wall rows {sims['1']._wrows_m} "
      f"{[w.shape[0] for w in sims['1']._wrows_t]}: after median {np.median(a):.1f} us a step, in the section "
      f"{np.median(b):.1f} us; ratio (after / in the section) median "
      f"{np.median(a / b):.3f} "
      f"[{np.min(a / b):.3f}, {np.max(a / b):.3f}] over {rounds} rounds of {steps} steps")
assert sims["0"].positions().tobytes() == sims["1"].positions().tobytes()  # (the same run)
