"""Free-fall arch model of Tang, Chan & Zhu (2022), Eq. 1-6, with the closures of
``shared/reference/arch-model.md`` (see ``docs/arch-model.md``).

Units: SI throughout. Lengths in m, angles in rad unless the name ends in ``_deg``,
flows per unit slot length in m^2/s (solid volume), mass flows in kg/s.

Failure design
--------------
Physical failures of the model are **returned, not raised**: :func:`predict` always
returns an :class:`ArchResult` whose ``status`` is a :class:`Reason`. ``Reason.OK``
means every number is finite and valid (S0 > 0, Q > 0, M >= 4). For any other
reason the quantities the model cannot produce are ``None`` (never NaN); with
``Reason.NO_OPENING`` the flow is 0.0 (no opening, no flow). Callers who prefer
exceptions call :meth:`ArchResult.raise_for_status`, which raises the subclass of
:class:`ArchModelError` that belongs to the reason. Invalid *inputs* (non-finite,
d <= 0, D <= 0, phi outside (0, 90) deg, eps outside [0, 1), unknown closure)
are programming errors and raise :class:`ValueError` in the scalar API; the
vectorised API (:mod:`model.vectorized`) returns ``Reason.INVALID_INPUT`` per
element instead.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import IntEnum

import numpy as np

from model.solver import N_SCAN, find_first_root_scalar

#: gravitational acceleration used by the seed paper [m/s^2]
G_DEFAULT = 9.81
#: Beverloo's empty-annulus coefficient k_p in D0 = D - k_p d (the paper: "about 1.5") [-]
KP_DEFAULT = 1.5
#: the closure used when none is named
DEFAULT_CLOSURE = "A"
#: Gauss-Legendre nodes of the Eq. 5 quadrature (see :func:`eq5_integral`)
EQ5_NODES = 32
#: clipped fractions below max(CLIP_SNAP, CLIP_SNAP_ULPS * eps_machine * R0 / S0) are rounding of an
#: exact 0 (the span closures end the arch exactly on the edge) and are reported as 0 [-]; S0 = R0 - c
#: carries an absolute rounding error ~ eps_machine R0, so xstar/(D0/2) is only good to ~ eps R0 / S0
CLIP_SNAP = 1e-12
CLIP_SNAP_ULPS = 16.0
_EPS_M = float(np.finfo(np.float64).eps)

_SQRT2 = math.sqrt(2.0)
_HALF_PI = 0.5 * math.pi


class Reason(IntEnum):
    """Outcome of one model evaluation (stored as int8 in the vectorised API)."""

    OK = 0
    #: D0 = D - kp d <= 0: no effective opening; Q = 0
    NO_OPENING = 1
    #: 0 < D0 < d: the effective opening is narrower than one particle; no arch
    OPENING_BELOW_D = 2
    #: M < 4 particles (or, for the real-M span closures, M < 4 at the root); no arch
    TOO_FEW_PARTICLES = 3
    #: the arch equation has no sign change in its bracket (or is degenerate)
    NO_ROOT = 4
    #: S0 = R0 - D0 / (2 tan alpha) <= 0: arch apex not above the aperture
    NONPOSITIVE_HEIGHT = 5
    #: vectorised API only: an input element is outside its valid range
    INVALID_INPUT = 6
    #: safety net: a non-finite intermediate appeared (never observed; tested)
    NUMERICAL = 7


REASON_TEXT: dict[Reason, str] = {
    Reason.OK: "ok",
    Reason.NO_OPENING: "no opening: D0 = D - kp*d <= 0 (flow is zero)",
    Reason.OPENING_BELOW_D: "effective opening D0 = D - kp*d is smaller than one particle diameter d",
    Reason.TOO_FEW_PARTICLES: "fewer than 4 particles in the arch (M < 4): Eq. 1 has no arch solution",
    Reason.NO_ROOT: "the arch equation has no root in its bracket",
    Reason.NONPOSITIVE_HEIGHT: "arch apex height S0 = R0 - D0/(2 tan alpha) <= 0",
    Reason.INVALID_INPUT: "input outside its valid range",
    Reason.NUMERICAL: "non-finite intermediate value",
}


class ArchModelError(ValueError):
    """Base class of the model's failure exceptions (see :meth:`ArchResult.raise_for_status`)."""

    reason: Reason = Reason.NUMERICAL


