"""Static description of a DEM scene (what does not evolve): particles' radii and masses,
materials, walls, domain, gravity. Validated once here, at the boundary.

Units: SI throughout (m, kg, s, N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.walls import Domain, HoledPlane, Plane, Rect, Segment, Wall


class SceneError(ValueError):
    """A scene that cannot be simulated as described (the message names the field)."""


@dataclass(frozen=True)
class LinearContact:
    """Linear spring-dashpot contact with a tangential spring and Coulomb cap.

    kn, kt: normal and tangential stiffness [N/m]; damping_ratio: normal viscous ratio zeta
    (c_n = 2 zeta sqrt(kn m_eff)); tangential_damping_ratio: same for the tangential dashpot
    (0 = none); friction: Coulomb coefficient mu (0 = frictionless: no tangential force,
    no history, no spin).
    """

    kn: float
    kt: float | None = None
    damping_ratio: float = 0.0
    tangential_damping_ratio: float = 0.0
    friction: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.kn) and self.kn > 0):
            raise SceneError(f"contact kn must be > 0 N/m, got {self.kn!r}")
        if self.kt is None:
            object.__setattr__(self, "kt", float(self.kn))
        if not (math.isfinite(self.kt) and self.kt >= 0):
            raise SceneError(f"contact kt must be >= 0 N/m, got {self.kt!r}")
        for name in ("damping_ratio", "tangential_damping_ratio"):
            z = getattr(self, name)
            if not (math.isfinite(z) and 0.0 <= z < 1.0):
                raise SceneError(f"contact {name} must be in [0, 1), got {z!r}")
        if not (math.isfinite(self.friction) and self.friction >= 0):
            raise SceneError(f"contact friction must be >= 0, got {self.friction!r}")
        if self.friction > 0 and self.kt <= 0:
            raise SceneError("contact friction > 0 needs kt > 0 N/m")


@dataclass(frozen=True)
class Scene:
    """Everything static about a run.

    radius: particle radii [m], shape (n,); density [kg/m^3]; thickness: out-of-plane
    thickness of 2D discs [m] (mass = rho pi r^2 t, PFC2D convention, default 1 m);
    gravity [m/s^2], shape (dim,) (default -9.81 along y in 2D, along z in 3D);
    clip_normal: the normal force is clipped at zero (no attraction at the end of a contact).
    ``wall_contacts`` maps a wall's material name to its contact law; a wall material not
    listed uses ``contact``.
    """

    dim: int
    radius: np.ndarray
    density: float
    contact: LinearContact
    domain: Domain
    walls: tuple[Wall, ...] = ()
    wall_contacts: dict[str, LinearContact] = field(default_factory=dict)
    gravity: np.ndarray | None = None
    thickness: float = 1.0
    clip_normal: bool = True

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise SceneError(f"dim must be 2 or 3, got {self.dim!r}")
        r = np.asarray(self.radius, dtype=np.float64).reshape(-1)
        if r.size and not (np.all(np.isfinite(r)) and np.all(r > 0)):
            bad = int(np.flatnonzero(~(np.isfinite(r) & (r > 0)))[0])
            raise SceneError(f"radius[{bad}] must be a finite positive length in m, got {r[bad]!r}")
        object.__setattr__(self, "radius", r)
        if not (math.isfinite(self.density) and self.density > 0):
            raise SceneError(f"density must be > 0 kg/m^3, got {self.density!r}")
        if self.domain.dim != self.dim:
            raise SceneError(f"domain is {self.domain.dim}D but the scene is {self.dim}D")
        if self.dim == 2 and not (math.isfinite(self.thickness) and self.thickness > 0):
            raise SceneError(f"thickness must be > 0 m for 2D discs, got {self.thickness!r}")
        g = self.gravity
        if g is None:
            g = np.zeros(self.dim)
            g[1 if self.dim == 2 else 2] = -9.81
        g = np.asarray(g, dtype=np.float64)
        if g.shape != (self.dim,) or not np.all(np.isfinite(g)):
            raise SceneError(f"gravity must be {self.dim} finite numbers in m/s^2, got {self.gravity!r}")
        object.__setattr__(self, "gravity", g)
        walls = tuple(self.walls)
        for k, w in enumerate(walls):
            ok = isinstance(w, Segment) if self.dim == 2 else isinstance(w, Plane | Rect | HoledPlane)
            if not ok:
                raise SceneError(f"walls[{k}] ({type(w).__name__}) is not a {self.dim}D wall type")
        object.__setattr__(self, "walls", walls)

    # ---- derived quantities -------------------------------------------------------------
    @property
    def count(self) -> int:
        return int(self.radius.size)

    @property
    def mass(self) -> np.ndarray:
        """Particle masses [kg], shape (n,)."""
        if self.dim == 2:
            return self.density * math.pi * self.radius**2 * self.thickness
        return self.density * (4.0 / 3.0) * math.pi * self.radius**3

    @property
    def inertia(self) -> np.ndarray:
        """Moments of inertia [kg m^2]: disc m r^2 / 2, sphere 2 m r^2 / 5."""
        f = 0.5 if self.dim == 2 else 0.4
        return f * self.mass * self.radius**2

    def wall_contact(self, wall: Wall) -> LinearContact:
        return self.wall_contacts.get(wall.material, self.contact)

    @property
    def friction(self) -> bool:
        """True when any contact has Coulomb friction (then history and spin are needed)."""
        return self.contact.friction > 0 or any(self.wall_contact(w).friction > 0 for w in self.walls)

    @property
    def tangential_damping(self) -> bool:
        laws = [self.contact] + [self.wall_contact(w) for w in self.walls]
        return self.friction and any(c.tangential_damping_ratio > 0 for c in laws)

    @property
    def damping(self) -> bool:
        """True when any contact law has a dashpot (normal, or tangential with friction):
        then the dashpot scheme (velocity estimate, onset window) is compiled in."""
        laws = [self.contact] + [self.wall_contact(w) for w in self.walls]
        return any(c.damping_ratio > 0 for c in laws) or self.tangential_damping

    def critical_time_step(self) -> float:
        """Stability limit 2/omega_max [s] of the explicit (leapfrog) integrator.

        omega_max^2 is the largest of, for the lightest particle (m, I, r):
        normal pair 2 kn/m, normal wall kn_w/m, tangential pair 2 kt (1/m + r^2/I),
        tangential wall kt_w (1/m + r^2/I) (the tangential spring also drives spin, which
        makes it stiffer than the normal one by 3 for discs, 3.5 for spheres). For equal
        masses this is the classic 2 sqrt(m_eff/k) with m_eff the mode's effective mass.
        """
        if self.count == 0:
            return math.inf
        m = self.mass
        k = int(np.argmin(m))
        m0, r0, i0 = float(m[k]), float(self.radius[k]), float(self.inertia[k])
        rot = 1.0 / m0 + (r0 * r0 / i0 if self.friction else 0.0)
        c = self.contact
        w2 = [2.0 * c.kn / m0]
        if c.friction > 0:
            w2.append(2.0 * c.kt * rot)
        for w in self.walls:
            cw = self.wall_contact(w)
            w2.append(cw.kn / m0)
            if cw.friction > 0:
                w2.append(cw.kt * rot)
        return 2.0 / math.sqrt(max(w2))

    def damped_time_step_limit(self) -> float:
        """Stability limit [s] of the integrator with the dashpot scheme (see
        :mod:`warpdem.engine.laws`): min over the damped modes of the lightest particle of
        ``stable_omega_dt(zeta_mode) / omega_mode`` (inf without dashpots). Modes as in
        :meth:`critical_time_step`; the tangential mode's damping ratio is
        zeta_t sqrt(m (1/m + r^2/I)) (the spin makes the mode lighter). Below
        :meth:`critical_time_step` only for strong damping or dt near the undamped limit."""
        from warpdem.engine.laws import stable_omega_dt

        if self.count == 0 or not self.damping:
            return math.inf
        m = self.mass
        k = int(np.argmin(m))
        m0, r0, i0 = float(m[k]), float(self.radius[k]), float(self.inertia[k])
        rot = 1.0 / m0 + r0 * r0 / i0
        modes = []  # (omega^2, zeta)
        for c, pair in [(self.contact, True)] + [(self.wall_contact(w), False) for w in self.walls]:
            modes.append(((2.0 if pair else 1.0) * c.kn / m0, c.damping_ratio))
            if c.friction > 0 and c.tangential_damping_ratio > 0:
                modes.append(((2.0 if pair else 1.0) * c.kt * rot, c.tangential_damping_ratio * math.sqrt(rot * m0)))
        return min(stable_omega_dt(z) / math.sqrt(w2) for w2, z in modes if z > 0)


@dataclass(frozen=True)
class Features:
    """The discrete switches a scene compiles into its kernels (hashable; one kernel
    variant per distinct value). Numbers are never features: they are kernel arguments."""

    dim: int
    precision: str  # "float32" | "float64"
    friction: bool
    tangential_damping: bool
    damping: bool
    clip_normal: bool
    segments: bool
    planes: bool
    rects: bool
    holed: bool
    periodic: tuple[bool, ...]
    gauge: bool
    track_energy: bool

    @property
    def walls(self) -> bool:
        return self.segments or self.planes or self.rects or self.holed

    @property
    def spin(self) -> bool:
        return self.friction

    @staticmethod
    def of(scene: Scene, precision: str, *, gauge: bool = False, track_energy: bool = True) -> Features:
        if precision not in ("float32", "float64"):
            raise SceneError(f"precision must be 'float32' or 'float64', got {precision!r}")
        return Features(
            dim=scene.dim,
            precision=precision,
            friction=scene.friction,
            tangential_damping=scene.tangential_damping,
            damping=scene.damping,
            clip_normal=bool(scene.clip_normal),
            segments=any(isinstance(w, Segment) for w in scene.walls),
            planes=any(isinstance(w, Plane) for w in scene.walls),
            rects=any(isinstance(w, Rect) for w in scene.walls),
            holed=any(isinstance(w, HoledPlane) for w in scene.walls),
            periodic=tuple(scene.domain.periodic),
            gauge=gauge,
            track_energy=track_energy,
        )
