"""Property tests over wide ranges: a valid result or a documented reason, never NaN; vector == scalar."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from model.arch import CLOSURES, REASON_TEXT, Reason, predict
from model.vectorized import predict_array

INTEGER_M = {"A", "A-round", "A2", "derived"}

# d from 10 um to 5 cm; D from half a particle to 2000 particles; phi over (0, 90) with extra weight
# near 90 deg; eps over [0, 1)
d_st = st.floats(1e-5, 5e-2)
ratio_st = st.floats(0.5, 2000.0)
phi_st = st.one_of(
    st.floats(1e-3, 90.0, exclude_max=True),
    st.floats(-6.0, 0.0).map(lambda e: 90.0 - 10.0**e),  # phi -> 90 deg: bracket collapses, S0 diverges
)
eps_st = st.floats(0.0, 0.99)
closure_st = st.sampled_from(list(CLOSURES))
kp_st = st.sampled_from([1.5, 0.0, 1.0, 2.5])


def check_result(r) -> None:
    assert r.status in Reason and r.status != Reason.INVALID_INPUT
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if isinstance(v, float):
            assert math.isfinite(v), (f.name, v)  # never NaN, never inf
    if r.status == Reason.OK:
        assert r.S0 > 0 and r.R0 > 0
        assert r.Q_eq5 > 0 and r.Q_eq6 > 0
        # Eq. 5 integrates sqrt(S(x)) <= sqrt(S0): Q5 <= Q6 up to the quadrature's 2e-12 relative error
        assert r.Q_eq5 <= r.Q_eq6 * (1 + 2e-12)
        assert r.M >= 4
        if r.closure in INTEGER_M:
            assert r.M == int(r.M)
        assert 0.0 <= r.clipped_fraction < 1.0
        assert 0 < r.delta_alpha and 0 < r.alpha < math.pi / 2 - math.radians(r.phi_deg) + 1e-12
        # issue 2: residual below 1e-10 at the returned root
        assert abs(r.eq1_residual) < 1e-10
        assert r.sign_changes >= 1
    else:
        assert r.reason.startswith(REASON_TEXT[r.status])
        assert r.Q_eq5 == (0.0 if r.status == Reason.NO_OPENING else None)


@settings(max_examples=400, deadline=None)
@given(d=d_st, ratio=ratio_st, phi=phi_st, eps=eps_st, closure=closure_st, kp=kp_st)
def test_valid_or_documented_reason(
    d: float, ratio: float, phi: float, eps: float, closure: str, kp: float
) -> None:
    check_result(predict(d, d * ratio, phi, eps, closure=closure, kp=kp))


@settings(max_examples=300, deadline=None)
@given(d=d_st, ratio=st.floats(2.6, 2000.0), phi=st.floats(5.0, 60.0), eps=st.floats(0.2, 0.5))
def test_default_closure_is_valid_over_the_physical_range(
    d: float, ratio: float, phi: float, eps: float
) -> None:
    # D >= 2.6 d gives D0 >= d and pi D/(2 d) >= 4.08 (M >= 4): closure A must then always succeed
    r = predict(d, d * ratio, phi, eps)
    assert r.ok, r.reason
    check_result(r)


@settings(max_examples=60, deadline=None)
@given(
    cases=st.lists(st.tuples(d_st, ratio_st, phi_st, eps_st), min_size=1, max_size=40),
    closure=closure_st,
)
def test_vectorised_equals_scalar(cases: list[tuple[float, float, float, float]], closure: str) -> None:
    d, ratio, phi, eps = (np.array(c) for c in zip(*cases, strict=True))
    v = predict_array(d, d * ratio, phi, eps, closure=closure)
    for i in range(len(cases)):
        s = predict(float(d[i]), float(d[i] * ratio[i]), float(phi[i]), float(eps[i]), closure=closure)
        e = v.result(i)
        assert e.status == s.status
        for name in ("D0", "M", "delta_alpha", "alpha", "R0", "S0", "Q_eq5", "Q_eq6", "clipped_fraction"):
            a, b = getattr(s, name), getattr(e, name)
            assert (a is None) == (b is None), name
            if a is not None:
                # same algorithm, numpy vs math trig (<= 1 ulp apart): roots agree to ~1e-15; the
                # derived quantities inherit a condition number of at most ~1e3 -> 1e-12 relative
                assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300), (name, a, b)
        assert int(v.sign_changes[i]) == s.sign_changes
