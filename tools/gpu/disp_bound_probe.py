"""Session 55's open CUDA failure of change 97 (opt-in, ``WARPDEM_DISP_BOUND=1``): on an H200,
tests/verification/test_disp_bound.py::test_the_bound_bounds_every_displacement[cuda:0] found the slots' bound at
exactly 2x the path the test sums (7.04e-5 against 3.52e-5 m) a step after a rebuild; the lower bound (every
row's |x - x_ref| <= its bound) held. This prints, step by step over the silo of that test, the rebuild count, the
largest row displacement of the step, the largest slot and the summed path, and the launches of ``integrate``, so
that the step where the bound gains the extra share can be seen.

    WARPDEM_DISP_BOUND=1 python3 tools/gpu/disp_bound_probe.py --device cuda:0 --steps 60
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=60)
    a = ap.parse_args()
    os.environ.setdefault("WARPDEM_DISP_BOUND", "1")
    from tests.verification.test_queued_output import _silo

    sim, _ = _silo(a.device, queue_output=False, store=False)
    cuda = sim.device.is_cuda
    path = None
    print("step rebuilds integrate max|dx| slot_max path ratio")
    for _ in range(a.steps):
        x0, rb, n_int = sim.positions(), sim.rebuild_count, sim.launched["integrate"]
        sim.advance(1)
        x = sim.positions()
        g = np.arange(sim.n) >> 5 if cuda else np.arange(sim.n)
        b = sim._dslots.numpy().view(np.float32)[g].astype(np.float64)
        if sim.rebuild_count != rb:
            path = 0.0
            print(sim.step_count, sim.rebuild_count, sim.launched["integrate"] - n_int, "rebuild", b.max())
            continue
        dx = np.sqrt(((x - x0) ** 2).sum(1)).max() if x.shape == x0.shape else float("nan")
        if path is not None:
            path = (path + dx) * (1 + 1e-5)
        print(sim.step_count, sim.rebuild_count, sim.launched["integrate"] - n_int, f"{dx:.4g}", f"{b.max():.4g}",
              None if path is None else f"{path:.4g}", None if not path else f"{b.max() / path:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