class NoOpeningError(ArchModelError):
    """D0 = D - kp d <= 0."""

    reason = Reason.NO_OPENING


class OpeningBelowParticleError(ArchModelError):
    """0 < D0 < d."""

    reason = Reason.OPENING_BELOW_D


class TooFewParticlesError(ArchModelError):
    """M < 4."""

    reason = Reason.TOO_FEW_PARTICLES


class NoRootError(ArchModelError):
    """No sign change of the arch equation in its bracket."""

    reason = Reason.NO_ROOT


class NonPositiveHeightError(ArchModelError):
    """S0 <= 0."""

    reason = Reason.NONPOSITIVE_HEIGHT


class NumericalError(ArchModelError):
    """A non-finite intermediate (safety net)."""

    reason = Reason.NUMERICAL


_EXCEPTIONS: dict[Reason, type[ArchModelError]] = {
    cls.reason: cls
    for cls in (
        NoOpeningError,
        OpeningBelowParticleError,
        TooFewParticlesError,
        NoRootError,
        NonPositiveHeightError,
        NumericalError,
    )
}


@dataclass(frozen=True)
class Closure:
    """One way of closing Eq. 1 (the paper's supplement, which fixed M and alpha, is lost)."""

    name: str
    #: how M is set: "floor" | "real" | "round" (of pi D / (2 d)), or "span" (solved from the span)
    m_rule: str
    #: alpha = alpha_offset_factor... : alpha = (M - m_offset) * delta_alpha / 2
    m_offset: float
    #: "printed" (Eq. 1 as printed) or "derived" (self-consistent Coulomb statics)
    equation: str
    #: for m_rule "span": the half span is (D0 + span_extra * d) / 2
    span_extra: float
    summary: str


CLOSURES: dict[str, Closure] = {
    c.name: c
    for c in (
        Closure(
            "A",
            "floor",
            1.0,
            "printed",
            0.0,
            "M = floor(pi D / (2 d)), alpha = (M-1) da/2, R0 = d / (2 sin(da/2)) (default)",
        ),
        Closure("A-real", "real", 1.0, "printed", 0.0, "as A with M = pi D / (2 d) not rounded"),
        Closure(
            "A-round", "round", 1.0, "printed", 0.0, "as A with M = round(pi D / (2 d)) (halves round up)"
        ),
        Closure("A2", "floor", 0.0, "printed", 0.0, "as A with alpha = M da / 2"),
        Closure(
            "span",
            "span",
            1.0,
            "printed",
            0.0,
            "M real, solved with da from R0 sin(alpha) = D0/2 (end centres above the edges)",
        ),
        Closure("span-inner", "span", 1.0, "printed", 1.0, "as span with R0 sin(alpha) = (D0 + d)/2"),
        Closure(
            "derived",
            "floor",
            2.0,
            "derived",
            0.0,
            "2 cot(da+phi)/(M-2) = cot(alpha+phi), alpha = (M-2) da/2, M as in A",
        ),
    )
}


def get_closure(name: str) -> Closure:
    """The :class:`Closure` called ``name``; ValueError naming the allowed names otherwise."""
    try:
        return CLOSURES[name]
    except (KeyError, TypeError):
        raise ValueError(f"closure must be one of {', '.join(CLOSURES)}; got {name!r}") from None


def particle_count(d: float, D: float, closure: str = DEFAULT_CLOSURE) -> float | None:
    """Number of arch particles M for the closures that fix it from d and D [m].

    ``pi D / (2 d)`` is the number of diameters on the classical semicircular arch over
    the slot; it is floored (A, A2, derived), kept real (A-real) or rounded (A-round,
    halves up). Returns None for the span closures, whose M comes out of the solve.
    """
    rule = get_closure(closure).m_rule
    x = math.pi * D / (2.0 * d)
    if rule == "floor":
        return float(math.floor(x))
    if rule == "round":
        return float(math.floor(x + 0.5))
    if rule == "real":
        return x
    return None


# ---------------------------------------------------------------------------------------------
# Eq. 1 in its two written forms (tested to agree) and the solver's residual


