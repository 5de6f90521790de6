"""The Eq. 5 quadrature against a 30-digit tanh-sinh reference (mpmath)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model.arch import eq5_integral, eq5_limits

mp = pytest.importorskip("mpmath")


def reference(c: float, xstar: float, b: float) -> float:
    """integral_0^b sqrt(S(x)) dx with S = (xstar^2 - x^2) / (sqrt(R0^2 - x^2) + c), 30 digits."""
    with mp.workdps(30):
        c_, xs_, b_ = mp.mpf(c), mp.mpf(xstar), mp.mpf(b)
        R2 = c_ * c_ + xs_ * xs_

        def f(x):
            return mp.sqrt(xs_ * xs_ - x * x) / mp.sqrt(mp.sqrt(R2 - x * x) + c_)

        return float(mp.quad(f, [0, b_]))


# (c/x*, b/x*): the grid of the docstring's error statement, incl. clipped (b = x*) and near-clipped
CASES = [(r, f) for r in (1.0, 0.3, 0.1, 0.03, 0.01, 1e-3) for f in (0.5, 0.9, 0.99, 0.999, 1.0)]


@pytest.mark.parametrize(("c_over_x", "b_over_x"), CASES)
def test_eq5_integral_error_is_what_the_docs_state(c_over_x: float, b_over_x: float) -> None:
    xstar = 1.0
    c = c_over_x
    b = b_over_x * xstar
    theta_b = math.pi / 2 if b_over_x == 1.0 else math.asin(b_over_x)
    got = float(eq5_integral(c, xstar, theta_b))
    ref = reference(c, xstar, b)
    # docstring of eq5_integral: <= 2e-12 relative for c/x* >= 1e-3, <= 1e-14 for c/x* >= 0.03
    # (measured worst cases 1.7e-12 and 1e-15; the bound is the stated one)
    tol = 1e-14 if c_over_x >= 0.03 else 2e-12
    assert abs(got - ref) <= tol * ref


def test_eq5_integral_random_physical_arches() -> None:
    rng = np.random.default_rng(7)
    for _ in range(12):
        R0 = rng.uniform(1e-3, 1.0)
        alpha = rng.uniform(0.1, 1.4)
        D0 = rng.uniform(0.05, 1.9) * R0 * math.sin(alpha)
        c, xstar, theta_b, _ = eq5_limits(D0, R0, alpha)
        b = xstar * math.sin(theta_b)
        got = float(eq5_integral(c, xstar, theta_b))
        # the documented bound for this c/x*, doubled for the rounding of (R0, alpha) -> (c, x*)
        tol = 2e-14 if c / xstar >= 0.03 else 4e-12
        assert got == pytest.approx(reference(c, xstar, b), rel=tol)


def test_fewer_nodes_would_be_worse() -> None:
    # the bound is not vacuous: a plain 32-node Gauss-Legendre in theta (no u^2 substitution) misses it
    c, xstar = 1e-3, 1.0
    t, w = np.polynomial.legendre.leggauss(32)
    th = 0.25 * math.pi * (t + 1)
    cs = np.cos(th)
    plain = 0.25 * math.pi * float(np.dot(w, cs * cs / np.sqrt(c + np.sqrt(c * c + cs * cs))))
    ref = reference(c, xstar, xstar)
    assert abs(plain - ref) > 1e3 * 2e-12 * ref
    assert abs(float(eq5_integral(c, xstar, math.pi / 2)) - ref) <= 2e-12 * ref
