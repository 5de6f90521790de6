"""Inversions: slot length from mass flows, d from Q across every M jump."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model.arch import particle_count, predict
from model.inverse import fit_slot_length, fit_slot_length_to_rows, invert_d, m_jumps
from model.seed_data import TABLE2
from model.vectorized import predict_array


def test_fit_recovers_a_known_slot_length_exactly() -> None:
    q = np.array([3e-3, 4.5e-3, 6e-3])
    rho = 2600.0
    for weighting in ("relative", "absolute"):
        fit = fit_slot_length(q, rho * 0.0421 * q, rho, weighting=weighting)
        assert fit.L == pytest.approx(0.0421, rel=1e-14)  # exact data: float rounding only
        assert np.allclose(fit.errors_pct, 0.0, atol=1e-11)


def test_fit_is_the_least_squares_minimum() -> None:
    q = np.array([3e-3, 4.5e-3, 6e-3, 7e-3])
    W = np.array([0.30, 0.52, 0.60, 0.79])
    for weighting, obj in (
        ("relative", lambda L: np.sum(((2600 * L * q - W) / W) ** 2)),
        ("absolute", lambda L: np.sum((2600 * L * q - W) ** 2)),
    ):
        L = fit_slot_length(q, W, 2600.0, weighting=weighting).L
        # a strict minimum of a quadratic: any relative step of 1e-4 raises the objective
        assert obj(L) < obj(L * (1 + 1e-4)) and obj(L) < obj(L * (1 - 1e-4))


def test_table2_fit_numbers() -> None:
    rows = TABLE2
    cols = [
        np.array([getattr(r, k) for r in rows]) for k in ("d", "D", "phi_deg", "eps", "rho", "W_measured")
    ]
    fit = fit_slot_length_to_rows(*cols, flow="eq5")
    # regression value of this implementation (docs/arch-model.md prints it): 33.76 mm to 0.01 mm
    assert fit.L == pytest.approx(33.76e-3, abs=0.01e-3)
    # docs claim: with one fitted L, closure A's Eq. 5 is within -4.0 % .. +4.7 % of every measured row
    assert fit.errors_pct.min() == pytest.approx(-4.0, abs=0.05)
    assert fit.errors_pct.max() == pytest.approx(4.7, abs=0.05)


def test_m_jumps_are_where_m_changes() -> None:
    D = 25e-3
    jumps = m_jumps(D, 1e-3, 5e-3, "A")
    assert jumps == sorted(jumps) and len(jumps) == 39 - 7 - 1 + 1  # M from 7 (d=5mm) to 39 (d=1mm)
    for x in jumps:
        # just below a jump M is one larger than just above it (1e-9 relative nudges; M is an integer)
        assert particle_count(x * (1 - 1e-9), D, "A") == particle_count(x * (1 + 1e-9), D, "A") + 1
    assert m_jumps(D, 1e-3, 5e-3, "A-real") == []


@pytest.mark.parametrize(
    "d_true", [2.27e-3, math.pi * 25e-3 / (2 * 17) * (1 + 1e-6), math.pi * 25e-3 / (2 * 17) * (1 - 1e-6)]
)
def test_invert_d_recovers_a_known_d(d_true: float) -> None:
    D, phi, eps = 25e-3, 25.3, 0.35
    fwd = predict(d_true, D, phi, eps)
    inv = invert_d(fwd.Q_eq5, D, phi, eps)
    # the refinement stops at a bracket of 2 eps in d; Q(d) has slope ~1, so 1e-12 relative is safe
    assert any(abs(s.d - d_true) <= 1e-12 * d_true for s in inv.solutions)
    # the true M is among the solutions' M; d just above/below the M = 16/17 jump is on the right tooth
    assert any(s.M == fwd.M for s in inv.solutions if abs(s.d - d_true) <= 1e-12 * d_true)
    for s in inv.solutions:
        q = predict(s.d, D, phi, eps).Q_eq5
        assert q == pytest.approx(fwd.Q_eq5, rel=1e-12)  # every reported d is a solution
    assert len(inv.solutions) > 1  # saw tooth: several teeth cross this Q
    assert len({s.M for s in inv.solutions}) == len(inv.solutions)  # at most one root per tooth here


def test_invert_d_finds_every_crossing_a_dense_scan_finds() -> None:
    D, phi, eps, target = 25e-3, 25.3, 0.35, 6.3e-3
    inv = invert_d(target, D, phi, eps)
    # brute force: 200 000 log-spaced d, count sign changes of Q - target that are not at an M jump
    d = np.geomspace(inv.d_min, inv.d_max, 200_000)
    v = predict_array(d, D, phi, eps)
    r = v.Q_eq5 - target
    change = (np.sign(r[1:]) != np.sign(r[:-1])) & v.ok[1:] & v.ok[:-1]
    continuous = change & (v.M[1:] == v.M[:-1])
    assert int(continuous.sum()) == len(inv.solutions)
    at_jump = change & (v.M[1:] != v.M[:-1])
    assert int(at_jump.sum()) == len(inv.gaps)  # targets inside a jump are reported as gaps
    jumps = m_jumps(D, inv.d_min, inv.d_max, "A")
    for x, q_small, q_large in inv.gaps:
        assert x in jumps  # a gap sits on an M jump
        assert min(q_small, q_large) < target < max(q_small, q_large)


def test_invert_d_continuous_closure() -> None:
    d_true = 2.27e-3
    fwd = predict(d_true, 25e-3, 25.3, 0.35, closure="A-real")
    inv = invert_d(fwd.Q_eq5, 25e-3, 25.3, 0.35, closure="A-real")
    assert inv.segments == 1 and inv.gaps == []
    assert any(abs(s.d - d_true) <= 1e-12 * d_true for s in inv.solutions)  # as above: 2 eps bracket


def test_invert_d_bad_input() -> None:
    with pytest.raises(ValueError, match="Q_target"):
        invert_d(-1.0, 25e-3, 25.3, 0.35)
    with pytest.raises(ValueError, match="flow"):
        invert_d(6e-3, 25e-3, 25.3, 0.35, flow="beverloo")
    with pytest.raises(ValueError, match="d_min"):
        invert_d(6e-3, 25e-3, 25.3, 0.35, d_min=1e-2, d_max=1e-3)