def eq1_printed(delta_alpha: float, alpha: float, M: float, phi: float) -> tuple[float, float]:
    """(LHS, RHS) of Eq. 1 exactly as printed, with tan(phi): angles in rad."""
    t = math.tan(phi)
    lhs = (
        _SQRT2
        * (math.cos(delta_alpha) + t * math.sin(delta_alpha))
        / ((M - 2.0) * (math.sin(delta_alpha) + t * math.cos(delta_alpha)))
    )
    rhs = (math.cos(alpha) - t * math.sin(alpha)) / (math.sin(alpha) + t * math.cos(alpha))
    return lhs, rhs


def eq1_rewritten(delta_alpha: float, alpha: float, M: float, phi: float) -> tuple[float, float]:
    """(LHS, RHS) of Eq. 1 rewritten: sqrt2 cos(da-phi) / ((M-2) sin(da+phi)) = cot(alpha+phi)."""
    lhs = _SQRT2 * math.cos(delta_alpha - phi) / ((M - 2.0) * math.sin(delta_alpha + phi))
    rhs = 1.0 / math.tan(alpha + phi)
    return lhs, rhs


def derived_equation(delta_alpha: float, alpha: float, M: float, phi: float) -> tuple[float, float]:
    """(LHS, RHS) of the 'derived' closure: 2 cot(da+phi)/(M-2) = cot(alpha+phi), tan form."""
    t = math.tan(phi)
    lhs = (
        2.0
        * (math.cos(delta_alpha) - t * math.sin(delta_alpha))
        / ((M - 2.0) * (math.sin(delta_alpha) + t * math.cos(delta_alpha)))
    )
    rhs = (math.cos(alpha) - t * math.sin(alpha)) / (math.sin(alpha) + t * math.cos(alpha))
    return lhs, rhs


def arch_equation_residual(delta_alpha: float, alpha: float, M: float, phi: float, closure: str) -> float:
    """LHS - RHS of the closure's arch equation in its printed (tan phi) form [-]."""
    fn = derived_equation if get_closure(closure).equation == "derived" else eq1_printed
    lhs, rhs = fn(delta_alpha, alpha, M, phi)
    return lhs - rhs


# ---------------------------------------------------------------------------------------------
# Eq. 5 quadrature

_GL_T, _GL_W = np.polynomial.legendre.leggauss(EQ5_NODES)
#: nodes u in (0, 1) and weights of the EQ5_NODES-point Gauss-Legendre rule on [0, 1]
EQ5_U = 0.5 * (_GL_T + 1.0)
EQ5_W = 0.5 * _GL_W
#: the substitution's fixed parts: theta = theta_b * (1 - u^2), d theta = 2 theta_b u du
_ONE_MINUS_U2 = 1.0 - EQ5_U * EQ5_U
_W_2U = EQ5_W * 2.0 * EQ5_U


def eq5_integral(c: np.ndarray | float, xstar: np.ndarray | float, theta_b: np.ndarray | float) -> np.ndarray:
    """I = integral_0^b sqrt(S(x)) dx [m^(3/2)] by Gauss-Legendre after two substitutions.

    ``S(x) = sqrt(R0^2 - x^2) - c`` with ``c = D0 / (2 tan alpha)``; ``xstar`` is its zero,
    ``sqrt(R0^2 - c^2)``, and ``b = xstar sin(theta_b)`` the upper limit (``b = D0/2``, or
    ``xstar`` where S is clipped). Factorising ``S = (xstar^2 - x^2)/(sqrt(R0^2 - x^2) + c)``
    and putting ``x = xstar sin(theta)`` gives the integrand
    ``xstar^2 cos^2(theta) / sqrt(c + sqrt(c^2 + xstar^2 cos^2(theta)))``, free of the
    sqrt singularity at S = 0; ``theta = theta_b (1 - u^2)`` then removes the
    near-singularity at theta = pi/2 that remains when c << xstar (alpha -> 90 deg).
    With EQ5_NODES = 32 nodes in u the relative error against a 30-digit tanh-sinh
    reference is <= 2e-12 for c/xstar >= 1e-3 and <= 1e-14 for c/xstar >= 0.03
    (tests/model/test_quadrature.py). Broadcasts over its arguments.
    """
    c = np.asarray(c, dtype=float)[..., None]
    xs = np.asarray(xstar, dtype=float)[..., None]
    tb = np.asarray(theta_b, dtype=float)[..., None]
    xc = xs * np.cos(tb * _ONE_MINUS_U2)
    xc2 = xc * xc
    f = xc2 / np.sqrt(c + np.sqrt(c * c + xc2))
    return (f * _W_2U).sum(axis=-1) * tb[..., 0]


