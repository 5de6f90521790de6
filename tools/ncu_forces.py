"""A few uncaptured steps of the benchmark packing, for a kernel profiler (issue 8).

``warpdem bench``'s scene (``warpdem.bench.build``) with CUDA graphs off, settled by ``--warm`` steps, then
``--steps`` more, each kernel an ordinary launch that Nsight Compute can pick out by name::

    ncu -k regex:forces --launch-skip 2 --launch-count 1 --set full -o forces2d \
        python3 tools/ncu_forces.py --dim 2 --n 1000000

Prints the packing's particle count and pair-list entries per particle (what a profile's bytes are per).
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def run(dim: int, n: int, device: str, precision: str = "float32", force_pass: str | None = None, warm: int = 20,
        steps: int = 6, track_energy: bool = True) -> dict:
    """Build the packing, run ``warm`` then ``steps`` steps with graphs off; what the profiled launches were of."""
    import warp as wp

    from warpdem.bench import build

    sim = build(dim, n, device, precision, graphs=False, force_pass=force_pass, track_energy=track_energy)
    sim.advance(warm)
    wp.synchronize_device(device)
    sim.advance(steps)
    wp.synchronize_device(device)
    return {"n": sim.n, "force_pass": sim.force_pass, "pairs": int(sim.n_pairs), "launched": dict(sim.launched),
            "graph_captures": int(getattr(sim, "graph_captures", 0))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--n", type=int, default=1_000_000)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--force-pass", default=None, choices=(None, "scatter", "gather", "pairs", "full"))
    p.add_argument("--warm", type=int, default=20, help="steps before the profiled ones")
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--energy", choices=("on", "off"), default="on", help="energy books (as warpdem bench --energy)")
    a = p.parse_args()
    import warp as wp

    wp.config.quiet = True
    r = run(a.dim, a.n, a.device, a.precision, a.force_pass, a.warm, a.steps, a.energy == "on")
    print(f"n {r['n']}  force pass {r['force_pass']}  pair-list entries {r['pairs']} "
          f"({r['pairs'] / max(r['n'], 1):.2f} a particle)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
