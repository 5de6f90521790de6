"""How much energy a grain takes with it when it leaves the domain while in contact (session 36).

A grain that leaves is given the radius GONE_RADIUS at once, so every contact it had ends in
that step. Its tangential (and rolling) spring is booked as released, but the normal spring's
elastic energy leaves the elastic book without entering any other: energy_total_J drops by it.
This probe steps a hopper scene in chunks of K steps after the gate opens and splits the change
of energy_total_J between chunks in which grains were removed and chunks in which none were.
The excess of the first over the second's per-chunk mean is the energy the cut contacts took.

    python3 docs/cpu_s36/cut_energy.py CONFIG [K] [OUT.json]
"""

import json
import sys

import numpy as np

from warpdem.config import load_config
from warpdem.run import build_simulation

cfg = load_config(sys.argv[1])
k_steps = int(sys.argv[2]) if len(sys.argv) > 2 else 20
sim, geom = build_simulation(cfg, device="cpu")
sim.advance(int(0.5 / sim.dt))  # settle
sim.set_wall_active("gate", False)
sim.advance(1, store=True)
e_prev = e0 = sim.diagnostics()["energy_total_J"]
d_rm, d_no = [], []
while sim.time < 1.2 and sim.n > 0:
    r0 = sim.removed_count
    sim.advance(k_steps, store=True)
    d = sim.diagnostics()
    (d_rm if sim.removed_count > r0 else d_no).append(d["energy_total_J"] - e_prev)
    e_prev = d["energy_total_J"]
d_rm, d_no = np.array(d_rm), np.array(d_no)
excess = float(d_rm.sum() - d_rm.size * d_no.mean())
diss = d["damping_dissipated_J"] + d["friction_dissipated_J"]
out = {
    "config": sys.argv[1], "precision": cfg.numerics.precision, "dt_s": sim.dt, "chunk_steps": k_steps,
    "removed": sim.removed_count, "drift_J": e_prev - e0, "dissipated_J": diss,
    "chunks_with_removals": int(d_rm.size), "their_dE_J": float(d_rm.sum()),
    "chunks_without": int(d_no.size), "their_dE_J_mean": float(d_no.mean()),
    "cut_energy_estimate_J": excess, "cut_energy_over_dissipated": excess / diss,
    "drift_over_dissipated": (e_prev - e0) / diss,
}
for key, val in out.items():
    print(f"{key:28s} {val}")
if len(sys.argv) > 3:
    with open(sys.argv[3], "w") as fh:
        json.dump(out, fh, indent=1)
