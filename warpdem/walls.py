"""Host-side description of walls (static geometry), shared by scene builders and the engine.

All lengths in metres, times in seconds. A wall belongs to a named wall material
(stiffness, damping, friction come from the material, see the contact config).

2D scenes use :class:`Segment` (a line segment with rounded ends: a particle may touch
its interior or either end point, which is how a sharp slot edge is modelled).
3D scenes use :class:`Plane` (infinite, one-sided: particles live on the side the normal
points to), :class:`Rect` (a finite two-sided rectangle with rounded edges) and
:class:`HoledPlane` (a one-sided plane with a circular hole and a sharp circular rim).

``open_at``: the wall is switched off (removed) at that simulation time [s]; ``None`` keeps
it for the whole run. A gate that opens the orifice is a wall with ``open_at`` set.

``motion``: an optional prescribed rigid translation (:class:`Motion`: constant velocity plus a
sinusoidal vibration), e.g. a translating gate or a vibrating floor; the geometry given is the
wall at t = 0. The engine evaluates the contact in the wall's frame and books the work the wall
does on the particles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _vec(v, dim: int, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (dim,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {dim} finite numbers, got {v!r}")
    return a


@dataclass(frozen=True)
class Motion:
    """Prescribed translation of a wall: displacement u(t) = velocity_m_s t + amplitude_m sin(w t),
    velocity u'(t) = velocity_m_s + amplitude_m w cos(w t), w = 2 pi frequency_hz [m, m/s, Hz;
    vectors of the scene's dimension]. A vibrating floor: amplitude_m = (0, A), frequency_hz = f
    (v(t) = A w cos(w t)); a translating gate: velocity_m_s only."""

    velocity_m_s: tuple[float, ...]
    amplitude_m: tuple[float, ...] | None = None
    frequency_hz: float = 0.0

    def __post_init__(self) -> None:
        v = np.asarray(self.velocity_m_s, dtype=np.float64)
        if v.ndim != 1 or v.shape[0] not in (2, 3) or not np.all(np.isfinite(v)):
            raise ValueError(f"Motion.velocity_m_s must be 2 or 3 finite numbers, got {self.velocity_m_s!r}")
        a = np.zeros_like(v) if self.amplitude_m is None else np.asarray(self.amplitude_m, dtype=np.float64)
        if a.shape != v.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"Motion.amplitude_m must be {v.shape[0]} finite numbers, got {self.amplitude_m!r}")
        f = float(self.frequency_hz)
        if not (np.isfinite(f) and f >= 0):
            raise ValueError(f"Motion.frequency_hz must be >= 0, got {self.frequency_hz!r}")
        object.__setattr__(self, "velocity_m_s", tuple(float(x) for x in v))
        object.__setattr__(self, "amplitude_m", tuple(float(x) for x in a))
        object.__setattr__(self, "frequency_hz", f)

    @property
    def omega(self) -> float:
        """Angular frequency w = 2 pi f [rad/s]."""
        return 2.0 * np.pi * self.frequency_hz

    def displacement(self, t: float) -> np.ndarray:
        """u(t) [m]."""
        return np.asarray(self.velocity_m_s) * t + np.asarray(self.amplitude_m) * np.sin(self.omega * t)

    def velocity(self, t: float) -> np.ndarray:
        """u'(t) [m/s]."""
        return np.asarray(self.velocity_m_s) + np.asarray(self.amplitude_m) * self.omega * np.cos(self.omega * t)


@dataclass(frozen=True)
class Segment:
    """2D line segment from ``p0`` to ``p1`` [m], two-sided, rounded ends."""

    p0: np.ndarray
    p1: np.ndarray
    material: str = "wall"
    open_at: float | None = None
    name: str = ""
    motion: Motion | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "p0", _vec(self.p0, 2, "Segment.p0"))
        object.__setattr__(self, "p1", _vec(self.p1, 2, "Segment.p1"))


@dataclass(frozen=True)
class Plane:
    """3D infinite plane through ``point`` [m] with unit ``normal`` pointing into the domain."""

    point: np.ndarray
    normal: np.ndarray
    material: str = "wall"
    open_at: float | None = None
    name: str = ""
    motion: Motion | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point, 3, "Plane.point"))
        n = _vec(self.normal, 3, "Plane.normal")
        norm = float(np.linalg.norm(n))
        if norm == 0.0:
            raise ValueError("Plane.normal must be non-zero")
        object.__setattr__(self, "normal", n / norm)


