"""The seed hopper's discharge on the CPU, warpdem alone (session 59's A/B of change 116, one tree a process).

10,000 steps from tools/compare_lammps.py's state (9608 grains at t = 2.5 s), as that tool's warpdem side runs them.
Prints one JSON line: particle-steps/s, the grains left and the rebuilds (the same run gives the same two).

    PYTHONPATH=<tree> python3 docs/cpu_s59/hopper_ab.py THREADS on|off [STATE.npz]
"""

import json
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "tools"))
import compare_lammps  # noqa: E402  (tools/ is not a package)


def main(threads: int, books: bool, state: str = "/tmp/hop/state.npz") -> dict:
    st = {k: (v.item() if v.shape == () else v) for k, v in np.load(state, allow_pickle=True).items()}
    r = compare_lammps.run_warpdem_hopper(st, 10000, threads, books)
    return {"threads": threads, "books": books, "pss": r["particle_steps_per_s"], "n_end": r["n_end"],
            "rebuilds": r["rebuilds"]}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]), sys.argv[2] == "on", *sys.argv[3:4])))
