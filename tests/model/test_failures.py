"""Every documented failure mode: flagged in the result, raised by raise_for_status, never NaN."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from model.arch import (
    REASON_TEXT,
    ArchModelError,
    NonPositiveHeightError,
    NoOpeningError,
    NoRootError,
    OpeningBelowParticleError,
    Reason,
    TooFewParticlesError,
    predict,
)
from model.vectorized import predict_array

# (case, expected reason, exception); each constructed so the reason is the first check that fails
CASES = [
    # D0 = 2.5 - 1.5 * 2 = -0.5 mm
    (dict(d=2e-3, D=2.5e-3, phi_deg=25.0, eps=0.35), Reason.NO_OPENING, NoOpeningError),
    # D0 = 4 - 3 = 1 mm < d = 2 mm
    (dict(d=2e-3, D=4e-3, phi_deg=25.0, eps=0.35), Reason.OPENING_BELOW_D, OpeningBelowParticleError),
    # D0 = 2.05 mm >= d, pi D / (2 d) = 3.97 -> M = 3
    (dict(d=2e-3, D=5.05e-3, phi_deg=25.0, eps=0.35), Reason.TOO_FEW_PARTICLES, TooFewParticlesError),
    # derived closure at M = 4 (pi D / 2d = 4.08) is an identity: no isolated root
    (dict(d=2e-3, D=5.2e-3, phi_deg=25.0, eps=0.35, closure="derived"), Reason.NO_ROOT, NoRootError),
    # span with D0/d = 2 < 1 + sqrt(2): the residual is positive over the whole bracket
    (dict(d=2e-3, D=7e-3, phi_deg=25.0, eps=0.35, closure="span"), Reason.NO_ROOT, NoRootError),
    # kp = 0 (D0 = D), M = 4, phi = 1.4 deg: a flat 4-particle arch over a wide opening, S0 < 0
    # (found by a random sweep; with the default kp = 1.5 no S0 <= 0 case was found)
    (
        dict(d=0.68153e-3, D=2.0825e-3, phi_deg=1.41104, eps=0.75, kp=0.0),
        Reason.NONPOSITIVE_HEIGHT,
        NonPositiveHeightError,
    ),
]


@pytest.mark.parametrize(("case", "reason", "exc"), CASES, ids=[c[1].name for c in CASES])
def test_failure_is_flagged_and_raisable(case: dict, reason: Reason, exc: type[ArchModelError]) -> None:
    r = predict(**case)
    assert r.status == reason
    assert not r.ok
    assert r.reason.startswith(REASON_TEXT[reason])
    with pytest.raises(exc) as info:
        r.raise_for_status()
    assert info.value.reason == reason
    assert isinstance(info.value, ValueError)
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if isinstance(v, float):
            assert math.isfinite(v), f.name
    if reason == Reason.NO_OPENING:
        assert r.Q_eq5 == 0.0 and r.Q_eq6 == 0.0  # no opening, no flow (arch-model.md edge cases)
    else:
        assert r.Q_eq5 is None and r.Q_eq6 is None  # no arch, no prediction
    # the vectorised path returns the same code
    kw = {k: case[k] for k in ("closure", "kp") if k in case}
    v = predict_array(case["d"], case["D"], case["phi_deg"], case["eps"], **kw)
    assert int(v.status) == reason
    assert float(v.Q_eq5) == 0.0  # no flow (NO_OPENING) or the 0.0 fill of an undefined value


def test_nonpositive_height_keeps_the_geometry() -> None:
    r = predict(**CASES[-1][0])
    assert r.S0 is not None and r.S0 <= 0
    assert r.R0 - r.D0 / (2 * math.tan(r.alpha)) == pytest.approx(r.S0, rel=1e-12)  # it is Eq. 2
    assert r.M == 4


def test_ok_result_passes_raise_for_status() -> None:
    r = predict(2.27e-3, 25e-3, 25.3, 0.35)
    assert r.raise_for_status() is r


def test_invalid_elements_are_flagged_in_the_vectorised_path() -> None:
    d = np.array([2.27e-3, -1e-3, 2.27e-3, 2.27e-3, np.nan, 2.27e-3])
    phi = np.array([25.3, 25.3, 95.0, 25.3, 25.3, 0.0])
    eps = np.array([0.35, 0.35, 0.35, 1.0, 0.35, 0.35])
    v = predict_array(d, 25e-3, phi, eps)
    assert v.status.tolist() == [0, 6, 6, 6, 6, 6]
    for name in ("D0", "M", "R0", "S0", "Q_eq5", "Q_eq6", "delta_alpha", "alpha"):
        arr = getattr(v, name)
        assert np.all(np.isfinite(arr)) and np.all(arr[1:] == 0.0), name
    assert v.Q_eq5[0] == predict(2.27e-3, 25e-3, 25.3, 0.35).Q_eq5  # valid neighbours unaffected
    with pytest.raises(ValueError):
        v.result(1)


def test_phi_near_90_is_finite() -> None:
    # phi -> 90 deg collapses the bracket and S0 diverges; it must stay finite and valid
    r = predict(2.27e-3, 25e-3, 89.999, 0.35)
    assert r.ok
    assert r.S0 > 10.0  # metres: S0 grows like 1/(pi/2 - phi)
    assert abs(r.eq1_residual) < 1e-10  # issue 2 residual bound
