"""Closure A on the seed's Table 1 row 1, the identities of Eq. 1-6, and every closure's sanity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model.arch import (
    CLOSURES,
    EQ5_NODES,
    ArchResult,
    Reason,
    arch_equation_residual,
    derived_equation,
    eq1_printed,
    eq1_rewritten,
    eq5_flow,
    eq6_flow,
    particle_count,
    predict,
)

ROW1 = dict(d=2.27e-3, D=25e-3, phi_deg=25.3, eps=0.35)


@pytest.fixture(scope="module")
def row1() -> ArchResult:
    return predict(**ROW1)


def test_row1_closure_a_matches_the_issue(row1: ArchResult) -> None:
    assert row1.status == Reason.OK
    assert row1.closure == "A"
    assert row1.M == 17  # exact: floor(pi * 25 / (2 * 2.27)) = floor(17.30)
    # issue 2: S0 = 11.36 mm +- 0.05 mm
    assert abs(row1.S0 - 11.36e-3) <= 0.05e-3
    # issue 2: Q_eq5 = 6.29e-3 and Q_eq6 = 6.63e-3 m^2/s within 0.5 %
    assert row1.Q_eq5 == pytest.approx(6.29e-3, rel=5e-3)
    assert row1.Q_eq6 == pytest.approx(6.63e-3, rel=5e-3)


def test_row1_geometry_matches_the_reference_note(row1: ArchResult) -> None:
    # arch-model.md prints da = 6.90 deg, alpha = 55.2 deg, R0 = 18.9 mm: half a unit of the last digit
    assert row1.delta_alpha_deg == pytest.approx(6.90, abs=0.005)
    assert row1.alpha_deg == pytest.approx(55.2, abs=0.05)
    assert row1.R0 == pytest.approx(18.9e-3, abs=0.05e-3)
    # closure A's definitions hold exactly (up to float rounding, 1e-15 relative)
    assert row1.alpha == pytest.approx((row1.M - 1) * row1.delta_alpha / 2, rel=1e-15)
    assert row1.R0 == pytest.approx(ROW1["d"] / (2 * math.sin(row1.delta_alpha / 2)), rel=1e-15)
    assert row1.D0 == pytest.approx(25e-3 - 1.5 * 2.27e-3, rel=1e-15)
    # Eq. 2 by hand: float rounding only
    assert row1.S0 == pytest.approx(row1.R0 - row1.D0 / (2 * math.tan(row1.alpha)), rel=1e-14)
    assert row1.clipped_fraction == 0.0  # the arch is wider than the opening: nothing to clip
    assert row1.sign_changes == 1


def test_row1_eq1_residual_below_1e_10(row1: ArchResult) -> None:
    lhs, rhs = eq1_printed(row1.delta_alpha, row1.alpha, row1.M, math.radians(25.3))
    # issue 2: residual at the returned root below 1e-10
    assert abs(lhs - rhs) < 1e-10
    assert abs(row1.eq1_residual) < 1e-10
    # and the root is a root, not a flat spot: one ulp-scale step in da moves the residual by far more
    step = 1e-6 * row1.delta_alpha
    lhs2, rhs2 = eq1_printed(row1.delta_alpha + step, row1.alpha + 8 * step, row1.M, math.radians(25.3))
    assert abs(lhs2 - rhs2) > 1e3 * abs(lhs - rhs) + 1e-9


def test_derived_closure_row1_matches_the_reference_note() -> None:
    r = predict(**ROW1, closure="derived")
    # arch-model.md: Q(Eq.5) = 5.95e-3, Q(Eq.6) = 6.31e-3 (three digits: half a unit of the last one)
    assert r.Q_eq5 == pytest.approx(5.95e-3, abs=0.005e-3)
    assert r.Q_eq6 == pytest.approx(6.31e-3, abs=0.005e-3)
    lhs, rhs = derived_equation(r.delta_alpha, r.alpha, r.M, math.radians(25.3))
    assert abs(lhs - rhs) < 1e-10  # same residual bound as Eq. 1 (issue 2)
    assert r.alpha == pytest.approx((r.M - 2) * r.delta_alpha / 2, rel=1e-15)  # the closure's definition


@pytest.mark.parametrize("seed", range(5))
def test_eq1_rewritten_equals_printed(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        phi = rng.uniform(0.01, 89.0) * math.pi / 180
        da = rng.uniform(1e-4, 1.0)
        alpha = rng.uniform(1e-3, math.pi / 2 - phi - 1e-3)
        M = rng.uniform(4, 500)
        lp, rp = eq1_printed(da, alpha, M, phi)
        lr, rr = eq1_rewritten(da, alpha, M, phi)
        # an algebraic identity (divide cos/sin forms by cos phi): float rounding of ~10 operations
        # with tan(phi) up to 57 gives ~1e-14 relative; 1e-11 leaves margin
        assert lr == pytest.approx(lp, rel=1e-11)
        assert rr == pytest.approx(rp, rel=1e-11, abs=1e-13)


def test_eq1_forms_differ_if_a_sign_is_wrong() -> None:
    # the comparison above is sharp: cos(da + phi) instead of cos(da - phi) is caught
    da, alpha, M, phi = 0.12, 0.96, 17.0, math.radians(25.3)
    lp, _ = eq1_printed(da, alpha, M, phi)
    wrong = math.sqrt(2) * math.cos(da + phi) / ((M - 2) * math.sin(da + phi))
    assert abs(wrong - lp) > 1e-3 * abs(lp)


@pytest.mark.parametrize("R0_over_S0", [1.2, 2.0, 5.0])
def test_eq6_is_the_limit_of_eq5_as_d0_over_r0_goes_to_0(R0_over_S0: float) -> None:
    """Construction: hold R0 and S0 fixed (so c = R0 - S0 fixed, tan(alpha) = D0 / (2 c)) and let D0 -> 0.

    Expanding S(x) = S0 - x^2/(2 R0) - x^4/(8 R0^3) and sqrt(1 - u) to second order gives
    1 - Q5/Q6 = lead * (1 + nxt + O(D0^4)), lead = D0^2/(48 R0 S0),
    nxt = D0^2 (3/80 / R0^2 + 3/160 / (R0 S0)): the gap closes like D0^2 with exactly that law.
    """
    R0 = 1.0
    S0 = R0 / R0_over_S0
    c = R0 - S0
    for D0 in (0.2, 0.1, 0.03, 0.01, 0.003):
        alpha = math.atan(D0 / (2 * c))
        q5, clipped = eq5_flow(D0, R0, alpha, eps=0.3)
        q6 = eq6_flow(D0, S0, eps=0.3)
        assert clipped == 0.0
        assert q5 < q6  # S(x) <= S0 everywhere
        gap = 1 - q5 / q6
        lead = D0**2 / (48 * R0 * S0)
        nxt = D0**2 * (0.0375 / R0**2 + 0.01875 / (R0 * S0))
        # remainder O(D0^2) relative to nxt (<= 1 % at D0/R0 = 0.2, measured), plus the rounding of
        # gap (~2e-16 / gap, <= 3e-4 of nxt at D0 = 0.003): 5 % of nxt bounds both
        assert abs(gap / lead - 1 - nxt) <= 0.05 * nxt


def test_eq5_clips_and_reports_the_fraction() -> None:
    # a narrow arch over a wide opening: S(x) < 0 beyond x* = sqrt(R0^2 - c^2) < D0/2
    R0, D0 = 1.0, 1.9
    alpha = math.radians(60.0)  # c = 0.548, x* = 0.836 < D0/2 = 0.95
    c = D0 / (2 * math.tan(alpha))
    xstar = math.sqrt(R0**2 - c**2)
    q5, clipped = eq5_flow(D0, R0, alpha, eps=0.0)
    assert clipped > 0.1
    assert clipped == pytest.approx(1 - xstar / (D0 / 2), rel=1e-14)  # definition, float rounding
    # brute force: fraction of a fine grid of [0, D0/2] where S < 0 (grid spacing 1e-6 of the interval)
    x = np.linspace(0, D0 / 2, 1_000_001)
    S = np.sqrt(R0**2 - x**2) - c
    assert clipped == pytest.approx(np.mean(S < 0), abs=2e-6)
    # the clipped integral equals a direct midpoint sum of max(S, 0)^(1/2); midpoint with 1e6 cells
    # has error ~ (h)^(3/2) at the sqrt endpoint: ~1e-9 relative, 1e-7 is safe
    xm = 0.5 * (x[1:] + x[:-1])
    Sm = np.maximum(np.sqrt(R0**2 - xm**2) - c, 0)
    direct = 2 * math.sqrt(2 * 9.81) * np.sum(np.sqrt(Sm)) * (x[1] - x[0])
    assert q5 == pytest.approx(direct, rel=1e-7)


def test_eq5_rejects_nonpositive_height() -> None:
    with pytest.raises(ValueError, match="S0"):
        eq5_flow(1.0, 0.1, math.radians(10.0), eps=0.3)


def test_quadrature_node_count_is_the_documented_one() -> None:
    assert EQ5_NODES == 32  # docs/arch-model.md and the eq5_integral docstring state the error for 32 nodes


@pytest.mark.parametrize("closure", list(CLOSURES))
def test_every_closure_on_row1_is_valid(closure: str) -> None:
    r = predict(**ROW1, closure=closure)
    assert r.ok, r.reason
    assert abs(r.eq1_residual) < 1e-10  # issue 2 residual bound
    assert abs(arch_equation_residual(r.delta_alpha, r.alpha, r.M, math.radians(25.3), closure)) < 1e-10
    assert 0 < r.Q_eq5 <= r.Q_eq6  # S(x) <= S0
    # every closure gives a flow within a factor 2 of the measured 6.22e-3 (they differ by < 45 % here)
    assert 0.5 * 6.22e-3 < r.Q_eq5 < 2 * 6.22e-3


def test_span_closures_put_the_end_particles_where_they_say() -> None:
    for closure, half in (
        ("span", 0.5 * (25e-3 - 1.5 * 2.27e-3)),
        ("span-inner", 0.5 * (25e-3 - 2.27e-3 * 0.5)),
    ):
        r = predict(**ROW1, closure=closure)
        assert r.ok
        # R0 sin(alpha) = D0/2 (span) or (D0 + d)/2 (span-inner): the closure's definition, float rounding
        assert r.R0 * math.sin(r.alpha) == pytest.approx(half, rel=1e-12)
        assert r.alpha == pytest.approx((r.M - 1) * r.delta_alpha / 2, rel=1e-12)
    # span: S(D0/2) = 0 exactly in theory -> no clipping
    assert predict(**ROW1, closure="span").clipped_fraction == 0.0


def test_particle_count_rules() -> None:
    x = math.pi * 25e-3 / (2 * 2.27e-3)  # 17.299...
    assert particle_count(2.27e-3, 25e-3, "A") == 17
    assert particle_count(2.27e-3, 25e-3, "A2") == 17
    assert particle_count(2.27e-3, 25e-3, "A-real") == pytest.approx(x, rel=1e-15)
    assert particle_count(2.27e-3, 25e-3, "A-round") == 17
    # halves round up: pi D / (2 d) = 17.5 exactly
    assert particle_count(1.0, 17.5 * 2 / math.pi, "A-round") == 18
    assert particle_count(2.27e-3, 25e-3, "span") is None


def test_mass_flow_and_dict(row1: ArchResult) -> None:
    assert row1.mass_flow(2580.0, 0.1) == pytest.approx(2580.0 * 0.1 * row1.Q_eq5, rel=1e-15)
    assert row1.mass_flow(2580.0, 0.1, "eq6") == pytest.approx(2580.0 * 0.1 * row1.Q_eq6, rel=1e-15)
    d = row1.as_dict()
    assert d["status"] == "OK" and d["M"] == 17 and d["delta_alpha_deg"] == row1.delta_alpha_deg


def test_unknown_closure_and_invalid_inputs_raise() -> None:
    with pytest.raises(ValueError, match="closure must be one of"):
        predict(**ROW1, closure="B")
    for bad in (
        dict(d=-1e-3),
        dict(D=0.0),
        dict(phi_deg=90.0),
        dict(phi_deg=0.0),
        dict(eps=1.0),
        dict(eps=-0.1),
        dict(d=float("nan")),
        dict(D=float("inf")),
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            predict(**{**ROW1, **bad})
