"""Issue 6: CPU and CUDA agree on a short run within a stated tolerance.

The dense run of tests/verification/test_precision_determinism.py (400 discs 0.5 % tighter than
touching, ~1000 contacts loaded from the first step, 100 steps), on ``cpu`` and on ``cuda:0`` at
the same precision. The two devices run the same source; they differ only in the order the
float atomics sum the contact forces (any order on CUDA) and in how the compilers contract
multiply-adds, i.e. by rounding: the same error model as float32 against float64 there, with
u = eps/2 of the precision run: positions rounded each step (random walk sqrt(S) u L) and a
force noise kn u L per contact, moving a particle by (omega dt)^2 S^(3/2) sqrt(z) u L over S
steps. Tolerance 4x the estimate (the float32-float64 comparison measured 0.9x of it on CPU).
Needs a GPU: skipped where there is none (run it on the GPU machine)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from tests.verification.helpers import EPS32, state
from tests.verification.test_precision_determinism import _dense_scene, _run

EPS = {"float32": EPS32, "float64": float(np.finfo(np.float64).eps)}


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device (runs on the GPU machine)")
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_cpu_and_cuda_agree_on_a_short_dense_run(precision):
    steps = 100
    a, b = _run("cpu", precision, steps), _run("cuda:0", precision, steps)
    xa, _, _ = state(a)
    xb, _, _ = state(b)
    sc, x0 = _dense_scene()
    assert a.step_count == b.step_count == steps and a.dt == b.dt
    assert a.diagnostics()["contacts"] > 500, "dense: the contact network is loaded"
    u, size = 0.5 * EPS[precision], float(np.max(np.abs(x0)))
    wdt = math.sqrt(sc.contact.kn / float(sc.mass.min())) * a.dt
    est = (math.sqrt(steps) + wdt**2 * steps**1.5 * math.sqrt(6.0)) * u * size
    dx = float(np.max(np.abs(xa - xb)))
    assert dx <= 4.0 * est, f"cpu - cuda ({precision}): {dx:.3g} m > {4 * est:.3g} m"
    # meaningful: the run moved the particles far more than the tolerance
    assert float(np.max(np.abs(xa - x0))) > 100 * 4.0 * est
