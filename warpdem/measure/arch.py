"""The force-chain arch over the orifice: the rule used live by the run loop and on replay.

Rule (a pure, deterministic function of one Frame; numpy and the standard library only):

1. Geometry (the hopper frame). The vertical is the last axis: ``y`` in 2D, ``z`` in 3D;
   gravity points down it. The orifice centre is ``(x0, y0)`` in 2D, ``(x0, y0, z0)`` in 3D, and
   the floor is the plane through it normal to the vertical (``y = y0`` in 2D, ``z = z0`` in 3D).
   The aperture is the slot ``|x - x0| < D/2`` (2D, or a 3D slot spanning the depth ``y``), or a
   circle of diameter D centred at ``(x0, y0)`` (3D). Heights are particle-centre heights above
   the floor, ``h = y - y0`` (2D) or ``h = z - z0`` (3D).
2. Window. Only particles with ``|x - x0| <= max(window_half_width_D * D, D/2 + (support_reach_d
   + 1) d)`` and ``-D <= h <= window_height_D * D`` take part, where ``d`` is the mean diameter of
   the particles with ``|x - x0| <= window_half_width_D * D`` and ``-D <= h <= window_height_D * D``.
   The result depends only on the particles and contacts inside it.
3. Force-transmitting contacts: particle-particle contacts (``j >= 0``) between two window
   particles with ``fn > threshold``; threshold = ``min_force_N`` if given, else
   ``force_fraction`` x the mean fn of the particle-particle contacts inside the window.
4. Supports (one set per side of the aperture): a window particle touching the floor next to the
   edge (``0 <= |x - x0| - D/2 <= support_reach_d * d`` and ``h <= r (1 + support_gap_r)``) or
   touching the edge itself from the gap side (centre within ``r (1 + support_gap_r)`` of the edge
   ``(x = x0 -+ D/2, h = 0)``).
5. The arch is the left-support-to-right-support path through force-transmitting contacts that
   minimises the maximum height of its particles (bottleneck path). It is found by adding the
   window particles in order of (height, id) to a union-find until one component holds a left
   and a right support; the last particle added is the apex and ``S = h(apex)``. The reported
   particles are the fewest-hop path between the two sides among the particles added so far
   (breadth-first, neighbours in id order), so its highest particle is the apex.
6. 3D: the window is cut into slabs of thickness ``t = slab_d * d`` along the depth ``y``, slab
   k covering ``y0 + (k - 1/2, k + 1/2) * t``; the rule runs in the x-z plane of each slab
   (particles whose centre is in the slab, contacts with both particles in it). On a periodic
   depth (``depth_period`` L > 0) the period is cut into ``n = max(1, round(L / t))`` slabs of
   thickness ``L / n`` the same way, slab indices taken modulo n (so ``y`` needs no wrapping and a
   slab may straddle the box edge). A slot uses every slab, a circle only slab 0 (the plane
   through its centre). ``height_m`` is the mean over the slabs that hold an arch; apex and
   particles are those of the lowest one.

Without a spanning arch (free flow, a broken arch) the result has ``found=False``, ``None``
heights and a ``reason``; it never holds NaN.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from warpdem.frame import Frame

#: Frame fields :func:`find_arch` reads: the loop copies these off the device for a live measurement
ARCH_FIELDS = frozenset({"id", "position", "radius", "i", "j", "fn"})


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class Orifice:
    """The aperture [m]: centre ``(x0, y0)`` in 2D (floor ``y = y0``), ``(x0, y0, z0)`` in 3D
    (floor ``z = z0``; ``y0`` is the centre along the depth), width/diameter D; ``depth_period``:
    the period of a periodic 3D depth (0: walled depth, or 2D)."""

    x0: float
    y0: float
    width: float
    z0: float = 0.0
    shape: str = "slot"  #: "slot" (2D, or 3D slot across x spanning the depth y) or "circle" (3D)
    depth_period: float = 0.0

    def __post_init__(self) -> None:
        if not (_finite(self.depth_period) and self.depth_period >= 0):
            raise ValueError(f"Orifice.depth_period must be a length >= 0 [m], got {self.depth_period!r}")
        object.__setattr__(self, "depth_period", float(self.depth_period))
        for name in ("x0", "y0", "width", "z0"):
            if not _finite(getattr(self, name)):
                raise ValueError(f"Orifice.{name} must be a finite number [m], got {getattr(self, name)!r}")
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.width <= 0:
            raise ValueError(f"Orifice.width must be > 0 [m], got {self.width!r}")
        if self.shape not in ("slot", "circle"):
            raise ValueError(f"Orifice.shape must be 'slot' or 'circle', got {self.shape!r}")

    @classmethod
    def from_any(cls, o: Orifice | Mapping[str, Any]) -> Orifice:
        if isinstance(o, Orifice):
            return o
        keys = ("x0", "y0", "width", "z0", "shape", "depth_period")
        return cls(**{k: o[k] for k in keys if k in o})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ArchParams:
    """Parameters of the arch rule (see the module docstring); lengths in diameters d or widths D."""

    force_fraction: float = 0.1
    min_force_N: float | None = None
    support_reach_d: float = 2.0
    support_gap_r: float = 0.1
    window_half_width_D: float = 1.0
    window_height_D: float = 4.0
    slab_d: float = 3.0

    def __post_init__(self) -> None:
        if not (_finite(self.force_fraction) and self.force_fraction >= 0):
            raise ValueError(f"force_fraction must be >= 0, got {self.force_fraction!r}")
        if self.min_force_N is not None and not (_finite(self.min_force_N) and self.min_force_N >= 0):
            raise ValueError(f"min_force_N must be None or a force >= 0 [N], got {self.min_force_N!r}")
        for name in ("support_reach_d", "support_gap_r", "window_half_width_D", "window_height_D", "slab_d"):
            v = getattr(self, name)
            if not (_finite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")

    @classmethod
    def from_any(cls, p: ArchParams | Mapping[str, Any] | None) -> ArchParams:
        if p is None:
            return cls()
        if isinstance(p, ArchParams):
            return p
        names = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in p.items() if k in names})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ArchResult:
    """Outcome of :func:`find_arch`. Heights are particle-centre heights above the floor [m]."""

    found: bool
    height_m: float | None = None  #: S: apex height above the floor (3D: mean over slabs with an arch)
    apex_x_m: float | None = None
    apex_id: int | None = None
    particle_ids: tuple[int, ...] = ()  #: the arch, from the left support to the right one
    threshold_N: float | None = None  #: fn threshold of force-transmitting contacts
    reason: str = ""  #: why no arch was found (or, in 3D, how many slabs have one)
    slabs: tuple[ArchResult, ...] = field(default=())  #: 3D: per slab, in y order
    slab_fraction: float | None = None  #: 3D: fraction of the slabs with an arch

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["particle_ids"] = list(self.particle_ids)
        d["slabs"] = [s.to_dict() for s in self.slabs]
        return d


class _DSU:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))
        self.left = [False] * n
        self.right = [False] * n

    def find(self, a: int) -> int:
        p = self.parent
        while p[a] != a:
            p[a] = p[p[a]]
            a = p[a]
        return a

    def union(self, a: int, b: int) -> int:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return ra
        if rb < ra:
            ra, rb = rb, ra
        self.parent[rb] = ra
        self.left[ra] = self.left[ra] or self.left[rb]
        self.right[ra] = self.right[ra] or self.right[rb]
        return ra


def _bottleneck(
    h: np.ndarray,
    ids: np.ndarray,
    x: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    ea: np.ndarray,
    eb: np.ndarray,
    threshold: float,
) -> ArchResult:
    """The minimax-height left-to-right path over local nodes 0..n-1 and edges (ea, eb)."""
    n = h.shape[0]
    if not left.any() or not right.any():
        side = "left" if not left.any() else "right"
        return ArchResult(False, threshold_N=threshold, reason=f"no support particle on the {side} edge")
    if ea.size == 0:
        return ArchResult(
            False, threshold_N=threshold, reason="no force-transmitting contacts near the orifice"
        )
    # each node's neighbours in id order (deterministic), as lists: one sort of both edge directions
    ends_a = np.concatenate((ea, eb))
    ends_b = np.concatenate((eb, ea))
    by = np.lexsort((ids[ends_b], ends_a))
    nbrs = ends_b[by].tolist()
    off = np.concatenate(([0], np.cumsum(np.bincount(ends_a, minlength=n)))).tolist()
    adj = [nbrs[off[k] : off[k + 1]] for k in range(n)]
    order = np.lexsort((ids, h))  # by height, then id: deterministic
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    dsu = _DSU(n)
    active = [False] * n
    is_left, is_right = left.tolist(), right.tolist()
    apex = -1
    for u in order.tolist():
        active[u] = True
        dsu.left[u] = is_left[u]
        dsu.right[u] = is_right[u]
        r = u
        for v in adj[u]:
            if active[v]:
                r = dsu.union(r, v)
        r = dsu.find(u)
        if dsu.left[r] and dsu.right[r]:
            apex = u
            break
    if apex < 0:
        return ArchResult(False, threshold_N=threshold, reason="no force chain spans the orifice")
    # fewest-hop path among the active particles, from any left support to the nearest right one
    lim = rank[apex]
    ok = rank <= lim
    prev = np.full(n, -1, dtype=np.int64)
    seen = np.zeros(n, dtype=bool)
    starts = sorted(np.flatnonzero(left & ok).tolist(), key=lambda k: ids[k])
    q = deque(starts)
    seen[starts] = True
    end = -1
    while q:
        u = q.popleft()
        if right[u]:
            end = u
            break
        for v in adj[u]:
            if ok[v] and not seen[v]:
                seen[v] = True
                prev[v] = u
                q.append(v)
    path = []
    u = end
    while u >= 0:
        path.append(u)
        u = int(prev[u])
    path.reverse()
    top = max(path, key=lambda k: (h[k], ids[k]))
    return ArchResult(
        True,
        height_m=float(h[top]),
        apex_x_m=float(x[top]),
        apex_id=int(ids[top]),
        particle_ids=tuple(int(ids[k]) for k in path),
        threshold_N=threshold,
    )


def find_arch(
    frame: Frame,
    orifice: Orifice | Mapping[str, Any],
    params: ArchParams | Mapping[str, Any] | None = None,
) -> ArchResult:
    """The lowest force-transmitting arch spanning the orifice in ``frame`` (see the module
    docstring for the rule). Needs the frame fields in :data:`ARCH_FIELDS`."""
    o = Orifice.from_any(orifice)
    p = ArchParams.from_any(params)
    missing = [f for f in sorted(ARCH_FIELDS) if getattr(frame, f) is None]
    if missing:
        raise ValueError(f"find_arch needs the frame fields {sorted(ARCH_FIELDS)}; missing {missing}")
    dim = frame.dim
    if o.shape == "circle" and dim != 3:
        raise ValueError("a circular orifice needs a 3D frame")
    pos = np.asarray(frame.position, dtype=np.float64)
    rad = np.asarray(frame.radius, dtype=np.float64)
    ids = np.asarray(frame.id, dtype=np.int64)
    D = o.width
    x = pos[:, 0]
    h = pos[:, dim - 1] - (o.y0 if dim == 2 else o.z0)
    ax = np.abs(x - o.x0)
    in_h = (h >= -D) & (h <= p.window_height_D * D)
    pre = in_h & (ax <= p.window_half_width_D * D)
    if not pre.any():
        return ArchResult(False, reason="no particles near the orifice")
    d = 2.0 * float(rad[pre].mean())
    half = max(p.window_half_width_D * D, D / 2 + (p.support_reach_d + 1) * d)
    win = in_h & (ax <= half)
    rows = np.flatnonzero(win)

    # contacts between window particles
    fi = np.asarray(frame.i, dtype=np.int64)
    fj = np.asarray(frame.j, dtype=np.int64)
    fn = np.asarray(frame.fn, dtype=np.float64)
    n_all = ids.shape[0]
    id_max = int(ids.max())
    if ids.min() >= 0 and id_max < 4 * n_all + 1024:  # ids as table indices: one lookup per contact
        lut = np.full(id_max + 1, -1, dtype=np.int64)
        lut[ids] = np.arange(n_all)

        def row_of(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            inside = (q >= 0) & (q <= id_max)
            r = lut[np.where(inside, q, 0)]
            ok = inside & (r >= 0)
            return np.where(ok, r, 0), ok
    else:  # sparse or negative ids: by a search of the sorted ids
        order = np.argsort(ids, kind="stable")
        sid = ids[order]

        def row_of(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            k = np.clip(np.searchsorted(sid, q), 0, n_all - 1)
            return order[k], sid[k] == q

    ri, oki = row_of(fi)
    rj, okj = row_of(fj)
    pp = oki & okj & (fj >= 0) & (fi != fj)
    pp &= win[ri] & win[rj]
    if not pp.any():
        return ArchResult(False, reason="no particle contacts near the orifice")
    if p.min_force_N is not None:
        threshold = float(p.min_force_N)
    else:
        threshold = float(p.force_fraction * fn[pp].mean())
    strong = pp & (fn > threshold)
    ci, cj = ri[strong], rj[strong]

    # supports
    dx = ax - D / 2
    touch = rad * (1.0 + p.support_gap_r)
    on_floor = (dx >= 0) & (dx <= p.support_reach_d * d) & (h >= 0) & (h <= touch)
    on_edge = (dx < 0) & (dx * dx + h * h <= touch * touch)
    sup = (on_floor | on_edge) & win
    left_all = sup & (x < o.x0)
    right_all = sup & (x > o.x0)

    def solve(sel_rows: np.ndarray, ci_: np.ndarray, cj_: np.ndarray) -> ArchResult:
        local = np.full(n_all, -1, dtype=np.int64)
        local[sel_rows] = np.arange(sel_rows.size)
        return _bottleneck(
            h[sel_rows],
            ids[sel_rows],
            x[sel_rows],
            left_all[sel_rows],
            right_all[sel_rows],
            local[ci_],
            local[cj_],
            threshold,
        )

    if dim == 2:
        return solve(rows, ci, cj)

    # 3D: slabs along the depth y
    thick = p.slab_d * d
    n_slabs = 0
    if o.depth_period > 0:
        n_slabs = max(1, round(o.depth_period / thick))
        thick = o.depth_period / n_slabs
    slab = np.floor((pos[:, 1] - o.y0) / thick + 0.5).astype(np.int64)
    if n_slabs:
        slab %= n_slabs
    ks = [0] if o.shape == "circle" else sorted(set(slab[rows].tolist()))
    results = []
    same = slab[ci] == slab[cj]
    for k in ks:
        sel = rows[slab[rows] == k]
        if sel.size == 0:
            results.append(ArchResult(False, threshold_N=threshold, reason=f"slab {k}: no particles"))
            continue
        e = same & (slab[ci] == k)
        results.append(solve(sel, ci[e], cj[e]))
    found = [r for r in results if r.found]
    frac = len(found) / len(results)
    if not found:
        return ArchResult(
            False,
            threshold_N=threshold,
            reason=f"no slab holds an arch ({results[0].reason})"
            if len(results) == 1
            else "no slab holds an arch",
            slabs=tuple(results),
            slab_fraction=0.0,
        )
    low = min(found, key=lambda r: r.height_m)  # first of the lowest, in y order
    mean = float(sum(r.height_m for r in found) / len(found))
    return ArchResult(
        True,
        height_m=mean,
        apex_x_m=low.apex_x_m,
        apex_id=low.apex_id,
        particle_ids=low.particle_ids,
        threshold_N=threshold,
        reason=f"{len(found)} of {len(results)} slabs hold an arch",
        slabs=tuple(results),
        slab_fraction=frac,
    )
