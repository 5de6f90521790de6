"""Centreline velocity profile above the orifice and the two kinematic free-fall-arch heights.

Rule (numpy only; the run loop feeds one :class:`~warpdem.frame.Frame` per discharge sample):

1. Centreline: particles whose centre lies within ``D/4`` of the orifice axis: ``|x - x0| < D/4``
   (2D, and a 3D slot at any depth ``y``); a 3D circle ``sqrt((x-x0)^2 + (y-y0)^2) < D/4``
   (``y - y0`` taken as the minimum image on a periodic depth). The height ``h`` is the centre's
   vertical coordinate (axis ``dim - 1``) above the orifice plane (``y0`` in 2D, ``z0`` in 3D).
2. Bins: one mean diameter ``d`` tall, from ``h = -D`` to at least ``5 D``. Each sample adds, per
   bin, the sum of the vertical velocities and the count of the centreline particles in it.
3. Profile: the samples in the steady window ``[a, b)`` (the flow rate's window) are pooled:
   ``v(h) = sum v / sum count`` (particle-weighted time average; negative = downward).
   Bins with fewer than ``min_count`` particles in total are empty (None in the output).
4. Acceleration: with ``u = -v`` the downward speed and ``E = u^2/2``, the steady material
   (convective) acceleration along the centreline, positive downward, is
   ``a(h) = -dE/dh`` (``= u du/dz`` for a fall of depth ``z = -h``; exactly ``g`` in free fall,
   where ``E = g (S - h)``). ``E`` is smoothed once with the 3-point kernel ``[1, 2, 1]/4`` (end
   bins kept; exact on a linear profile, so free fall is not biased) and differentiated by
   central differences (one-sided at the ends).
5. ``accel_height_m``: scanning upward from the plane, the lowest height ``h >= 0`` at which
   ``a(h)`` falls below ``(1 - tol) g`` (``tol = 0.2``), linearly interpolated between bin centres
   (clipped at 0 when the free fall ends in the bin at the plane). Free fall must hold just below
   it: the bin under the crossing has ``a >= (1 - tol) g``; otherwise (no free fall at the
   orifice, e.g. a uniform field) the height is None with a reason. None too when ``a`` stays
   above the threshold up to the top of the bins, or when an empty bin is met first.
6. ``velocity_min_height_m``: the centre of the bin with the smallest (unsmoothed) ``|v|`` among
   the bins with centres in ``[0, 5 D]`` (the lowest on ties), if it is a minimum inside that
   range: when it falls in the highest populated bin (the speed decreases monotonically up to
   5 D, as in a deep bed's converging flow, or up to a shallow bed's surface) there is no minimum
   to report: None with a reason.
   Smoothing would shift the minimum upward off the sharp kink at the top of a free fall; the
   resolution is one bin (d).
7. Spread: the window's samples are cut into ``batches`` (5) consecutive groups of (nearly) equal
   size; both heights are computed from each group's pooled profile; ``*_stderr_m`` is
   ``sd(batch heights) / sqrt(n)`` over the ``n >= 2`` groups that give a height (None otherwise).
   The reported heights are those of the whole window's profile; the batch mean is given beside.

No value is ever NaN: missing numbers are None with a ``*_reason``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from warpdem.frame import Frame
from warpdem.measure.arch import Orifice

#: Frame fields :meth:`CentrelineProfile.add` reads
PROFILE_FIELDS = frozenset({"position", "velocity"})


def _smooth(e: np.ndarray) -> np.ndarray:
    out = e.copy()
    if e.size >= 3:
        out[1:-1] = 0.25 * e[:-2] + 0.5 * e[1:-1] + 0.25 * e[2:]
    return out


def _deriv(e: np.ndarray, dx: float) -> np.ndarray:
    out = np.full_like(e, np.nan)
    if e.size >= 3:
        out[1:-1] = (e[2:] - e[:-2]) / (2.0 * dx)
    if e.size >= 2:
        out[0] = (e[1] - e[0]) / dx
        out[-1] = (e[-1] - e[-2]) / dx
    return out


def _none_if_nan(a: np.ndarray) -> list[float | None]:
    return [float(x) if math.isfinite(x) else None for x in a.tolist()]


class CentrelineProfile:
    """Accumulates the centreline vertical velocity profile (module doc) and derives the heights.

    ``orifice``: the arch rule's :class:`~warpdem.measure.arch.Orifice` (or its dict); ``d_m``: mean
    diameter [m] (bin height); ``g``: gravity magnitude [m/s^2]."""

    def __init__(
        self,
        orifice: Orifice | Mapping[str, Any],
        d_m: float,
        g: float,
        *,
        tol: float = 0.2,
        batches: int = 5,
        top_D: float = 5.0,
        min_count: int = 1,
    ) -> None:
        self.orifice = Orifice.from_any(orifice)
        if not (math.isfinite(d_m) and d_m > 0):
            raise ValueError(f"d_m must be a length > 0 [m], got {d_m!r}")
        if not (math.isfinite(g) and g > 0):
            raise ValueError(f"g must be > 0 [m/s^2], got {g!r}")
        if not (0 < tol < 1):
            raise ValueError(f"tol must be in (0, 1), got {tol!r}")
        if batches < 1:
            raise ValueError(f"batches must be >= 1, got {batches!r}")
        self.d, self.g, self.tol, self.batches, self.top_D = float(d_m), float(g), float(tol), int(batches), top_D
        self.min_count = int(min_count)
        D = self.orifice.width
        n = int(math.ceil((1.0 + top_D) * D / self.d - 1e-9))
        self.edges = -D + self.d * np.arange(n + 1)
        self.centers = 0.5 * (self.edges[:-1] + self.edges[1:])
        self.times: list[float] = []
        self.sums: list[np.ndarray] = []
        self.counts: list[np.ndarray] = []

    # ---------------------------------------------------------------- accumulation
    def add(self, t: float, frame: Frame) -> None:
        """Bin one sample (needs ``position`` and ``velocity``)."""
        if frame.position is None or frame.velocity is None:
            raise ValueError("CentrelineProfile.add needs the frame fields 'position' and 'velocity'")
        o, dim = self.orifice, frame.dim
        pos = np.asarray(frame.position, dtype=np.float64).reshape(-1, dim)
        vel = np.asarray(frame.velocity, dtype=np.float64).reshape(-1, dim)
        D = o.width
        dx = pos[:, 0] - o.x0
        if dim == 3 and o.shape == "circle":
            dy = pos[:, 1] - o.y0
            if o.depth_period > 0:
                dy = dy - o.depth_period * np.round(dy / o.depth_period)
            on = dx * dx + dy * dy < (D / 4) ** 2
        else:
            on = np.abs(dx) < D / 4
        h = pos[:, dim - 1] - (o.y0 if dim == 2 else o.z0)
        k = np.searchsorted(self.edges, h, side="right") - 1
        on &= (k >= 0) & (k < self.centers.size)
        nb = self.centers.size
        self.sums.append(np.bincount(k[on], weights=vel[on, dim - 1], minlength=nb))
        self.counts.append(np.bincount(k[on], minlength=nb).astype(np.float64))
        self.times.append(float(t))

    # ---------------------------------------------------------------- analysis
    def profile(self, sel: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Pooled profile over the samples ``sel`` (indices; all if None): height, v, count,
        |v|, acceleration (NaN where empty)."""
        nb = self.centers.size
        if sel is None:
            sel = np.arange(len(self.times))
        s = np.zeros(nb)
        c = np.zeros(nb)
        for i in np.asarray(sel, dtype=np.int64).tolist():
            s += self.sums[i]
            c += self.counts[i]
        ok = c >= max(self.min_count, 1)
        v = np.full(nb, np.nan)
        v[ok] = s[ok] / c[ok]
        u = -v
        e = _smooth(0.5 * u * np.abs(u))  # signed u^2/2: an upward-moving bin gives negative E
        a = -_deriv(e, self.d)
        speed = np.abs(v)  # raw: smoothing would push the minimum off a sharp free-fall kink
        return {"height_m": self.centers, "v_m_s": v, "count": c, "speed_m_s": speed, "accel_m_s2": a}

    def heights(self, prof: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """``accel_height_m`` and ``velocity_min_height_m`` (each None + reason when undefined)."""
        hc, a, sp = prof["height_m"], prof["accel_m_s2"], prof["speed_m_s"]
        D = self.orifice.width
        thr = (1.0 - self.tol) * self.g
        out: dict[str, Any] = {}
        # (a) end of free fall, scanning upward from the plane
        i0 = int(np.searchsorted(hc, 0.0))  # first bin centre >= 0
        acc, why = None, ""
        if i0 == 0 or i0 >= hc.size:
            why = "no bins on both sides of the orifice plane"
        else:
            for i in range(i0, hc.size):
                lo, hi = a[i - 1], a[i]
                if not (math.isfinite(lo) and math.isfinite(hi)):
                    why = f"empty centreline bin near h = {hc[i]:.4g} m before the free fall ended"
                    break
                if i == i0 and lo < thr and hi < thr:
                    why = f"no free fall at the orifice (a = {hi:.3g} m/s^2 < {thr:.3g} m/s^2 at the plane)"
                    break
                if hi < thr <= lo:
                    y = hc[i - 1] + (lo - thr) / (lo - hi) * (hc[i] - hc[i - 1])
                    acc = float(max(0.0, y))
                    break
            else:
                why = f"free fall up to the top of the profile ({hc[-1]:.4g} m)"
        out["accel_height_m"] = acc
        if acc is None:
            out["accel_height_reason"] = why
        # (b) velocity minimum between the plane and 5 D
        m = (hc >= 0) & (hc <= self.top_D * D) & np.isfinite(sp)
        if m.any():
            idx = np.flatnonzero(m)
            j = int(np.argmin(sp[idx]))
            if j == idx.size - 1:  # the highest populated bin: no minimum inside the range
                out["velocity_min_height_m"] = None
                out["velocity_min_height_reason"] = (
                    f"no minimum between the plane and 5 D: the centreline speed falls up to the highest "
                    f"populated bin (h = {hc[idx[j]]:.4g} m; the range's top or the bed surface)"
                )
            else:
                out["velocity_min_height_m"] = float(hc[idx[j]])
        else:
            out["velocity_min_height_m"] = None
            out["velocity_min_height_reason"] = "no centreline particles between the plane and 5 D"
        return out

    def summary(self, window_s: tuple[float, float] | None) -> dict[str, Any]:
        """Heights over the steady window with batch standard errors, and the pooled profile."""
        keys = ("accel_height", "velocity_min_height")
        out: dict[str, Any] = {}
        t = np.asarray(self.times, dtype=np.float64)
        if window_s is None:
            sel = np.zeros(0, dtype=np.int64)
            reason = "no steady window"
        else:
            a, b = window_s
            sel = np.flatnonzero((t >= a) & (t < b))
            reason = "no discharge samples in the steady window"
        out["profile_samples"] = int(sel.size)
        if sel.size == 0:
            for k in keys:
                out[f"{k}_m"] = None
                out[f"{k}_reason"] = reason
                out[f"{k}_stderr_m"] = None
            out["profile_height_m"] = self.centers.tolist()
            out["profile_v_m_s"] = [None] * self.centers.size
            return out
        prof = self.profile(sel)
        out.update(self.heights(prof))
        nb = min(self.batches, sel.size)
        per = [self.heights(self.profile(g)) for g in np.array_split(sel, nb)]
        for k in keys:
            hs = np.array([p[f"{k}_m"] for p in per if p[f"{k}_m"] is not None], dtype=np.float64)
            out[f"{k}_batches_m"] = [p[f"{k}_m"] for p in per]
            out[f"{k}_batch_mean_m"] = float(hs.mean()) if hs.size else None
            out[f"{k}_stderr_m"] = float(hs.std(ddof=1) / math.sqrt(hs.size)) if hs.size >= 2 else None
            if hs.size < 2:
                out[f"{k}_stderr_reason"] = f"{hs.size} of {nb} batches give a height (need 2)"
        out["profile_height_m"] = self.centers.tolist()
        out["profile_v_m_s"] = _none_if_nan(prof["v_m_s"])
        out["profile_accel_m_s2"] = _none_if_nan(prof["accel_m_s2"])
        out["profile_count"] = prof["count"].astype(int).tolist()
        out["profile_rule"] = {
            "tol": self.tol,
            "batches": nb,
            "bin_m": self.d,
            "centreline_half_width_m": self.orifice.width / 4,
        }
        return out
