"""Change 114's rebuild A/B (session 54): one Simulation at the seed hopper's discharge state, rebuilt again and again
(the same rows each time) with Simulation.SEARCH_RUNS off and on in alternating rounds; the pair search's count and
fill passes (their blocks on the CPU threads) and the whole rebuild timed on the host, medians over ROUNDS x REPS.

    python3 docs/cpu_s54/search_runs_micro.py [THREADS] [ROUNDS] [REPS] [CONFIG]
"""

import sys
import time

import numpy as np
import warp as wp

from warpdem.config import default_config_path, load_config
from warpdem.run import build_simulation

wp.config.quiet = True
thr = int(sys.argv[1]) if len(sys.argv) > 1 else 2
rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 10
reps = int(sys.argv[3]) if len(sys.argv) > 3 else 20
scene = sys.argv[4] if len(sys.argv) > 4 else default_config_path()
cfg = load_config(scene, ['numerics.device="cpu"', f"numerics.cpu_threads={thr}"])
sim, geom = build_simulation(cfg, device="cpu")
sim.advance(20000)  # (the fill falls and packs)
sim.set_wall_active("gate", False)
sim.advance(5000)  # (the discharge under way)
times = {False: {"count": [], "fill": [], "rebuild": []}, True: {"count": [], "fill": [], "rebuild": []}}
label = [None]
search_call, run_parallel = sim._search_call, sim._run_parallel
now = {}


def tagged_search_call(name, key, inputs, dim):
    label[0] = key.split(".")[0]
    return search_call(name, key, inputs, dim)


def timed_parallel(calls):
    t0 = time.perf_counter()
    run_parallel(calls)
    now[label[0]] = now.get(label[0], 0.0) + time.perf_counter() - t0


sim._search_call, sim._run_parallel = tagged_search_call, timed_parallel
lists = None
for r in range(rounds):
    for runs in (False, True) if r % 2 == 0 else (True, False):
        sim.SEARCH_RUNS = runs
        for _ in range(reps):
            now.clear()
            t0 = time.perf_counter()
            sim._rebuild()
            times[runs]["rebuild"].append(time.perf_counter() - t0)
            times[runs]["count"].append(now.get("pair_search@0", np.nan))
            times[runs]["fill"].append(now.get("pair_search@1", np.nan))
        got = (sim.pair_start.numpy()[: sim.n + 1].tobytes(), sim.pj.numpy()[: sim.pair_start.numpy()[sim.n]].tobytes())
        lists = lists or got
        assert got == lists  # (the same list either way)
out = {runs: {k: np.median(v) * 1e6 for k, v in t.items()} for runs, t in times.items()}
print(f"{cfg.scene.name} n={sim.n} pairs={sim.n_pairs} threads={thr}, {rounds} x {reps} rebuilds each, medians [us]:")
print("| part | cell by cell | runs (change 114) | ratio |")
print("|---|---|---|---|")
for k in ("count", "fill", "rebuild"):
    print(f"| {k} | {out[False][k]:.0f} | {out[True][k]:.0f} | {out[False][k] / out[True][k]:.3f} |")
