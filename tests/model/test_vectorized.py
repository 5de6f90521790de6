"""The vectorised model: broadcasting, equality with the scalar path, and the scan's completeness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model.arch import CLOSURES, Reason, predict, span_alpha_m
from model.vectorized import predict_array


def test_broadcasting_shapes_and_values() -> None:
    d = 2.27e-3
    D = np.array([10e-3, 15e-3, 25e-3, 40e-3, 80e-3])[:, None]
    phi = np.array([15.0, 25.3, 35.0, 60.0])[None, :]
    v = predict_array(d, D, phi, 0.35)
    assert v.shape == (5, 4)
    assert v.Q_eq5.shape == (5, 4) and v.status.dtype == np.int8
    for i in range(5):
        for j in range(4):
            s = predict(d, float(D[i, 0]), float(phi[0, j]), 0.35)
            assert v.status[i, j] == s.status
            # same algorithm; numpy and math trig differ by <= 1 ulp: 1e-12 relative is ample
            assert v.Q_eq5[i, j] == pytest.approx(s.Q_eq5, rel=1e-12)
            assert v.S0[i, j] == pytest.approx(s.S0, rel=1e-12)
            assert v.result((i, j)).M == s.M


def test_row1_vectorised() -> None:
    v = predict_array([2.27e-3], [25e-3], [25.3], [0.35])
    assert v.M[0] == 17
    assert abs(v.S0[0] - 11.36e-3) <= 0.05e-3  # issue 2 tolerance
    assert v.Q_eq5[0] == pytest.approx(6.29e-3, rel=5e-3)  # issue 2: 0.5 %
    assert v.Q_eq6[0] == pytest.approx(6.63e-3, rel=5e-3)  # issue 2: 0.5 %
    assert abs(v.eq1_residual[0]) < 1e-10  # issue 2
    assert v.alpha_deg[0] == pytest.approx(v.result(0).alpha_deg, rel=1e-15)


def test_empty_and_zero_d() -> None:
    v = predict_array(np.array([]), 25e-3, 25.0, 0.35)
    assert v.shape == (0,)
    v = predict_array(0.0, 25e-3, 25.0, 0.35)
    assert int(v.status) == Reason.INVALID_INPUT and float(v.Q_eq5) == 0.0


def _fine_sign_changes(d: float, D: float, phi_deg: float, closure: str, n: int = 20001) -> int:
    """Sign changes of the closure's residual on a 20001-point grid of its bracket (brute force)."""
    cl = CLOSURES[closure]
    phi = math.radians(phi_deg)
    D0 = D - 1.5 * d
    if cl.m_rule == "span":
        q = (D0 + cl.span_extra * d) / d
        hi = 2 * math.asin(min(1.0, math.cos(phi) / q))
        x = np.linspace(0, hi, n)
        al, M = zip(*(span_alpha_m(float(t), q) for t in x), strict=True)
        al, M = np.array(al), np.array(M)
        F = math.sqrt(2) * np.cos(x - phi) * np.sin(al + phi) - (M - 2) * np.sin(x + phi) * np.cos(al + phi)
    else:
        M = {"floor": math.floor, "round": lambda z: math.floor(z + 0.5), "real": lambda z: z}[cl.m_rule](
            math.pi * D / (2 * d)
        )
        k = 0.5 * (M - cl.m_offset)
        x = np.linspace(0, (math.pi / 2 - phi) / k, n)
        al = k * x + phi
        A = 2 * np.cos(x + phi) if cl.equation == "derived" else math.sqrt(2) * np.cos(x - phi)
        F = A * np.sin(al) - (M - 2) * np.sin(x + phi) * np.cos(al)
    neg = F < 0
    return int(np.sum(neg[1:] != neg[:-1]))


@pytest.mark.parametrize("closure", list(CLOSURES))
def test_scan_finds_every_sign_change_a_fine_grid_finds(closure: str) -> None:
    # the 16-interval scan must see what a 20001-point scan sees, for OK results (one root each)
    rng = np.random.default_rng(3)
    n = 25
    d = 10 ** rng.uniform(-4, -2, n)
    D = d * 10 ** rng.uniform(np.log10(2.6), 3, n)
    phi = rng.uniform(1.0, 85.0, n)
    v = predict_array(d, D, phi, 0.35, closure=closure)
    for i in np.flatnonzero(v.ok):
        assert v.sign_changes[i] == _fine_sign_changes(d[i], D[i], phi[i], closure) == 1
