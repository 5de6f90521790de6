"""Change 108's A/B (session 52): the lane pass with integrate writing its records (WARPDEM_LANE_PACK=1) against the
packing pass before every lane pass (0), both Simulations in one process, 400 steps each in turn, 12 rounds.

    python3 docs/cpu_s52/lane_pack_ab.py THREADS N DIM BOOKS(0|1)
"""

import os
import sys
import time

import numpy as np

from warpdem.bench import build

thr, n, dim, books = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
sims = {}
for lp in ("0", "1"):
    os.environ["WARPDEM_LANE_PACK"] = lp
    sims[lp] = build(dim, n, "cpu", "float32", force_pass="lanes", cpu_threads=thr, rebuild_every=20,
                     track_energy=books)
    sims[lp].advance(300)
    assert sims[lp].features.lane_pack == (lp == "1")
t = {"0": [], "1": []}
for r in range(12):
    for lp in ("0", "1") if r % 2 == 0 else ("1", "0"):
        s = sims[lp]
        t0 = time.perf_counter()
        s.advance(400)
        t[lp].append((time.perf_counter() - t0) / 400 * 1e6)
a, b = np.array(t["0"]), np.array(t["1"])
print(f"dim {dim} n={n} threads={thr} books={books}: unfused median {np.median(a):.1f} us, "
      f"fused {np.median(b):.1f} us, "
      f"ratio (unfused/fused) median {np.median(a / b):.3f} [{np.min(a / b):.3f}, {np.max(a / b):.3f}]")
