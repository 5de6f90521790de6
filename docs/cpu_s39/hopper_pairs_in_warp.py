"""Session 39, change 88: how much of the seed hopper's flowing packing the warp hand-over reaches. The hand-over
takes a pair whose partner is 1-3 rows on in the owner's warp (kernels.warp_merge2); the bench lattice has 56 % of
its pairs so. This counts the same on the seed hopper 1.05 s after the gate opened (tools/compare_lammps.py's
state, /tmp/hop/state.npz: --flow-s 1.0, about 9,700 grains, polydisperse), in the cell-sorted order after a
rebuild, over the half list and over its touching pairs. Run: python3 docs/cpu_s39/hopper_pairs_in_warp.py
[STATE.npz]."""
import dataclasses
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
import warp as wp  # noqa: E402

wp.config.quiet = True
from tools.compare_lammps import SEED_CONFIG, hopper_state  # noqa: E402
from warpdem.config import load_config  # noqa: E402
from warpdem.engine import Simulation  # noqa: E402
from warpdem.run import build_simulation  # noqa: E402

st = hopper_state(sys.argv[1] if len(sys.argv) > 1 else "/tmp/hop/state.npz", 1.0)  # (the tool's --flow-s)
cfg = load_config(SEED_CONFIG, ["output.progress=false", "output.dir=" + tempfile.mkdtemp()])
proto, _ = build_simulation(cfg, device="cpu")
scene = dataclasses.replace(proto.scene, radius=np.asarray(st["radius"], float),
                            walls=tuple(w for w in proto.scene.walls if w.name != "gate"))
sim = Simulation(scene, st["position"], st["velocity"], np.ravel(st["spin"]), device="cpu",
                 precision=str(st["precision"]), dt=float(st["dt_s"]), skin=float(st["skin_m"]))
for steps in (0, 200, 400):
    sim.advance(steps)
    n = sim.n
    start = sim.pair_start.numpy()[: n + 1]
    i = np.repeat(np.arange(n), np.diff(start))
    j = sim.pj.numpy()[start[0]: start[n]]
    x, r = sim.positions(), sim.rad.numpy()[:n]
    d = x[i] - x[j]
    touch = np.einsum("ij,ij->i", d, d) < (r[i] + r[j]) ** 2
    gap = j - i
    hand = (gap >= 1) & (gap <= 3) & (i % 32 + gap < 32)
    same = (i // 32) == (j // 32)
    print(f"step {sim.step_count}: {n} grains, {len(i)} pairs in the list ({touch.sum()} touching); handed over: "
          f"{hand.mean():.3f} of the list, {hand[touch].mean():.3f} of the touching pairs; partner in the owner's "
          f"warp at all: {same[touch].mean():.3f}; by gap 1 / 2 / 3: "
          + " / ".join(f"{((gap == g) & hand)[touch].mean():.3f}" for g in (1, 2, 3)))