def eq5_limits(
    D0: float, R0: float, alpha: float, S0: float | None = None
) -> tuple[float, float, float, float]:
    """(c, xstar, theta_b, clipped_fraction) of Eq. 5 for one arch (requires S0 = R0 - c > 0).

    ``S0`` [m] may be passed in a cancellation-free form (the span closures); default R0 - c.
    """
    c = 0.5 * D0 / math.tan(alpha)
    if S0 is None:
        S0 = R0 - c
    xstar = math.sqrt(S0 * (R0 + c))
    half = 0.5 * D0
    if xstar <= half:
        clipped = 1.0 - xstar / half
        snap = max(CLIP_SNAP, CLIP_SNAP_ULPS * _EPS_M * R0 / S0)
        return c, xstar, _HALF_PI, clipped if clipped > snap else 0.0
    return c, xstar, math.asin(half / xstar), 0.0


def eq5_flow(D0: float, R0: float, alpha: float, eps: float, g: float = G_DEFAULT) -> tuple[float, float]:
    """Eq. 5: (Q [m^2/s], clipped_fraction [-]) for aperture D0 [m], arch radius R0 [m], angle alpha [rad].

    ``clipped_fraction`` is the fraction of [0, D0/2] where S(x) < 0 was clipped to 0.
    Requires S0 = R0 - D0/(2 tan alpha) > 0 (ValueError otherwise).
    """
    if not R0 - 0.5 * D0 / math.tan(alpha) > 0.0:
        raise ValueError("eq5_flow needs S0 = R0 - D0/(2 tan alpha) > 0")
    c, xstar, theta_b, clipped = eq5_limits(D0, R0, alpha)
    integral = float(eq5_integral(c, xstar, theta_b))
    return 2.0 * (1.0 - eps) * math.sqrt(2.0 * g) * integral, clipped


def eq6_flow(D0: float, S0: float, eps: float, g: float = G_DEFAULT) -> float:
    """Eq. 6: Q = (1 - eps) D0 sqrt(2 g S0) [m^2/s] (the D0 << R0 limit of Eq. 5)."""
    return (1.0 - eps) * D0 * math.sqrt(2.0 * g * S0)


# ---------------------------------------------------------------------------------------------
# result type


@dataclass(frozen=True)
class ArchResult:
    """One evaluation of the arch model. SI units; None where the model gives no value."""

    #: particle diameter [m]
    d: float
    #: slot width [m]
    D: float
    #: interparticle friction angle [deg]
    phi_deg: float
    #: porosity at the aperture [-]
    eps: float
    closure: str
    kp: float
    #: gravity [m/s^2]
    g: float
    status: Reason
    #: effective opening D - kp d [m]
    D0: float
    #: number of arch particles (integer-valued except for A-real, span, span-inner)
    M: float | None = None
    #: angle between neighbours [rad]
    delta_alpha: float | None = None
    #: half the centre angle of the arch [rad]
    alpha: float | None = None
    #: arch radius [m]
    R0: float | None = None
    #: arch apex height above the aperture, Eq. 2 [m]
    S0: float | None = None
    #: Eq. 5 flow per unit slot length (solid volume) [m^2/s]
    Q_eq5: float | None = None
    #: Eq. 6 flow per unit slot length [m^2/s]
    Q_eq6: float | None = None
    #: fraction of [0, D0/2] where S(x) < 0 was clipped to 0 in Eq. 5 [-]
    clipped_fraction: float | None = None
    #: LHS - RHS of the arch equation (printed tan form) at the root [-]
    eq1_residual: float | None = None
    #: sign changes of the residual found by the bracket scan (1 expected)
    sign_changes: int = 0
    #: human-readable detail of a failure
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status == Reason.OK

    @property
    def reason(self) -> str:
        """Text of the status (with detail where there is one)."""
        text = REASON_TEXT[self.status]
        return f"{text} ({self.detail})" if self.detail else text

    @property
    def delta_alpha_deg(self) -> float | None:
        return None if self.delta_alpha is None else math.degrees(self.delta_alpha)

    @property
    def alpha_deg(self) -> float | None:
        return None if self.alpha is None else math.degrees(self.alpha)

    def mass_flow(self, rho: float, L: float, flow: str = "eq5") -> float | None:
        """Mass flow W = rho L Q [kg/s] through a slot of length L [m], particle density rho [kg/m^3]."""
        q = {"eq5": self.Q_eq5, "eq6": self.Q_eq6}[flow]
        return None if q is None else rho * L * q

    def raise_for_status(self) -> ArchResult:
        """Return self if OK, else raise the :class:`ArchModelError` subclass of ``status``."""
        if self.status != Reason.OK:
            raise _EXCEPTIONS[self.status](self.reason)
        return self

    def as_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["status"] = self.status.name
        out["reason"] = self.reason
        out["delta_alpha_deg"] = self.delta_alpha_deg
        out["alpha_deg"] = self.alpha_deg
        return out


