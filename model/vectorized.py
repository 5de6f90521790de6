"""Vectorised arch model over arrays of (d, D, phi, eps) for sweeps.

:func:`predict_array` broadcasts its four array arguments (numpy rules) and evaluates
the same model as :func:`model.arch.predict` element-wise, with the root solve
vectorised (:func:`model.solver.find_first_root_vector`: a vectorised bracket scan
plus vectorised safeguarded Illinois iterations). Per element it returns a
:class:`~model.arch.Reason` code in ``status`` (int8); where the status is not OK
the quantities the model cannot give hold 0.0 (never NaN), exactly where the scalar
result holds None; invalid input elements get ``Reason.INVALID_INPUT`` instead of
raising. Units as in :mod:`model.arch` (SI, radians unless ``_deg``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.arch import CLIP_SNAP as _CLIP_SNAP
from model.arch import CLIP_SNAP_ULPS as _CLIP_SNAP_ULPS
from model.arch import (
    DEFAULT_CLOSURE,
    G_DEFAULT,
    KP_DEFAULT,
    ArchResult,
    Reason,
    eq5_integral,
    get_closure,
)
from model.solver import N_SCAN, find_first_root_vector

_SQRT2 = np.sqrt(2.0)
_HALF_PI = 0.5 * np.pi


@dataclass(frozen=True)
class ArchArrays:
    """Element-wise model outputs, all of the broadcast input shape. 0.0 where undefined."""

    closure: str
    kp: float
    g: float
    #: inputs, broadcast: particle diameter [m], slot width [m], friction angle [deg], porosity [-]
    d: np.ndarray
    D: np.ndarray
    phi_deg: np.ndarray
    eps: np.ndarray
    #: :class:`~model.arch.Reason` codes, int8
    status: np.ndarray
    #: effective opening D - kp d [m] (0.0 for invalid input)
    D0: np.ndarray
    #: number of arch particles (0.0 where not determined)
    M: np.ndarray
    #: neighbour angle [rad]
    delta_alpha: np.ndarray
    #: half centre angle [rad]
    alpha: np.ndarray
    #: arch radius [m]
    R0: np.ndarray
    #: apex height above the aperture [m]
    S0: np.ndarray
    #: Eq. 5 and Eq. 6 flows per unit slot length [m^2/s]
    Q_eq5: np.ndarray
    Q_eq6: np.ndarray
    #: fraction of [0, D0/2] clipped in Eq. 5 [-]
    clipped_fraction: np.ndarray
    #: LHS - RHS of the arch equation (printed tan form) at the root [-]
    eq1_residual: np.ndarray
    #: sign changes found by the bracket scan
    sign_changes: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of the elements with status OK."""
        return self.status == Reason.OK

    @property
    def delta_alpha_deg(self) -> np.ndarray:
        return np.degrees(self.delta_alpha)

    @property
    def alpha_deg(self) -> np.ndarray:
        return np.degrees(self.alpha)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.status.shape

    def result(self, index: int | tuple[int, ...]) -> ArchResult:
        """The element at ``index`` as an :class:`~model.arch.ArchResult` (None for the 0.0 fills).

        Not defined for INVALID_INPUT elements (ValueError): the scalar API raises for those.
        """
        status = Reason(int(self.status[index]))
        if status == Reason.INVALID_INPUT:
            raise ValueError(f"element {index} has invalid input")
        defined = _DEFINED[status]
        if status == Reason.NO_ROOT and get_closure(self.closure).m_rule == "span":
            defined = set()  # the span closures get M from the root
        vals = {}
        for name in (
            "M",
            "delta_alpha",
            "alpha",
            "R0",
            "S0",
            "Q_eq5",
            "Q_eq6",
            "clipped_fraction",
            "eq1_residual",
        ):
            vals[name] = float(getattr(self, name)[index]) if name in defined else None
        return ArchResult(
            d=float(self.d[index]),
            D=float(self.D[index]),
            phi_deg=float(self.phi_deg[index]),
            eps=float(self.eps[index]),
            closure=self.closure,
            kp=self.kp,
            g=self.g,
            status=status,
            D0=float(self.D0[index]),
            sign_changes=int(self.sign_changes[index]),
            **vals,
        )


#: which optional fields are defined for each status (span closures: no M without a root, see result())
_ALL = {"M", "delta_alpha", "alpha", "R0", "S0", "Q_eq5", "Q_eq6", "clipped_fraction", "eq1_residual"}
_DEFINED: dict[Reason, set[str]] = {
    Reason.OK: _ALL,
    Reason.NO_OPENING: {"Q_eq5", "Q_eq6"},
    Reason.OPENING_BELOW_D: set(),
    Reason.TOO_FEW_PARTICLES: {"M"},
    Reason.NO_ROOT: {"M"},
    Reason.NONPOSITIVE_HEIGHT: {"M", "delta_alpha", "alpha", "R0", "S0", "eq1_residual"},
    Reason.NUMERICAL: set(),
}


