"""Host-side description of walls (static geometry), shared by scene builders and the engine.

All lengths in metres, times in seconds. A wall belongs to a named wall material
(stiffness, damping, friction come from the material, see the contact config).

2D scenes use :class:`Segment` (a line segment with rounded ends: a particle may touch
its interior or either end point, which is how a sharp slot edge is modelled).
3D scenes use :class:`Plane` (infinite, one-sided: particles live on the side the normal
points to), :class:`Rect` (a finite two-sided rectangle with rounded edges) and
:class:`HoledPlane` (a one-sided plane with a circular hole and a sharp circular rim).
:class:`Cylinder` (both dimensions) is the inside of a drum: a circular cylinder in 3D, a circle
for discs in 2D.

``open_at``: the wall is switched off (removed) at that simulation time [s]; ``None`` keeps
it for the whole run. A gate that opens the orifice is a wall with ``open_at`` set.

``motion``: an optional prescribed rigid translation (:class:`Motion`: constant velocity plus a
sinusoidal vibration), e.g. a translating gate or a vibrating floor; the geometry given is the
wall at t = 0. The engine evaluates the contact in the wall's frame and books the work the wall
does on the particles.

``rotation``: an optional prescribed rotation about an axis at a constant angular velocity
(:class:`Rotation`), e.g. a drum (:class:`Cylinder`) and its end caps (:class:`Plane`) turning
about the drum axis. Only rotations that map the wall onto itself are allowed (a cylinder or
circle about its own axis, a plane or holed plane about an axis along its normal, the hole on the
axis), so the geometry never changes and only the surface velocity omega x (p - axis point) at
the contact point p enters the contact (checked by the Scene).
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
class Rotation:
    """Prescribed rotation of a wall at a constant angular velocity ``omega_rad_s`` [rad/s] about
    the axis through ``axis_point_m`` [m] along the unit vector ``axis`` (3D; normalised here).
    In 2D the axis is z (``axis`` None) and omega > 0 is counter-clockwise. The wall's surface
    velocity at a point p is v_s(p) = omega x (p - axis_point_m) [m/s] (omega = omega_rad_s axis);
    a rotation leaves the wall's geometry unchanged (only walls it maps onto themselves may carry
    one, see the module docstring)."""

    omega_rad_s: float
    axis_point_m: tuple[float, ...]
    axis: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        om = float(self.omega_rad_s)
        if not np.isfinite(om):
            raise ValueError(f"Rotation.omega_rad_s must be finite [rad/s], got {self.omega_rad_s!r}")
        p = np.asarray(self.axis_point_m, dtype=np.float64)
        if p.ndim != 1 or p.shape[0] not in (2, 3) or not np.all(np.isfinite(p)):
            raise ValueError(f"Rotation.axis_point_m must be 2 or 3 finite numbers, got {self.axis_point_m!r}")
        if p.shape[0] == 2:
            if self.axis is not None:
                raise ValueError(f"Rotation.axis must be None in 2D (the axis is z), got {self.axis!r}")
            a = None
        else:
            if self.axis is None:
                raise ValueError("Rotation.axis (3 numbers, the rotation axis direction) is required in 3D")
            a = _vec(self.axis, 3, "Rotation.axis")
            norm = float(np.linalg.norm(a))
            if norm == 0.0:
                raise ValueError("Rotation.axis must be non-zero")
            a = tuple(float(x) for x in a / norm)
        object.__setattr__(self, "omega_rad_s", om)
        object.__setattr__(self, "axis_point_m", tuple(float(x) for x in p))
        object.__setattr__(self, "axis", a)

    @property
    def dim(self) -> int:
        return len(self.axis_point_m)

    @property
    def angular_velocity(self) -> float | np.ndarray:
        """omega [rad/s]: a scalar (about z) in 2D, the vector omega_rad_s axis in 3D."""
        if self.axis is None:
            return self.omega_rad_s
        return self.omega_rad_s * np.asarray(self.axis)

    def surface_velocity(self, p) -> np.ndarray:
        """v_s(p) = omega x (p - axis_point_m) [m/s] at point(s) p [m], shape (..., dim)."""
        r = np.asarray(p, dtype=np.float64) - np.asarray(self.axis_point_m)
        if self.axis is None:
            return self.omega_rad_s * np.stack([-r[..., 1], r[..., 0]], axis=-1)
        return np.cross(self.angular_velocity, r)


@dataclass(frozen=True)
class Segment:
    """2D line segment from ``p0`` to ``p1`` [m], two-sided, rounded ends."""

    p0: np.ndarray
    p1: np.ndarray
    material: str = "wall"
    open_at: float | None = None
    name: str = ""
    motion: Motion | None = None
    rotation: Rotation | None = None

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
    rotation: Rotation | None = None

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
    rotation: Rotation | None = None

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
    rotation: Rotation | None = None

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


@dataclass(frozen=True, eq=False)
class Cylinder:
    """The inside of a circular cylinder (a drum): axis through ``point`` [m] along the unit vector
    ``axis`` (3D; normalised here), radius ``radius_m`` [m]; particles live inside it. Infinite
    along its axis: bound it with end-cap :class:`Plane` s (which may rotate with it) or a periodic
    domain axis along the drum axis. In 2D (``point`` of 2 numbers, ``axis`` None) it is a circle
    for discs (the inside of the circle of radius ``radius_m`` about ``point``).

    Contact of a particle of radius r at x: with q the distance of x from the axis and e_q the unit
    vector from the axis towards x, the normal is -e_q (into the drum), the overlap
    delta = r - (R - q) (no contact for a centre on the axis). A :class:`Rotation` about the
    cylinder's own axis leaves this unchanged; the surface velocity omega x (p - axis point) enters
    the contact (the drum turning)."""

    point: np.ndarray
    radius_m: float
    axis: np.ndarray | None = None
    material: str = "wall"
    open_at: float | None = None
    name: str = ""
    motion: Motion | None = None
    rotation: Rotation | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.point, dtype=np.float64)
        dim = p.shape[0] if p.ndim == 1 else 0
        if dim not in (2, 3):
            raise ValueError(f"Cylinder.point must be 2 (a 2D circle) or 3 finite numbers, got {self.point!r}")
        object.__setattr__(self, "point", _vec(p, dim, "Cylinder.point"))
        if dim == 2:
            if self.axis is not None:
                raise ValueError(f"Cylinder.axis must be None in 2D (a circle about point), got {self.axis!r}")
        else:
            if self.axis is None:
                raise ValueError("Cylinder.axis (3 numbers, the drum axis direction) is required in 3D")
            a = _vec(self.axis, 3, "Cylinder.axis")
            norm = float(np.linalg.norm(a))
            if norm == 0.0:
                raise ValueError("Cylinder.axis must be non-zero")
            object.__setattr__(self, "axis", a / norm)
        rr = float(self.radius_m)
        if not (np.isfinite(rr) and rr > 0):
            raise ValueError(f"Cylinder.radius_m must be a finite length > 0 m, got {self.radius_m!r}")
        object.__setattr__(self, "radius_m", rr)

    @property
    def dim(self) -> int:
        return int(self.point.shape[0])


Wall = Segment | Plane | Rect | HoledPlane | Cylinder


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
