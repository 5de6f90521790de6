"""Inversions of the arch model: slot length from measured mass flows, d from a measured Q.

* :func:`fit_slot_length`: the one slot length L [m] that best turns model flows per unit
  length Q_i [m^2/s] into measured mass flows W_i [kg/s] (W = rho L Q). W is linear in L,
  so the least-squares L is closed-form: minimising the squared *relative* errors
  sum ((rho L Q_i - W_i) / W_i)^2 gives L = sum(a_i) / sum(a_i^2) with a_i = rho Q_i / W_i;
  ``weighting="absolute"`` minimises sum (rho L Q_i - W_i)^2 instead.
* :func:`invert_d`: every particle diameter d [m] in a range whose model flow equals a
  measured Q. With the integer-M closures, M = floor(pi D / (2 d)) jumps at
  d = pi D / (2 m), so Q(d) is saw-toothed: it is continuous only between jumps and may
  cross the target once per tooth. The range is cut at *every* M jump, each piece is
  scanned for sign changes of Q(d) - Q_target (vectorised) and each is refined (the
  scalar safeguarded Illinois of :mod:`model.solver`). Targets that fall inside a jump
  (no d gives them exactly) are reported as gaps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from model.arch import DEFAULT_CLOSURE, G_DEFAULT, KP_DEFAULT, get_closure, predict
from model.beverloo import C_DEFAULT, K_DEFAULT, beverloo_slot
from model.solver import refine_scalar
from model.vectorized import predict_array

FLOWS = ("eq5", "eq6", "beverloo")


@dataclass(frozen=True)
class SlotFit:
    """Result of :func:`fit_slot_length`."""

    #: fitted slot length [m]
    L: float
    #: model mass flows at the fitted L [kg/s]
    W_model: np.ndarray
    #: (W_model - W_measured) / W_measured * 100 [%]
    errors_pct: np.ndarray
    weighting: str


def fit_slot_length(
    Q_model: Sequence[float] | np.ndarray,
    W_measured: Sequence[float] | np.ndarray,
    rho: float | Sequence[float] | np.ndarray,
    *,
    weighting: str = "relative",
) -> SlotFit:
    """Least-squares slot length L [m] from model flows Q_model [m^2/s] and measured W [kg/s].

    ``rho`` is the particle density [kg/m^3] (scalar or per row).
    """
    q = np.asarray(Q_model, dtype=float)
    w = np.asarray(W_measured, dtype=float)
    r = np.broadcast_to(np.asarray(rho, dtype=float), q.shape)
    if q.shape != w.shape or q.ndim != 1 or q.size == 0:
        raise ValueError("Q_model and W_measured must be 1-D arrays of the same non-zero length")
    if not (np.all(np.isfinite(q)) and np.all(q > 0) and np.all(w > 0) and np.all(r > 0)):
        raise ValueError("Q_model, W_measured and rho must be finite and > 0")
    if weighting == "relative":
        a = r * q / w
        L = float(a.sum() / (a * a).sum())
    elif weighting == "absolute":
        a = r * q
        L = float((a * w).sum() / (a * a).sum())
    else:
        raise ValueError(f"weighting must be 'relative' or 'absolute'; got {weighting!r}")
    W_model = r * L * q
    return SlotFit(L=L, W_model=W_model, errors_pct=(W_model - w) / w * 100.0, weighting=weighting)


def model_flow(
    d: np.ndarray | float,
    D: np.ndarray | float,
    phi_deg: np.ndarray | float,
    eps: np.ndarray | float,
    *,
    flow: str = "eq5",
    closure: str = DEFAULT_CLOSURE,
    kp: float = KP_DEFAULT,
    g: float = G_DEFAULT,
    C: float = C_DEFAULT,
    k: float = K_DEFAULT,
) -> tuple[np.ndarray, np.ndarray]:
    """(Q [m^2/s], ok mask) of one flow law ("eq5", "eq6", "beverloo") on broadcast arrays."""
    if flow == "beverloo":
        q = np.asarray(beverloo_slot(d, D, eps, C=C, k=k, g=g), dtype=float)
        return q, q > 0
    if flow not in FLOWS:
        raise ValueError(f"flow must be one of {', '.join(FLOWS)}; got {flow!r}")
    res = predict_array(d, D, phi_deg, eps, closure=closure, kp=kp, g=g)
    return (res.Q_eq5 if flow == "eq5" else res.Q_eq6), res.ok


def fit_slot_length_to_rows(
    d: Sequence[float] | np.ndarray,
    D: Sequence[float] | np.ndarray,
    phi_deg: Sequence[float] | np.ndarray,
    eps: Sequence[float] | np.ndarray,
    rho: Sequence[float] | np.ndarray,
    W_measured: Sequence[float] | np.ndarray,
    *,
    flow: str = "eq5",
    closure: str = DEFAULT_CLOSURE,
    weighting: str = "relative",
) -> SlotFit:
    """Fit L [m] to measured mass flows W [kg/s] of rows (d, D [m], phi [deg], eps, rho [kg/m^3])."""
    q, ok = model_flow(
        np.asarray(d, float),
        np.asarray(D, float),
        np.asarray(phi_deg, float),
        np.asarray(eps, float),
        flow=flow,
        closure=closure,
    )
    if not np.all(ok):
        raise ValueError(f"the model ({flow}, closure {closure}) has no flow for rows {np.flatnonzero(~ok)}")
    return fit_slot_length(q, W_measured, rho, weighting=weighting)


@dataclass(frozen=True)
class DSolution:
    """One d with model Q(d) = Q_target."""

    #: particle diameter [m]
    d: float
    #: number of arch particles at d
    M: float
    #: model flow at d [m^2/s]
    Q: float


@dataclass(frozen=True)
class DInversion:
    """Result of :func:`invert_d`: all solutions in the range, and targets inside M jumps."""

    Q_target: float
    D: float
    phi_deg: float
    eps: float
    closure: str
    flow: str
    d_min: float
    d_max: float
    #: constant-M pieces of [d_min, d_max] that were scanned
    segments: int
    solutions: list[DSolution] = field(default_factory=list)
    #: (d at the jump [m], Q on the small-d side, Q on the large-d side) where the target lies in the jump
    gaps: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def d_values(self) -> list[float]:
        return [s.d for s in self.solutions]


def m_jumps(D: float, d_min: float, d_max: float, closure: str = DEFAULT_CLOSURE) -> list[float]:
    """The particle diameters [m] in (d_min, d_max) where the closure's integer M changes, ascending."""
    rule = get_closure(closure).m_rule
    if rule not in ("floor", "round"):
        return []
    shift = 0.0 if rule == "floor" else 0.5  # M = floor(x + shift), x = pi D / (2 d)
    x_lo, x_hi = math.pi * D / (2.0 * d_max), math.pi * D / (2.0 * d_min)
    m_first = math.floor(x_lo + shift) + 1
    m_last = math.ceil(x_hi + shift) - 1
    out = [math.pi * D / (2.0 * (m - shift)) for m in range(m_first, m_last + 1)]
    return sorted(x for x in out if d_min < x < d_max)