def _residual_printed_tan(da, alpha, M, phi, derived: bool):
    t = np.tan(phi)
    sd, cd = np.sin(da), np.cos(da)
    num = 2.0 * (cd - t * sd) if derived else _SQRT2 * (cd + t * sd)
    lhs = num / ((M - 2.0) * (sd + t * cd))
    rhs = (np.cos(alpha) - t * np.sin(alpha)) / (np.sin(alpha) + t * np.cos(alpha))
    return lhs - rhs


def _span_alpha_m(da, q):
    z = np.minimum(q * np.sin(0.5 * da), 1.0)
    al = np.arcsin(z)
    safe = np.where(da > 0.0, da, 1.0)
    return al, np.where(da > 0.0, 1.0 + 2.0 * al / safe, 1.0 + q)


def predict_array(
    d: np.ndarray | float,
    D: np.ndarray | float,
    phi_deg: np.ndarray | float,
    eps: np.ndarray | float,
    *,
    closure: str = DEFAULT_CLOSURE,
    kp: float = KP_DEFAULT,
    g: float = G_DEFAULT,
    n_scan: int = N_SCAN,
) -> ArchArrays:
    """Arch model on broadcast arrays: d [m], D [m], phi_deg [deg], eps [-]; see the module docstring."""
    cl = get_closure(closure)
    if not (np.isfinite(kp) and kp >= 0.0):
        raise ValueError(f"kp must be finite and >= 0; got {kp!r}")
    if not (np.isfinite(g) and g > 0.0):
        raise ValueError(f"g must be finite and > 0 m/s^2; got {g!r}")
    bd, bD, bphi, beps = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (d, D, phi_deg, eps)))
    shape = bd.shape
    dd, DD, pd, ee = (np.ascontiguousarray(a).ravel() for a in (bd, bD, bphi, beps))
    n = dd.shape[0]
    status = np.zeros(n, dtype=np.int8)
    out = {
        name: np.zeros(n)
        for name in (
            "D0",
            "M",
            "delta_alpha",
            "alpha",
            "R0",
            "S0",
            "Q_eq5",
            "Q_eq6",
            "clipped_fraction",
            "eq1_residual",
        )
    }
    sign_changes = np.zeros(n, dtype=np.int64)

    with np.errstate(all="ignore"):
        finite = np.isfinite(dd) & np.isfinite(DD) & np.isfinite(pd) & np.isfinite(ee)
        valid = finite & (dd > 0) & (DD > 0) & (pd > 0) & (pd < 90) & (ee >= 0) & (ee < 1)
        status[~valid] = Reason.INVALID_INPUT
        D0 = np.where(valid, DD - kp * dd, 0.0)
        out["D0"] = D0
        todo = valid.copy()
        no_open = todo & (D0 <= 0.0)
        status[no_open] = Reason.NO_OPENING
        todo &= ~no_open
        below = todo & (D0 < dd)
        status[below] = Reason.OPENING_BELOW_D
        todo &= ~below
        phi = np.radians(pd)

        if cl.m_rule == "span":
            q = np.where(todo, (D0 + cl.span_extra * dd) / np.where(todo, dd, 1.0), 4.0)
            hi = 2.0 * np.arcsin(np.minimum(1.0, np.cos(phi) / q))
        else:
            x = np.pi * DD / (2.0 * np.where(valid, dd, 1.0))
            M = {"floor": np.floor(x), "round": np.floor(x + 0.5), "real": x}[cl.m_rule]
            M = np.where(valid, M, 0.0)
            few = todo & (M < 4.0)
            status[few] = Reason.TOO_FEW_PARTICLES
            out["M"] = np.where(todo, M, 0.0)
            todo &= ~few
            if cl.equation == "derived":
                degenerate = todo & (M - 2.0 <= 2.0)
                status[degenerate] = Reason.NO_ROOT
                todo &= ~degenerate
            k = 0.5 * (M - cl.m_offset)
            hi = (_HALF_PI - phi) / np.where(todo, k, 1.0)

        idx = np.flatnonzero(todo)
        phi_s = phi[idx]
        if cl.m_rule == "span":
            q_s = q[idx]

            def f(x, i):
                ph, qq = phi_s[i], q_s[i]
                al, mm = _span_alpha_m(x, qq)
                return _SQRT2 * np.cos(x - ph) * np.sin(al + ph) - (mm - 2.0) * np.sin(x + ph) * np.cos(
                    al + ph
                )
        else:
            m2_s = M[idx] - 2.0
            k_s = k[idx]
            derived = cl.equation == "derived"

            def f(x, i):
                ph = phi_s[i]
                al = k_s[i] * x + ph
                a_num = 2.0 * np.cos(x + ph) if derived else _SQRT2 * np.cos(x - ph)
                return a_num * np.sin(al) - m2_s[i] * np.sin(x + ph) * np.cos(al)

        root, found, count = find_first_root_vector(f, np.zeros(idx.shape[0]), hi[idx], n_scan=n_scan)
        sign_changes[idx] = count
        status[idx[~found]] = Reason.NO_ROOT
        idx, da = idx[found], root[found]
        if cl.m_rule == "span":
            alpha, Mr = _span_alpha_m(da, q[idx])
            out["M"][idx] = Mr
            few = Mr < 4.0
            status[idx[few]] = Reason.TOO_FEW_PARTICLES
            idx, da, alpha, Mr = idx[~few], da[~few], alpha[~few], Mr[~few]
        else:
            Mr = M[idx]
            alpha = 0.5 * (Mr - cl.m_offset) * da
        dloc, D0loc, ph = dd[idx], D0[idx], phi[idx]
        R0 = dloc / (2.0 * np.sin(0.5 * da))
        c = 0.5 * D0loc / np.tan(alpha)
        if cl.m_rule == "span":  # Eq. 2 in the cancellation-free form of model.arch.predict
            S0 = 2.0 * R0 * np.sin(0.5 * alpha) ** 2 + 0.5 * cl.span_extra * dloc / np.tan(alpha)
        else:
            S0 = R0 - c
        resid = _residual_printed_tan(da, alpha, Mr, ph, cl.equation == "derived")
        for name, val in (("delta_alpha", da), ("alpha", alpha), ("R0", R0), ("eq1_residual", resid)):
            out[name][idx] = val
        out["S0"][idx] = np.where(np.isfinite(S0), S0, 0.0)
        low = ~(S0 > 0.0)
        status[idx[low]] = Reason.NONPOSITIVE_HEIGHT
        keep = ~low
        idx, c, S0, R0, D0loc = idx[keep], c[keep], S0[keep], R0[keep], D0loc[keep]
        xstar = np.sqrt(S0 * (R0 + c))
        half = 0.5 * D0loc
        clipped_case = xstar <= half
        theta_b = np.where(clipped_case, _HALF_PI, np.arcsin(np.minimum(1.0, half / xstar)))
        clipped = np.where(clipped_case, 1.0 - xstar / half, 0.0)
        snap = np.maximum(_CLIP_SNAP, _CLIP_SNAP_ULPS * np.finfo(np.float64).eps * R0 / S0)
        clipped = np.where(clipped > snap, clipped, 0.0)
        e_s = ee[idx]
        Q5 = 2.0 * (1.0 - e_s) * np.sqrt(2.0 * g) * eq5_integral(c, xstar, theta_b)
        Q6 = (1.0 - e_s) * D0loc * np.sqrt(2.0 * g * S0)
        out["Q_eq5"][idx] = Q5
        out["Q_eq6"][idx] = Q6
        out["clipped_fraction"][idx] = clipped

        # safety net: nothing non-finite leaves; a non-finite OK element becomes NUMERICAL
        bad = np.zeros(n, dtype=bool)
        for arr in out.values():
            bad |= ~np.isfinite(arr)
        bad |= (status == Reason.OK) & ~((out["Q_eq5"] > 0) & (out["Q_eq6"] > 0))
        if bad.any():
            status[bad] = Reason.NUMERICAL
            for arr in out.values():
                arr[bad] = 0.0

    # undefined quantities are exactly 0.0 (matching None in the scalar result)
    for code, defined in _DEFINED.items():
        if code == Reason.OK:
            continue
        sel = status == code
        if sel.any():
            for name in _ALL - defined:
                out[name][sel] = 0.0
    sel = status == Reason.INVALID_INPUT
    for arr in out.values():
        arr[sel] = 0.0

    kw = {name: arr.reshape(shape) for name, arr in out.items()}
    return ArchArrays(
        closure=cl.name,
        kp=float(kp),
        g=float(g),
        d=bd.copy(),
        D=bD.copy(),
        phi_deg=bphi.copy(),
        eps=beps.copy(),
        status=status.reshape(shape),
        sign_changes=sign_changes.reshape(shape),
        **kw,
    )


__all__ = ["ArchArrays", "predict_array"]
