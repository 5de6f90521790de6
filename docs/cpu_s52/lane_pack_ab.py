import time, sys, os
import numpy as np
from warpdem.bench import build
thr = int(sys.argv[1]); n = int(sys.argv[2]); dim = int(sys.argv[3]); books = sys.argv[4] == "1"
sims = {}
for lp in ("0", "1"):
    os.environ["WARPDEM_LANE_PACK"] = lp
    sims[lp] = build(dim, n, "cpu", "float32", force_pass="lanes", cpu_threads=thr, rebuild_every=20, track_energy=books)
    sims[lp].advance(300)
    assert sims[lp].features.lane_pack == (lp == "1")
t = {"0": [], "1": []}
for r in range(12):
    for lp in (("0", "1") if r % 2 == 0 else ("1", "0")):
        s = sims[lp]
        t0 = time.perf_counter(); s.advance(400); t[lp].append((time.perf_counter() - t0) / 400 * 1e6)
a, b = np.array(t["0"]), np.array(t["1"])
print(f"dim {dim} n={n} threads={thr} books={books}: unfused median {np.median(a):.1f} us, fused {np.median(b):.1f} us, "
      f"ratio (unfused/fused) median {np.median(a/b):.3f} [{np.min(a/b):.3f}, {np.max(a/b):.3f}]")
