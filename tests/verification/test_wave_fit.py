"""Issue 8, change 101 on CUDA: the plain force pass compiled with the register cap that
:func:`warpdem.engine.kernels.wave_fit_cap` picks (``WARPDEM_WAVE_FIT=1``) computes the same contacts.

The cap changes which values ptxas keeps in registers and which it spills, not the arithmetic; but the packed
scatter pass adds the partner terms by float atomics (not in Warp's deterministic mode, which turns the packing
off and with it the cap), so two runs agree to the atomics' rounding, not to the bit. The CPU has no registers to
cap: there the rule and its switches are tested in tests/unit/test_wave_fit.py."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.bench import build
from warpdem.engine.kernels import wave_fit_cap

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)))


def test_the_capped_pass_runs_the_same_contacts(device, monkeypatch):
    """Two runs of the default pass measure the atomics' noise; the capped run is within ten times it (and a few
    float32 ulps of the largest value) of the first, in positions, velocities and kinetic energy."""
    if device == "cpu":
        pytest.skip("a register cap is CUDA's (the CPU's rule: tests/unit/test_wave_fit.py)")
    import warp as wp

    runs = {}
    for key, on in (("a", "0"), ("a2", "0"), ("b", "1")):
        monkeypatch.setenv("WARPDEM_WAVE_FIT", on)
        sim = build(2, 100_000, device, "float32", rebuild_every=20)
        want = wave_fit_cap(sim.n, wp.get_device(device).sm_count) if on == "1" else 0
        assert sim.features.forces_cap == want
        sim.advance(100, store=True)
        runs[key] = (sim.positions(), sim.velocities(), sim.diagnostics()["kinetic_energy_J"])
    (xa, va, ka), (xa2, va2, ka2), (xb, vb, kb) = runs["a"], runs["a2"], runs["b"]
    ulp = 2.0 ** -23
    assert _gap(xb, xa) <= 10 * _gap(xa2, xa) + 4 * ulp * float(np.max(np.abs(xa)))
    assert _gap(vb, va) <= 10 * _gap(va2, va) + 4 * ulp * float(np.max(np.abs(va)))
    assert abs(kb - ka) <= 10 * abs(ka2 - ka) + 1e-5 * ka