@dataclass(frozen=True)
class Rect:
    """3D finite rectangle: centre ``center`` [m], half-edge vectors ``half_u`` and ``half_v`` [m]
    (orthogonal). Two-sided; contact with its edges and corners works like a rounded rectangle."""

    center: np.ndarray
    half_u: np.ndarray
    half_v: np.ndarray
    material: str = "wall"
    open_at: float | None = None
    name: str = ""
    motion: Motion | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec(self.center, 3, "Rect.center"))
        u = _vec(self.half_u, 3, "Rect.half_u")
        v = _vec(self.half_v, 3, "Rect.half_v")
        if abs(float(np.dot(u, v))) > 1e-9 * float(np.linalg.norm(u) * np.linalg.norm(v)):
            raise ValueError("Rect.half_u and Rect.half_v must be orthogonal")
        object.__setattr__(self, "half_u", u)
        object.__setattr__(self, "half_v", v)


@dataclass(frozen=True, eq=False)
class HoledPlane:
    """3D one-sided plane through ``point`` [m] with unit ``normal`` into the domain, with a
    circular hole of radius ``hole_radius_m`` [m] > 0 centred at ``point``; the rim is a sharp
    circular edge.

    Contact rule for a particle of radius r at x (a = ``hole_radius_m``, p = ``point``,
    n = ``normal``): let s = dot(x - p, n) (height above the plane) and q the in-plane distance
    of x from the hole axis.

    * q >= a, s >= 0: contact with the plane, normal n, overlap r - s (one-sided, like
      :class:`Plane`);
    * q >= a, s < 0 (a particle that came through the hole and moved under the floor): the
      underside, normal -n, overlap r + s. This is continuous with the rim contact at q = a
      (there |x - c| = -s); the plain one-sided rule would jump to an overlap r - s > r there
      and shoot the particle back up through the floor;
    * q < a: contact with the nearest rim point c = p + a e_q (e_q the in-plane unit vector
      from the axis towards x; any in-plane direction when q == 0), normal (x - c)/|x - c|,
      overlap r - |x - c|.

    A particle whose centre is inside the hole cylinder (q < a) never gets the plane's face
    normal, so it cannot be pushed back up through the hole; a particle smaller than the hole
    falls through its centre without contact."""

    point: np.ndarray
    normal: np.ndarray
    hole_radius_m: float
    material: str = "wall"
    open_at: float | None = None
    name: str = ""
    motion: Motion | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point, 3, "HoledPlane.point"))
        n = _vec(self.normal, 3, "HoledPlane.normal")
        norm = float(np.linalg.norm(n))
        if norm == 0.0:
            raise ValueError("HoledPlane.normal must be non-zero")
        object.__setattr__(self, "normal", n / norm)
        a = float(self.hole_radius_m)
        if not (np.isfinite(a) and a > 0):
            raise ValueError(f"HoledPlane.hole_radius_m must be a finite length > 0 m, got {self.hole_radius_m!r}")
        object.__setattr__(self, "hole_radius_m", a)


Wall = Segment | Plane | Rect | HoledPlane


@dataclass(frozen=True)
class Domain:
    """Axis-aligned simulation box [m]. Along a periodic axis positions wrap; along other axes a
    particle leaving the box is removed and counted (see the engine's ``lost`` books)."""

    lo: np.ndarray
    hi: np.ndarray
    periodic: tuple[bool, ...] = field(default=())

    def __post_init__(self) -> None:
        lo = np.asarray(self.lo, dtype=np.float64)
        hi = np.asarray(self.hi, dtype=np.float64)
        if lo.shape != hi.shape or lo.ndim != 1 or lo.shape[0] not in (2, 3):
            raise ValueError(f"Domain.lo/hi must be 2 or 3 numbers each, got {self.lo!r}, {self.hi!r}")
        if not np.all(hi > lo):
            raise ValueError(f"Domain.hi must exceed Domain.lo on every axis, got lo={lo}, hi={hi}")
        per = tuple(bool(p) for p in self.periodic) if self.periodic else (False,) * lo.shape[0]
        if len(per) != lo.shape[0]:
            raise ValueError(f"Domain.periodic needs {lo.shape[0]} flags, got {self.periodic!r}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "periodic", per)

    @property
    def dim(self) -> int:
        return int(self.lo.shape[0])
