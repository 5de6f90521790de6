"""Changes 109 and 110's A/B (session 53), both Simulations in one process from the same state, STEPS steps each in
turn, ROUNDS rounds (order alternating), on the quick start's seed hopper (12,000 discs, its five walls) or CONFIG:

- MODE ``rows`` (change 109): the lane pass's walls-only pass over its row list (WARPDEM_WALL_ROWS=1) against the
  pass over every row (0), both after the lane section on the host's thread (Simulation.FUSED_WALLS off: change
  110's measurements ran after these, with it on by default);
- MODE ``fused`` (change 110, two threads or more): the row list on the lane pass's threads in its section
  (FUSED_WALLS on) against after it on the host's thread (off).

The state: the fill falls and packs for 20,000 steps with the gate shut, then the gate is open for 5,000 steps.

    python3 docs/cpu_s53/walls_ab.py MODE [THREADS] [ROUNDS] [STEPS] [CONFIG]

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
mode = sys.argv[1]
if mode not in ("rows", "fused"):
    raise SystemExit(f"MODE must be 'rows' or 'fused', got {mode!r}")
thr = int(sys.argv[2]) if len(sys.argv) > 2 else 2
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 12
steps = int(sys.argv[4]) if len(sys.argv) > 4 else 1000
scene = sys.argv[5] if len(sys.argv) > 5 else default_config_path()
if mode == "fused" and thr < 2:
    raise SystemExit("MODE fused needs the CPU threads: THREADS >= 2")
cfg = load_config(scene, ['numerics.device="cpu"', f"numerics.cpu_threads={thr}"])
os.environ["WARPDEM_WALL_ROWS"] = "1"
sim, geom = build_simulation(cfg, device="cpu")
sim.advance(20000)  # (the fill falls and packs)
sim.set_wall_active("gate", False)  # (as warpdem.run opens it)
sim.advance(5000)  # (the discharge under way)
path = sim.checkpoint("/tmp/walls_ab.npz")
sims = {}
for arm in ("0", "1"):  # 0: without the change, 1: with it
    if mode == "rows":
        os.environ["WARPDEM_WALL_ROWS"] = arm
    sims[arm] = s = build_simulation(cfg, device="cpu")[0]
    s.FUSED_WALLS = mode == "fused" and arm == "1"
    ckpt.restore(s, path)
    assert s.features.wall_rows == (mode == "fused" or arm == "1")
    s.advance(200)
t = {"0": [], "1": []}
for r in range(rounds):
    for arm in ("0", "1") if r % 2 == 0 else ("1", "0"):
        s = sims[arm]
        t0 = time.perf_counter()
        s.advance(steps)
        t[arm].append((time.perf_counter() - t0) / steps * 1e6)
a, b = np.array(t["0"]), np.array(t["1"])
what = ("every row", "row list") if mode == "rows" else ("after", "in the section")
print(f"{cfg.scene.name} n={sims['1'].n} threads={thr} wall rows {sims['1']._wrows_m} "
      f"{[w.shape[0] for w in sims['1']._wrows_t]}: {what[0]} median {np.median(a):.1f} us a step, {what[1]} "
      f"{np.median(b):.1f} us; ratio ({what[0]} / {what[1]}) median {np.median(a / b):.3f} "
      f"[{np.min(a / b):.3f}, {np.max(a / b):.3f}] over {rounds} rounds of {steps} steps")
assert sims["0"].positions().tobytes() == sims["1"].positions().tobytes()  # (the same run)