# ---------------------------------------------------------------------------------------------
# scalar model


def _finite(x: float) -> bool:
    return isinstance(x, (int, float, np.floating, np.integer)) and math.isfinite(x)


def validate_inputs(d: float, D: float, phi_deg: float, eps: float, kp: float, g: float) -> None:
    """Raise ValueError naming the parameter and its range when an input is invalid."""
    checks = (
        ("d", d, lambda v: v > 0.0, "> 0 m"),
        ("D", D, lambda v: v > 0.0, "> 0 m"),
        ("phi_deg", phi_deg, lambda v: 0.0 < v < 90.0, "in (0, 90) deg"),
        ("eps", eps, lambda v: 0.0 <= v < 1.0, "in [0, 1)"),
        ("kp", kp, lambda v: v >= 0.0, ">= 0"),
        ("g", g, lambda v: v > 0.0, "> 0 m/s^2"),
    )
    for name, value, ok, rng in checks:
        if not _finite(value) or not ok(float(value)):
            raise ValueError(f"{name} must be finite and {rng}; got {value!r}")


def _fixed_residual(phi: float, M: float, k: float, derived: bool):
    m2 = M - 2.0
    if derived:

        def f(da: float) -> float:
            al = k * da + phi
            return 2.0 * math.cos(da + phi) * math.sin(al) - m2 * math.sin(da + phi) * math.cos(al)

    else:

        def f(da: float) -> float:
            al = k * da + phi
            return _SQRT2 * math.cos(da - phi) * math.sin(al) - m2 * math.sin(da + phi) * math.cos(al)

    return f


def span_alpha_m(da: float, q: float) -> tuple[float, float]:
    """Span closures: (alpha [rad], M) for neighbour angle da [rad], q = 2 * half span / d.

    R0 sin(alpha) = q d / 2 with R0 = d / (2 sin(da/2)) gives sin(alpha) = q sin(da/2);
    alpha = (M - 1) da / 2 gives M. At da = 0 the limit M = 1 + q is used.
    """
    z = min(q * math.sin(0.5 * da), 1.0)
    al = math.asin(z)
    return al, (1.0 + 2.0 * al / da) if da > 0.0 else 1.0 + q


def _span_residual(phi: float, q: float):
    def f(da: float) -> float:
        al, M = span_alpha_m(da, q)
        return _SQRT2 * math.cos(da - phi) * math.sin(al + phi) - (M - 2.0) * math.sin(da + phi) * math.cos(
            al + phi
        )

    return f


