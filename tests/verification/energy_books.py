"""The energy-balance check shared by the feature tests of issue 7 (Hertz-Mindlin, local damping,
rolling resistance, moving walls): run a scene in chunks with stored diagnostics and compare
``energy_total_J`` (kinetic + rotational + gravitational + elastic + every dissipation book +
carried out - brought in, see ``Simulation.diagnostics``) with its initial value.

Tolerance (the issue's target, as in tests/verification/test_packing.py): 1 % of the energy
dissipated by the end of the run, at every sample; the books are step-centred, so their error is
O(dt^2) per unit of dissipated energy.
"""

from __future__ import annotations

import numpy as np

from warpdem.engine import Simulation

DISSIPATION_KEYS = ("damping_dissipated_J", "friction_dissipated_J")


def books(sim: Simulation, chunks: int, steps: int) -> list[dict[str, float]]:
    """Diagnostics at the start and after each of ``chunks`` x ``steps`` steps."""
    out = [sim.diagnostics()]
    for _ in range(chunks):
        sim.advance(steps, store=True)
        out.append(sim.diagnostics())
    return out


def dissipated(d: dict[str, float]) -> float:
    """Everything the dissipation books hold [J] (keys present in this run)."""
    return float(sum(d.get(k, 0.0) for k in DISSIPATION_KEYS + ("local_damping_dissipated_J",
                                                              "rolling_dissipated_J")))


def assert_balance_closes(samples: list[dict[str, float]], tol: float = 0.01) -> float:
    """Assert |E(t) - E(0)| <= tol x (energy dissipated by the end) at every sample; returns the
    worst ratio. Also asserts that something was dissipated (the check is not empty)."""
    e0 = samples[0]["energy_total_J"]
    diss = dissipated(samples[-1])
    assert diss > 0, "nothing was dissipated: the balance check would be empty"
    worst = max(abs(d["energy_total_J"] - e0) for d in samples) / diss
    assert np.isfinite(worst) and worst <= tol, f"energy balance error {worst:.3g} of the dissipated energy"
    return worst
