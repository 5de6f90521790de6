"""Root finding for the arch equation: scan for sign changes, then refine.

Both a scalar (pure ``math``, used by :func:`model.arch.predict`) and an
element-wise vectorised (numpy, used by :func:`model.vectorized.predict_array`)
implementation of the *same* algorithm:

1. **Scan.** ``f`` is evaluated on ``n_scan + 1`` equally spaced points of the
   bracket ``[lo, hi]``; every interval whose end values differ in sign
   (a value ``>= 0`` counts as non-negative) is a sign change. The number of
   sign changes is returned; the *first* one (smallest abscissa) is refined.
2. **Refine** with false position (regula falsi) in its Illinois form: the
   secant of the two bracket ends, and whenever an end is kept twice in a row
   its function value is halved, which removes the one-sided stagnation of plain
   false position (superlinear, order ~1.44). It is safeguarded by bisection:
   a bisection step is taken whenever the secant point is not strictly inside
   the bracket or the bracket has not at least halved over the last two steps,
   so the iteration never takes more than about twice the steps of bisection.
   It stops when the bracket is narrower than ``2 * machine_epsilon * |x|``
   (full double precision) or ``f`` is exactly 0.

Written for warpdem; no code taken from other projects.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: machine epsilon of float64
_EPS = float(np.finfo(np.float64).eps)
#: iteration cap of the refinement (bisection alone needs < 1100 steps for any float64 bracket;
#: the safeguard guarantees at least one halving per two steps, so 200 is reached only on a bug)
MAX_ITER = 200
#: default number of scan intervals of the bracket
N_SCAN = 16


def _tolerance(a: float, b: float) -> float:
    return 2.0 * _EPS * max(abs(a), abs(b)) + 1e-300


def refine_scalar(
    f: Callable[[float], float], a: float, b: float, fa: float, fb: float, *, max_iter: int = MAX_ITER
) -> float:
    """Refine a root of ``f`` inside the bracket ``[a, b]`` (``fa``, ``fb`` of opposite sign or zero).

    Safeguarded Illinois false position; see the module docstring. Returns the last
    iterate, which lies within the final bracket (width <= 2 eps |x|).
    """
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    w1 = w2 = abs(b - a) * 2.0  # widths one and two steps ago (none yet: no forced bisection)
    for _ in range(max_iter):
        width = abs(b - a)
        if width <= _tolerance(a, b):
            break
        denom = fb - fa
        x = b - fb * (b - a) / denom if denom != 0.0 else 0.5 * (a + b)
        lo, hi = (a, b) if a < b else (b, a)
        if not (lo < x < hi) or width > 0.5 * w2:
            x = 0.5 * (a + b)
        w2, w1 = w1, width
        fx = f(x)
        if fx == 0.0:
            return x
        if (fx < 0.0) != (fb < 0.0):
            a, fa = b, fb
        else:
            fa *= 0.5
        b, fb = x, fx
    return b


def find_first_root_scalar(
    f: Callable[[float], float], lo: float, hi: float, *, n_scan: int = N_SCAN
) -> tuple[float | None, int]:
    """Scan ``[lo, hi]`` for sign changes of ``f`` and refine the first one.

    Returns ``(root, n_sign_changes)``; ``root`` is None when no sign change was found.
    """
    step = (hi - lo) / n_scan
    x_prev = lo
    f_prev = f(lo)
    first: tuple[float, float, float, float] | None = None
    count = 0
    for j in range(1, n_scan + 1):
        x = hi if j == n_scan else lo + step * j
        fx = f(x)
        if (fx < 0.0) != (f_prev < 0.0):
            count += 1
            if first is None:
                first = (x_prev, x, f_prev, fx)
        x_prev, f_prev = x, fx
    if first is None:
        return None, 0
    return refine_scalar(f, *first), count


def find_first_root_vector(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    n_scan: int = N_SCAN,
    max_iter: int = MAX_ITER,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Element-wise version of :func:`find_first_root_scalar`.

    ``f(x, index)`` evaluates the residual of the elements ``index`` (an integer array
    into the 1-D ``lo``/``hi``) at abscissae ``x`` (same shape as ``index``, or with a
    leading scan axis). Returns ``(root, found, n_sign_changes)``; ``root`` is 0.0 where
    ``found`` is False.
    """
    n = lo.shape[0]
    idx_all = np.arange(n)
    frac = np.linspace(0.0, 1.0, n_scan + 1)[:, None]
    grid = lo[None, :] + (hi - lo)[None, :] * frac
    grid[-1] = hi
    fg = f(grid, idx_all)
    neg = fg < 0.0
    change = neg[:-1] != neg[1:]
    count = change.sum(axis=0)
    found = count > 0
    j = np.argmax(change, axis=0)
    a = grid[j, idx_all]
    b = grid[j + 1, idx_all]
    fa = fg[j, idx_all]
    fb = fg[j + 1, idx_all]
    root = np.where(found, b, 0.0)

    # refine only the elements with a bracket; exact zeros at the ends are roots already
    zero_a = found & (fa == 0.0)
    zero_b = found & (fb == 0.0) & ~zero_a
    root[zero_a] = a[zero_a]
    root[zero_b] = b[zero_b]
    act = np.flatnonzero(found & ~zero_a & ~zero_b)
    a, b, fa, fb = a[act], b[act], fa[act], fb[act]
    w1 = np.abs(b - a) * 2.0
    w2 = w1.copy()
    live = np.ones(act.shape[0], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(max_iter):
            width = np.abs(b - a)
            tol = 2.0 * _EPS * np.maximum(np.abs(a), np.abs(b)) + 1e-300
            live &= width > tol
            if not live.any():
                break
            sel = np.flatnonzero(live)
            asel, bsel, fasel, fbsel, wsel = a[sel], b[sel], fa[sel], fb[sel], width[sel]
            denom = fbsel - fasel
            x = bsel - fbsel * (bsel - asel) / denom
            mid = 0.5 * (asel + bsel)
            lo_s = np.minimum(asel, bsel)
            hi_s = np.maximum(asel, bsel)
            bisect = ~((x > lo_s) & (x < hi_s)) | (wsel > 0.5 * w2[sel]) | (denom == 0.0)
            x = np.where(bisect, mid, x)
            w2[sel] = w1[sel]
            w1[sel] = wsel
            fx = f(x, act[sel])
            hit = fx == 0.0
            other_side = (fx < 0.0) != (fbsel < 0.0)
            a[sel] = np.where(other_side, bsel, asel)
            fa[sel] = np.where(other_side, fbsel, 0.5 * fasel)
            b[sel] = x
            fb[sel] = fx
            if hit.any():
                # exact root: collapse the bracket so the element stops
                a[sel[hit]] = x[hit]
    root[act] = b
    return root, found, count
