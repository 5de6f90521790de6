"""tools/ab_removal.py: the paired difference it reports (change 80's physics check) and the rule its knob selects.
The rate check itself is a measurement (docs/performance.md, change 80), not a test."""

from __future__ import annotations

import math

import pytest

from tests.unit.tools_module import load_tool


def test_paired_difference_and_its_error_over_the_seeds():
    tool = load_tool("ab_removal")
    q = {1: (4.0, 4.1), 2: (3.0, 3.3), 3: (5.0, 4.9)}  # seed: (at once, deferred) [m^2/s]
    rows = [{"seed": s, "mode": m, "Q_m2_s": v, "rebuilds": 10 if m == "at_once" else 7}
            for s, pair in q.items() for m, v in zip(tool.MODES, pair, strict=True)]
    rows.append({"seed": 4, "mode": "at_once", "Q_m2_s": 9.0, "rebuilds": 1})  # (no pair: left out)
    rows += [{"seed": 5, "mode": m, "Q_m2_s": 1.0, "rebuilds": 1, "status": st}  # (a clog: left out, counted)
             for m, st in zip(tool.MODES, ("time_limit", "clogged"), strict=True)]
    s = tool.paired(rows)
    d = [0.1, 0.3, -0.1]
    mean = sum(d) / 3
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / 2)
    assert s["seeds"] == 3 and s["left_out"] == 1
    assert s["diff_m2_s"] == pytest.approx(mean, rel=1e-12)
    assert s["diff_stderr_m2_s"] == pytest.approx(sd / math.sqrt(3), rel=1e-12)
    assert s["q_at_once_m2_s"] == pytest.approx(4.0, rel=1e-12)
    assert (s["rebuilds_at_once"], s["rebuilds_deferred"]) == (10, 7)
    assert tool.parse_seeds("1-3,7") == [1, 2, 3, 7]


def test_the_knob_selects_the_removal_rule(monkeypatch):
    """WARPDEM_REMOVE_AT_ONCE=1 (the script's "at_once" runs) flags a rebuild when a particle leaves; without it the
    particle waits (change 80). Two discs fall out of an empty box at ~20 and ~40 steps of one advance: at once each
    costs a rebuild of its own; deferred both go at the advance's last step, in one."""
    import numpy as np

    from tests.verification.helpers import domain, linear
    from warpdem.engine import Scene, Simulation

    sc = Scene(dim=2, radius=np.full(2, 1e-3), density=2500.0, contact=linear(1e4),
               domain=domain((0.0, 0.0), (0.1, 0.1), (False, False)))
    x = np.array([[0.03, 2e-5], [0.07, 4e-5]])
    v = np.array([[0.0, -0.1], [0.0, -0.1]])
    counts = {}
    for mode in ("1", ""):
        monkeypatch.setenv("WARPDEM_REMOVE_AT_ONCE", mode)
        sim = Simulation(sc, x, v, device="cpu", dt=1e-5)
        r0 = sim.rebuild_count
        sim.advance(99)  # (the skin never trips: 0.1 mm in 99 steps)
        assert sim.n == 0 and sim.removed_count == 2
        counts[mode] = sim.rebuild_count - r0
    assert counts == {"1": 2, "": 1}
