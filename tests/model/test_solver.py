"""The scan + safeguarded Illinois root finder, scalar and vectorised."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model.solver import find_first_root_scalar, find_first_root_vector, refine_scalar

EPS = np.finfo(float).eps


def test_refine_reaches_full_precision_on_a_smooth_root() -> None:
    f = lambda x: x**3 - 2.0  # noqa: E731
    x = refine_scalar(f, 0.0, 3.0, f(0.0), f(3.0))
    assert abs(x - 2.0 ** (1 / 3)) <= 4 * EPS * 2.0 ** (1 / 3)  # stop rule: bracket <= 2 eps |x|, + rounding


def test_refine_converges_on_a_step_via_bisection() -> None:
    # a discontinuous sign change: false position stalls, the safeguard bisects to the jump
    calls = []

    def f(x: float) -> float:
        calls.append(x)
        return -1.0 if x < 0.3 else 1.0

    x = refine_scalar(f, 0.0, 1.0, -1.0, 1.0)
    assert abs(x - 0.3) <= 4 * EPS * 0.3  # bracket of 2 eps |x| around the jump
    assert len(calls) < 200  # the iteration cap is never reached (bisection needs ~54 halvings)


def test_refine_handles_one_sided_convexity() -> None:
    # plain regula falsi keeps one end forever on exp(x) - 1e6 (it would need ~1e7 steps)
    f = lambda x: math.exp(x) - 1e6  # noqa: E731
    n = [0]

    def g(x: float) -> float:
        n[0] += 1
        return f(x)

    x = refine_scalar(g, 0.0, 30.0, f(0.0), f(30.0))
    assert x == pytest.approx(math.log(1e6), rel=4 * EPS)  # full precision (stop rule 2 eps)
    # the safeguard's guarantee: the bracket at least halves every two steps, and bisection from
    # width 30 to 2 eps * 13.8 takes log2(30 / (2 eps 13.8)) = 52 halvings -> at most ~2 * 52 + 2 steps
    assert n[0] <= 2 * math.ceil(math.log2(30 / (2 * EPS * math.log(1e6)))) + 2


def test_first_root_of_several_and_the_count() -> None:
    f = lambda x: math.sin(x)  # noqa: E731 - roots at pi, 2 pi, 3 pi in (1, 10)
    root, count = find_first_root_scalar(f, 1.0, 10.0, n_scan=16)
    assert root == pytest.approx(math.pi, rel=4 * EPS)
    assert count == 3
    assert find_first_root_scalar(lambda x: 1.0 + x * x, -1.0, 1.0) == (None, 0)


def test_vector_matches_scalar() -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(0.5, 5.0, 200)
    p = rng.uniform(1.5, 4.0, 200)

    def fv(x: np.ndarray, i: np.ndarray) -> np.ndarray:
        return x ** p[i] - a[i]

    lo = np.zeros(200)
    hi = np.full(200, 3.0)
    root, found, count = find_first_root_vector(fv, lo, hi)
    expect = a ** (1 / p)
    inside = expect < 3.0
    assert np.array_equal(found, inside)
    assert np.all(count[inside] == 1) and np.all(count[~inside] == 0)
    assert np.allclose(root[inside], expect[inside], rtol=4 * EPS, atol=0)  # stop rule 2 eps |x|
    assert np.all(root[~inside] == 0.0)
    for i in range(0, 200, 17):
        if inside[i]:
            r, c = find_first_root_scalar(lambda x, i=i: x ** p[i] - a[i], 0.0, 3.0)
            assert r == pytest.approx(root[i], rel=4 * EPS)  # same algorithm, same stop rule