def predict(
    d: float,
    D: float,
    phi_deg: float,
    eps: float,
    *,
    closure: str = DEFAULT_CLOSURE,
    kp: float = KP_DEFAULT,
    g: float = G_DEFAULT,
    n_scan: int = N_SCAN,
) -> ArchResult:
    """Evaluate the free-fall arch model for one case.

    Parameters: particle diameter ``d`` [m], slot width ``D`` [m], interparticle friction
    angle ``phi_deg`` [deg], porosity ``eps`` [-], ``closure`` (a key of :data:`CLOSURES`),
    ``kp`` (D0 = D - kp d), gravity ``g`` [m/s^2], ``n_scan`` scan intervals of the bracket.

    Returns an :class:`ArchResult`; failures are flagged in ``status`` (see the module
    docstring), never NaN. Invalid inputs raise ValueError.
    """
    cl = get_closure(closure)
    validate_inputs(d, D, phi_deg, eps, kp, g)
    d, D, phi_deg, eps, kp, g = float(d), float(D), float(phi_deg), float(eps), float(kp), float(g)
    base = dict(d=d, D=D, phi_deg=phi_deg, eps=eps, closure=cl.name, kp=kp, g=g)
    D0 = D - kp * d
    if D0 <= 0.0:
        return ArchResult(**base, status=Reason.NO_OPENING, D0=D0, Q_eq5=0.0, Q_eq6=0.0)
    if D0 < d:
        return ArchResult(**base, status=Reason.OPENING_BELOW_D, D0=D0, detail=f"D0/d = {D0 / d:.4g}")
    phi = math.radians(phi_deg)

    if cl.m_rule == "span":
        q = (D0 + cl.span_extra * d) / d
        f = _span_residual(phi, q)
        hi = 2.0 * math.asin(min(1.0, math.cos(phi) / q))
        M_fixed = None
    else:
        M_fixed = particle_count(d, D, cl.name)
        assert M_fixed is not None
        if M_fixed < 4.0:
            return ArchResult(
                **base, status=Reason.TOO_FEW_PARTICLES, D0=D0, M=M_fixed, detail=f"M = {M_fixed:.6g}"
            )
        k = 0.5 * (M_fixed - cl.m_offset)
        if cl.equation == "derived" and M_fixed - 2.0 <= 2.0:
            return ArchResult(
                **base,
                status=Reason.NO_ROOT,
                D0=D0,
                M=M_fixed,
                detail="derived closure is an identity at M = 4",
            )
        f = _fixed_residual(phi, M_fixed, k, cl.equation == "derived")
        hi = (_HALF_PI - phi) / k

    da, n_changes = find_first_root_scalar(f, 0.0, hi, n_scan=n_scan)
    if da is None:
        return ArchResult(
            **base, status=Reason.NO_ROOT, D0=D0, M=M_fixed, detail="no sign change in the bracket scan"
        )
    if M_fixed is None:
        alpha, M = span_alpha_m(da, q)
        if M < 4.0:
            return ArchResult(
                **base,
                status=Reason.TOO_FEW_PARTICLES,
                D0=D0,
                M=M,
                sign_changes=n_changes,
                detail=f"M = {M:.6g} at the root",
            )
    else:
        M = M_fixed
        alpha = 0.5 * (M - cl.m_offset) * da
    R0 = d / (2.0 * math.sin(0.5 * da))
    if cl.m_rule == "span":
        # Eq. 2 with the closure's R0 sin(alpha) = (D0 + extra d)/2 substituted, free of the
        # cancellation R0 - R0 cos(alpha) that loses all digits as alpha -> 0 (phi -> 90 deg)
        S0 = 2.0 * R0 * math.sin(0.5 * alpha) ** 2 + 0.5 * cl.span_extra * d / math.tan(alpha)
    else:
        S0 = R0 - 0.5 * D0 / math.tan(alpha)
    residual = arch_equation_residual(da, alpha, M, phi, cl.name)
    common = dict(
        D0=D0, M=M, delta_alpha=da, alpha=alpha, R0=R0, eq1_residual=residual, sign_changes=n_changes
    )
    if not S0 > 0.0:
        return ArchResult(
            **base,
            status=Reason.NONPOSITIVE_HEIGHT,
            S0=S0 if math.isfinite(S0) else None,
            detail=f"S0 = {S0:.4g} m",
            **common,
        )
    c, xstar, theta_b, clipped = eq5_limits(D0, R0, alpha, S0)
    Q5 = 2.0 * (1.0 - eps) * math.sqrt(2.0 * g) * float(eq5_integral(c, xstar, theta_b))
    Q6 = eq6_flow(D0, S0, eps, g)
    values = (da, alpha, R0, S0, Q5, Q6, clipped, residual)
    if not all(math.isfinite(v) for v in values) or not (Q5 > 0.0 and Q6 > 0.0):
        return ArchResult(**base, status=Reason.NUMERICAL, D0=D0, sign_changes=n_changes)
    return ArchResult(**base, status=Reason.OK, S0=S0, Q_eq5=Q5, Q_eq6=Q6, clipped_fraction=clipped, **common)