def invert_d(
    Q_target: float,
    D: float,
    phi_deg: float,
    eps: float,
    *,
    closure: str = DEFAULT_CLOSURE,
    flow: str = "eq5",
    d_min: float | None = None,
    d_max: float | None = None,
    points_per_segment: int = 9,
    points_if_continuous: int = 257,
) -> DInversion:
    """Every d [m] in [d_min, d_max] with model Q(d; D [m], phi [deg], eps) = Q_target [m^2/s].

    Defaults: d_min = D / 200, d_max = D / 2.5 (where D0 = D - 1.5 d reaches d).
    ``flow`` is "eq5" or "eq6". Every constant-M piece is scanned with
    ``points_per_segment`` points (the real-M closures with ``points_if_continuous``).
    """
    if flow not in ("eq5", "eq6"):
        raise ValueError(f"flow must be 'eq5' or 'eq6'; got {flow!r}")
    if not (math.isfinite(Q_target) and Q_target > 0):
        raise ValueError(f"Q_target must be finite and > 0 m^2/s; got {Q_target!r}")
    get_closure(closure)
    d_min = D / 200.0 if d_min is None else float(d_min)
    d_max = D / 2.5 if d_max is None else float(d_max)
    if not 0.0 < d_min < d_max:
        raise ValueError(f"need 0 < d_min < d_max; got d_min={d_min!r}, d_max={d_max!r}")
    jumps = m_jumps(D, d_min, d_max, closure)
    edges = [d_min, *jumps, d_max]
    rel = 1e-10  # nudge off the jumps so a piece's points all have its M
    n_pts = (
        points_per_segment
        if jumps or get_closure(closure).m_rule in ("floor", "round")
        else (points_if_continuous)
    )
    pieces = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        a = lo * (1.0 + rel) if lo != d_min else lo
        b = hi * (1.0 - rel) if hi != d_max else hi
        pieces.append(np.geomspace(a, b, n_pts))
    grid = np.stack(pieces)  # (segments, n_pts)
    res = predict_array(grid, D, phi_deg, eps, closure=closure)
    q = res.Q_eq5 if flow == "eq5" else res.Q_eq6
    ok = res.ok

    def residual(dv: float) -> float:
        r = predict(dv, D, phi_deg, eps, closure=closure)
        if not r.ok:
            raise _OutOfModel
        return (r.Q_eq5 if flow == "eq5" else r.Q_eq6) - Q_target

    solutions: list[DSolution] = []
    for s in range(grid.shape[0]):
        for j in range(n_pts - 1):
            if not (ok[s, j] and ok[s, j + 1]):
                continue
            fa, fb = q[s, j] - Q_target, q[s, j + 1] - Q_target
            if fa == 0.0 or (fb == 0.0 and j + 1 == n_pts - 1):
                dv = float(grid[s, j] if fa == 0.0 else grid[s, j + 1])
                solutions.append(DSolution(d=dv, M=float(res.M[s, j]), Q=Q_target))
                continue
            if (fa < 0.0) == (fb < 0.0) or fb == 0.0:
                continue  # no sign change (an exact zero at fb is the next interval's fa)
            try:
                dv = refine_scalar(residual, float(grid[s, j]), float(grid[s, j + 1]), float(fa), float(fb))
            except _OutOfModel:
                continue
            r = predict(dv, D, phi_deg, eps, closure=closure)
            solutions.append(DSolution(d=dv, M=float(r.M), Q=float(r.Q_eq5 if flow == "eq5" else r.Q_eq6)))
    gaps: list[tuple[float, float, float]] = []
    for s, x in enumerate(jumps):
        q_small, q_large = q[s, -1], q[s + 1, 0]
        if ok[s, -1] and ok[s + 1, 0] and min(q_small, q_large) < Q_target < max(q_small, q_large):
            gaps.append((x, float(q_small), float(q_large)))
    solutions.sort(key=lambda z: z.d)
    return DInversion(
        Q_target=Q_target,
        D=D,
        phi_deg=phi_deg,
        eps=eps,
        closure=closure,
        flow=flow,
        d_min=d_min,
        d_max=d_max,
        segments=grid.shape[0],
        solutions=solutions,
        gaps=gaps,
    )


class _OutOfModel(Exception):
    pass
