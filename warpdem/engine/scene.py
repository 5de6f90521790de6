"""Static description of a DEM scene (what does not evolve): particles' radii and masses,
materials, walls, domain, gravity. Validated once here, at the boundary.

Units: SI throughout (m, kg, s, N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.walls import Cylinder, Domain, HoledPlane, Plane, Rect, Segment, Wall


class SceneError(ValueError):
    """A scene that cannot be simulated as described (the message names the field)."""


def _check_rolling(mur: float) -> None:
    if not (math.isfinite(mur) and mur >= 0):
        raise SceneError(f"contact rolling_friction must be >= 0, got {mur!r}")


def _check_rotation(k: int, w: Wall, dim: int) -> None:
    """A wall may rotate only about an axis that maps it onto itself (its geometry stays fixed and
    only the surface velocity enters the contact): a cylinder or circle about its own axis, a plane
    about an axis along its normal, a holed plane about its hole's axis; not with a translation."""
    rot = w.rotation
    where = f"walls[{k}] ({type(w).__name__}{' ' + repr(w.name) if w.name else ''}).rotation"
    if rot.dim != dim:
        raise SceneError(f"{where} is {rot.dim}D (axis_point_m has {rot.dim} numbers), the scene is {dim}D")
    if w.motion is not None:
        raise SceneError(f"{where}: a wall either translates (motion) or rotates (rotation), not both")
    a = np.asarray(rot.axis_point_m)
    tol = 1e-9
    if isinstance(w, Cylinder):
        d = a - w.point
        if dim == 3:
            if np.linalg.norm(np.cross(np.asarray(rot.axis), w.axis)) > tol:
                raise SceneError(f"{where}: the axis {rot.axis} must be the cylinder's axis {tuple(w.axis)}")
            d = d - np.dot(d, w.axis) * w.axis
        if np.linalg.norm(d) > tol * w.radius_m:
            raise SceneError(f"{where}: axis_point_m {rot.axis_point_m} must lie on the cylinder's axis "
                             f"(through {tuple(w.point)})")
        return
    if isinstance(w, Plane | HoledPlane):
        if np.linalg.norm(np.cross(np.asarray(rot.axis), w.normal)) > tol:
            raise SceneError(f"{where}: a plane may rotate only about an axis along its normal {tuple(w.normal)}, "
                             f"got axis {rot.axis}")
        if isinstance(w, HoledPlane):
            d = a - w.point
            d = d - np.dot(d, w.normal) * w.normal
            if np.linalg.norm(d) > tol * w.hole_radius_m:
                raise SceneError(f"{where}: axis_point_m must lie on the hole's axis (through {tuple(w.point)})")
        return
    raise SceneError(f"{where}: a {type(w).__name__} is not mapped onto itself by a rotation; rotating walls are "
                     "Cylinder (about its axis), Plane and HoledPlane (about an axis along the normal)")


@dataclass(frozen=True)
class LinearContact:
    """Linear spring-dashpot contact with a tangential spring and Coulomb cap.

    kn, kt: normal and tangential stiffness [N/m]; damping_ratio: normal viscous ratio zeta
    (c_n = 2 zeta sqrt(kn m_eff)); tangential_damping_ratio: same for the tangential dashpot
    (0 = none); friction: Coulomb coefficient mu (0 = frictionless: no tangential force,
    no history, no spin); rolling_friction: rolling resistance coefficient mu_r (0 = none;
    the torque mu_r R* |F_n| opposes the relative rolling, see ``laws.rolling_torque``; needs
    friction > 0 somewhere in the scene, since spin is integrated only then).
    """

    kn: float
    kt: float | None = None
    damping_ratio: float = 0.0
    tangential_damping_ratio: float = 0.0
    friction: float = 0.0
    rolling_friction: float = 0.0

    def __post_init__(self) -> None:
        _check_rolling(self.rolling_friction)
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
class HertzContact:
    """Hertz-Mindlin contact material (3D spheres only): Young's modulus ``youngs_modulus_Pa``
    [Pa] (``math.inf`` = a rigid wall material), Poisson ratio ``poisson_ratio`` in (-1, 0.5],
    ``restitution`` e in (0, 1] (delivered by the normal dashpot whatever the impact speed, see
    :func:`warpdem.engine.laws.hertz_damping_factor`), Coulomb ``friction`` mu,
    ``tangential_damping_ratio`` (c_t = 2 zeta_t sqrt(k_t m*), 0 = none), ``rolling_friction``
    mu_r (as :class:`LinearContact`).

    Mixing rules of a contact between materials 1 and 2 (Johnson 1985, Mindlin 1949; as in
    Di Renzo & Di Maio 2004): E* = 1/((1 - nu1^2)/E1 + (1 - nu2^2)/E2),
    G* = 1/((2 - nu1)/G1 + (2 - nu2)/G2) with G = E/(2 (1 + nu)), R* = R1 R2/(R1 + R2) (R for a
    wall), m* = m1 m2/(m1 + m2) (m for a wall). Restitution, friction and tangential damping of a
    particle-wall contact are the wall material's (as for the linear law), of a pair the particles'.
    Laws in :mod:`warpdem.engine.laws` (``hertz_response``); time step in
    :meth:`Scene.critical_time_step`; docs/contact-models.md.
    """

    youngs_modulus_Pa: float
    poisson_ratio: float
    restitution: float = 1.0
    friction: float = 0.0
    tangential_damping_ratio: float = 0.0
    rolling_friction: float = 0.0

    def __post_init__(self) -> None:
        _check_rolling(self.rolling_friction)
        e_mod = self.youngs_modulus_Pa
        if not (e_mod > 0 and not math.isnan(e_mod)):
            raise SceneError(f"contact youngs_modulus_Pa must be > 0 Pa (inf = rigid), got {e_mod!r}")
        if not (math.isfinite(self.poisson_ratio) and -1.0 < self.poisson_ratio <= 0.5):
            raise SceneError(f"contact poisson_ratio must be in (-1, 0.5], got {self.poisson_ratio!r}")
        if not (math.isfinite(self.restitution) and 0.0 < self.restitution <= 1.0):
            raise SceneError(f"contact restitution must be in (0, 1], got {self.restitution!r}")
        if not (math.isfinite(self.friction) and self.friction >= 0):
            raise SceneError(f"contact friction must be >= 0, got {self.friction!r}")
        z = self.tangential_damping_ratio
        if not (math.isfinite(z) and 0.0 <= z < 1.0):
            raise SceneError(f"contact tangential_damping_ratio must be in [0, 1), got {z!r}")

    @property
    def shear_modulus_Pa(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.youngs_modulus_Pa / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def damping_ratio(self) -> float:
        """Not a viscous ratio: 1 - e, > 0 exactly when the normal dashpot is on (used as a flag)."""
        return 1.0 - self.restitution


def effective_modulus(a: HertzContact, b: HertzContact) -> float:
    """E* = 1/((1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b) [Pa] (a rigid material adds 0)."""
    return 1.0 / sum((1.0 - m.poisson_ratio**2) / m.youngs_modulus_Pa for m in (a, b))


def effective_shear_modulus(a: HertzContact, b: HertzContact) -> float:
    """G* = 1/((2 - nu_a)/G_a + (2 - nu_b)/G_b) [Pa] (a rigid material adds 0)."""
    return 1.0 / sum((2.0 - m.poisson_ratio) / m.shear_modulus_Pa for m in (a, b))


def hertz_contact_time(e_star: float, r_star: float, m_star: float, speed: float) -> float:
    """Duration of an undamped Hertz impact [s] at relative normal speed ``speed`` [m/s]:
    t_c = 2.868 (m*^2 / (R* E*^2 v))^{1/5} (Johnson 1985, Sec. 11.4)."""
    return 2.868 * (m_star * m_star / (r_star * e_star * e_star * speed)) ** 0.2


def hertz_max_overlap(e_star: float, r_star: float, m_star: float, speed: float) -> float:
    """Largest overlap [m] of an undamped Hertz impact: (15 m* v^2 / (16 E* sqrt(R*)))^{2/5}."""
    return (15.0 * m_star * speed * speed / (16.0 * e_star * math.sqrt(r_star))) ** 0.4


def rayleigh_time(radius: float, density: float, mat: HertzContact) -> float:
    """Rayleigh time step T_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766) [s] (the time a Rayleigh
    wave takes across a sphere of radius R; Li, Xu & Thornton 2005)."""
    nu = mat.poisson_ratio
    return math.pi * radius * math.sqrt(density / mat.shear_modulus_Pa) / (0.1631 * nu + 0.8766)


def hertz_modes(
    m0: float, r0: float, i0: float, speed: float, cases: list[tuple[tuple[float, float, float, float, float], bool]]
) -> list[tuple[float, float]]:
    """(omega^2 [1/s^2], equivalent damping ratio) of the Hertz contact modes of a sphere (mass m0
    [kg], radius r0 [m], inertia i0 [kg m^2]) at the largest overlap of a head-on impact at
    ``speed`` [m/s], for each case ((E*, G*, gamma, zeta_t, mu), is_pair): the linear modes of
    :meth:`Scene.critical_time_step` with the tangent stiffnesses dF_n/d delta = 2 E* sqrt(R* delta_max)
    and k_t = 8 G* sqrt(R* delta_max); a pair partner is an equal sphere (R* = r/2, m* = m/2). The
    dashpot's ratio c/(2 sqrt(k_tangent m*)) is gamma / (2 sqrt(1.5)) at every overlap."""
    rot = 1.0 / m0 + r0 * r0 / i0
    out = []
    for (es, gs, gam, zt, mu), pair in cases:
        rs, ms = (0.5 * r0, 0.5 * m0) if pair else (r0, m0)
        sq = math.sqrt(rs * hertz_max_overlap(es, rs, ms, speed))
        f = 2.0 if pair else 1.0
        out.append((f * 2.0 * es * sq / m0, gam / (2.0 * math.sqrt(1.5))))
        if mu > 0:
            out.append((f * 8.0 * gs * sq * rot, zt * math.sqrt(rot * m0)))
    return out


def hertz_time_steps(
    m0: float,
    r0: float,
    i0: float,
    r_min: float,
    density: float,
    particle: HertzContact,
    speed: float,
    cases: list[tuple[tuple[float, float, float, float, float], bool]],
) -> dict[str, float]:
    """The Hertz time-step limits [s]: ``rayleigh_s`` (Rayleigh time of the smallest sphere, radius
    ``r_min``), ``contact_s`` (undamped contact time of the lightest sphere hitting an equal one or
    the stiffest wall at ``speed``), ``stability_s`` (2/omega_max of :func:`hertz_modes`; 0.496 t_c
    for the normal pair mode). ``Scene.critical_time_step`` is min(rayleigh_s, stability_s)."""
    tc = [hertz_contact_time(p[0], 0.5 * r0 if pair else r0, 0.5 * m0 if pair else m0, speed) for p, pair in cases]
    return {
        "rayleigh_s": rayleigh_time(r_min, density, particle),
        "contact_s": min(tc),
        "stability_s": 2.0 / math.sqrt(max(w2 for w2, _ in hertz_modes(m0, r0, i0, speed, cases))),
    }


ContactLaw = LinearContact | HertzContact


@dataclass(frozen=True)
class Scene:
    """Everything static about a run.

    radius: particle radii [m], shape (n,); density [kg/m^3]; thickness: out-of-plane
    thickness of 2D discs [m] (mass = rho pi r^2 t, PFC2D convention, default 1 m);
    gravity [m/s^2], shape (dim,) (default -9.81 along y in 2D, along z in 3D);
    clip_normal: the normal force is clipped at zero (no attraction at the end of a contact).
    ``wall_contacts`` maps a wall's material name to its contact law; a wall material not
    listed uses ``contact``. All laws of a scene are of one model: :class:`LinearContact` or
    :class:`HertzContact` (3D only; then ``impact_speed_m_s``, the highest relative normal
    impact speed expected [m/s], sets the Hertz contact-time limit of the time step).
    ``local_damping``: Cundall's local non-viscous damping coefficient alpha in [0, 1) on every
    particle's unbalanced force and moment (0 = off; :mod:`warpdem.engine.laws`); independent of
    (and combinable with) the contact dashpots (``LinearContact.damping_ratio``).
    ``rolling_model``: the rolling resistance of laws with ``rolling_friction`` > 0: "constant"
    (constant directional torque, Ai et al. 2011 model A, ``laws.rolling_torque``) or "epsd"
    (elastic-plastic spring-dashpot, model C, ``laws.epsd_torque``: rolling stiffness
    k_r = 2.25 k_n mu_r^2 R*^2 with k_n the normal stiffness (Hertz: its tangent 2 E* sqrt(R* delta)),
    dashpot c_r = ``rolling_damping_ratio`` * 2 sqrt(I_r k_r), I_r = 1/(1/(I_i + m_i r_i^2) +
    1/(I_j + m_j r_j^2)) (I_i + m_i r_i^2 for a wall); Ai et al. 2011, Iwashita & Oda 1998).
    """

    dim: int
    radius: np.ndarray
    density: float
    contact: ContactLaw
    domain: Domain
    walls: tuple[Wall, ...] = ()
    wall_contacts: dict[str, ContactLaw] = field(default_factory=dict)
    gravity: np.ndarray | None = None
    thickness: float = 1.0
    clip_normal: bool = True
    impact_speed_m_s: float | None = None
    local_damping: float = 0.0
    rolling_model: str = "constant"
    rolling_damping_ratio: float = 0.3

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
            if isinstance(w, Cylinder):
                ok = w.dim == self.dim
            if not ok:
                raise SceneError(f"walls[{k}] ({type(w).__name__}) is not a {self.dim}D wall type")
            if w.motion is not None and len(w.motion.velocity_m_s) != self.dim:
                nc = len(w.motion.velocity_m_s)
                raise SceneError(f"walls[{k}].motion has {nc} components, the scene is {self.dim}D")
            if w.rotation is not None:
                _check_rotation(k, w, self.dim)
        object.__setattr__(self, "walls", walls)
        if self.rolling_model not in ("constant", "epsd"):
            raise SceneError(f"rolling_model must be 'constant' or 'epsd', got {self.rolling_model!r}")
        eta = self.rolling_damping_ratio
        if not (math.isfinite(eta) and eta >= 0.0):
            raise SceneError(f"rolling_damping_ratio must be >= 0, got {eta!r}")
        a = self.local_damping
        if not (math.isfinite(a) and 0.0 <= a < 1.0):
            raise SceneError(f"local_damping (Cundall's alpha) must be in [0, 1), got {a!r}")
        kind = type(self.contact)
        for name, law in self.wall_contacts.items():
            if type(law) is not kind:
                raise SceneError(
                    f"wall_contacts[{name!r}] is a {type(law).__name__} but contact is a {kind.__name__}: "
                    "one contact model per scene"
                )
        if self.rolling and not self.friction:
            raise SceneError(
                "rolling_friction > 0 needs Coulomb friction > 0 in some contact law (without friction the "
                "scene integrates no spin, so there is no rolling to resist)"
            )
        if self.hertz:
            if self.dim == 2:
                raise SceneError(
                    "HertzContact is for 3D spheres: 2D discs are cylinders, whose Hertz line contact has no "
                    "F ~ delta^(3/2) law (and a logarithmic, size-dependent one); use LinearContact in 2D"
                )
            v = self.impact_speed_m_s
            if v is None or not (math.isfinite(v) and v > 0):
                raise SceneError(
                    f"impact_speed_m_s must be > 0 m/s with HertzContact (the highest expected impact speed, "
                    f"for the Hertz contact time limit of dt), got {v!r}"
                )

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

    def wall_contact(self, wall: Wall) -> ContactLaw:
        return self.wall_contacts.get(wall.material, self.contact)

    @property
    def rolling(self) -> bool:
        """True when any contact law of the scene has rolling resistance."""
        laws = [self.contact] + [self.wall_contact(w) for w in self.walls]
        return any(c.rolling_friction > 0 for c in laws)

    @property
    def hertz(self) -> bool:
        """True when the scene's contact model is Hertz-Mindlin."""
        return isinstance(self.contact, HertzContact)

    def pair_params(self) -> tuple[float, float, float, float, float]:
        """The five numbers the force kernel takes for particle-particle contacts:
        linear (kn [N/m], kt [N/m], zeta_n, zeta_t, mu); Hertz (E* [Pa], G* [Pa], gamma, zeta_t, mu)."""
        c = self.contact
        if isinstance(c, HertzContact):
            from warpdem.engine.laws import hertz_damping_factor

            g = hertz_damping_factor(c.restitution, bool(self.clip_normal))
            return effective_modulus(c, c), effective_shear_modulus(c, c), g, c.tangential_damping_ratio, c.friction
        return c.kn, c.kt, c.damping_ratio, c.tangential_damping_ratio, c.friction

    def wall_params(self, wall: Wall) -> tuple[float, float, float, float, float]:
        """As :meth:`pair_params` for particle-wall contacts with ``wall`` (its material's law;
        Hertz: E*, G* of particle and wall material, the wall material's e, zeta_t, mu)."""
        c = self.wall_contact(wall)
        if isinstance(c, HertzContact):
            from warpdem.engine.laws import hertz_damping_factor

            p = self.contact
            g = hertz_damping_factor(c.restitution, bool(self.clip_normal))
            return effective_modulus(p, c), effective_shear_modulus(p, c), g, c.tangential_damping_ratio, c.friction
        return c.kn, c.kt, c.damping_ratio, c.tangential_damping_ratio, c.friction

    def _hertz_cases(self) -> list[tuple[tuple[float, float, float, float, float], bool]]:
        return [(self.pair_params(), True)] + [(self.wall_params(w), False) for w in self.walls]

    def _lightest(self) -> tuple[float, float, float]:
        m = self.mass
        k = int(np.argmin(m))
        return float(m[k]), float(self.radius[k]), float(self.inertia[k])

    def hertz_time_steps(self) -> dict[str, float]:
        """The Hertz time-step limits [s] (:func:`hertz_time_steps`) of this scene's lightest and
        smallest sphere at ``impact_speed_m_s``."""
        m0, r0, i0 = self._lightest()
        return hertz_time_steps(
            m0, r0, i0, float(self.radius.min()), self.density, self.contact, float(self.impact_speed_m_s),
            self._hertz_cases(),
        )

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

        Hertz-Mindlin: the smaller of the Rayleigh time and the stability limit 2/omega_max of the
        contact modes at the largest overlap of an impact at ``impact_speed_m_s`` (the Hertz
        contact-time rule: 0.496 t_c for the normal pair mode), see :meth:`hertz_time_steps`.
        """
        if self.count == 0:
            return math.inf
        if self.hertz:
            t = self.hertz_time_steps()
            return min(t["rayleigh_s"], t["stability_s"])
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

    def damped_time_step_limit(self, *, packed: bool = False) -> float:
        """Stability limit [s] of the integrator with the dashpot scheme (see
        :mod:`warpdem.engine.laws`): min over the damped modes of the lightest particle of
        ``stable_omega_dt(zeta_mode) / omega_mode`` (inf without dashpots). Modes as in
        :meth:`critical_time_step`; the tangential mode's damping ratio is
        zeta_t sqrt(m (1/m + r^2/I)) (the spin makes the mode lighter). Below
        :meth:`critical_time_step` only for strong damping or dt near the undamped limit.

        ``packed``: the limit of the collective normal modes of a close-packed crystal of the
        lightest particles instead (what a settled packing holds). Their stiffness and dashpot
        matrices have the same shape, sum over contacts of (1 - cos q.b) n n^T, largest
        eigenvalue 6 for the triangular lattice (2D, M point) and 8 for fcc (3D, X point)
        against 2 for one pair: omega^2 grows by P = 3 (2D) or 4 (3D) over the pair mode and
        zeta_mode by sqrt(P). At zeta = 0.9 in 2D that is omega0 dt <= 0.313 / sqrt(3) of the
        pair mode instead of 0.518: above it a settled region chatters, a period-2 limit cycle
        of the explicit dashpot estimate held by the clipping (forces alternating between 0 and
        several weights, v_{n+1/2} alternating; the synchronised velocities and the kinetic
        energy do not see it). Measured (tests/stability/test_stability_chatter.py: 38 discs in
        a triangular stack, zeta 0.9, mu 0.5): chatter from dt_fraction 0.17 up, none at 0.14;
        this bound (infinite crystal) is 0.157. The Simulation warns above it. Linear pair
        contacts only (wall and tangential modes, and Hertz scenes, as without ``packed``)."""
        from warpdem.engine.laws import stable_omega_dt

        if self.count == 0 or not self.damping:
            return math.inf
        if self.hertz:
            m0, r0, i0 = self._lightest()
            modes = hertz_modes(m0, r0, i0, float(self.impact_speed_m_s), self._hertz_cases())
            return min(stable_omega_dt(z) / math.sqrt(w2) for w2, z in modes if z > 0)
        m = self.mass
        k = int(np.argmin(m))
        m0, r0, i0 = float(m[k]), float(self.radius[k]), float(self.inertia[k])
        rot = 1.0 / m0 + r0 * r0 / i0
        modes = []  # (omega^2, zeta)
        p = (3.0 if self.dim == 2 else 4.0) if packed else 1.0  # a crystal's normal mode over one pair's (omega^2)
        for c, pair in [(self.contact, True)] + [(self.wall_contact(w), False) for w in self.walls]:
            q = p if pair else 1.0
            order = 2 if self.clip_normal else 3
            modes.append(((2.0 if pair else 1.0) * q * c.kn / m0, c.damping_ratio * math.sqrt(q), order))
            if c.friction > 0 and c.tangential_damping_ratio > 0:
                zt = c.tangential_damping_ratio * math.sqrt(rot * m0)
                modes.append(((2.0 if pair else 1.0) * c.kt * rot, zt, 2))  # the spin estimate stays 2nd order
        return min(stable_omega_dt(z, order) / math.sqrt(w2) for w2, z, order in modes if z > 0)


def acc_layout(dim: int, energy: bool, friction: bool) -> tuple[dict[str, tuple[int, int]], int]:
    """The packed accumulator record (``Features.packed``): {field: (float offset, floats)} for the force
    f, with the energy books the dissipative forces fd (and fdt with friction), with friction the torque tq
    (1 float in 2D, 3 in 3D), in that order, and the record's length in floats, a multiple of 4 (one
    128-bit vector reduction per 4 floats). 2D with books and friction: [f, fd | fdt, tq, 0], 8 floats;
    3D: [f, fd.x | fd.yz, fdt.xy | fdt.z, tq], 12."""
    widths = [("f", dim)]
    if energy:
        widths.append(("fd", dim))
        if friction:
            widths.append(("fdt", dim))
    if friction:
        widths.append(("tq", 1 if dim == 2 else 3))
    fields, off = {}, 0
    for name, w in widths:
        fields[name] = (off, w)
        off += w
    return fields, -(-off // 4) * 4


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
    hertz: bool = False
    local_damping: bool = False
    rolling: bool = False
    moving_walls: bool = False
    epsd: bool = False
    dashpot3: bool = False  # third-order dashpot velocity estimate (linear, unclipped, damped: laws)
    cylinders: bool = False  # walls.Cylinder (3D drum, 2D circle)
    rotating_walls: bool = False  # walls.Rotation: surface velocity omega x (p - a) in wall contacts
    contact_books: bool = False  # the partner's half of the energy books kept per contact (scatter pass)
    # rows per slice of the pair list (1: CSR; L > 1: sliced ELL, slot k of row i at start[i] + L k, so a
    # warp's k-th slots are contiguous on the GPU)
    list_lanes: int = 1
    # sliced ELL only: rows per window whose rows the list orders by their counts (largest first; 0: none), so that
    # the rows of a slice are of about one length and the slices carry little padding (the lane pass on the CPU,
    # change 103: row i's slots at start[i] + L k still, but row i sits in lane l of slice s where
    # pair_rows[s L + l] = i)
    list_sort: int = 0
    # full pair list (force_pass "full"): each pair in both rows, the owner's slots first in a row and the
    # partner's copy after them, each with its own copy of the pair's springs (no partner writes in the pass)
    full_list: bool = False
    # the accumulators packed per particle (float32, scatter pass; Simulation(packed_acc=)): floats per record
    # (acc_layout), 0 = separate arrays. The scatter pass adds a pair's partner terms and its owner's sums with
    # 128-bit vector reductions
    packed: int = 0
    # per row the first slot's partner kept beside the list (every force pass but the gather one: the pass
    # loads it with the particle's own state, not after the row's start; docs/performance.md, change 54)
    first_partner: bool = False
    # the dissipative forces' whole work booked in integrate (issue 8, change 64; the scatter and lane passes,
    # energy books on, no contact books or rolling resistance): from each particle's summed fd, fdt, tq and its
    # v_{n-1/2}, v_{n+1/2}, as the pair sum F_d . (v_i - v_j) is the particle sum F_d,i . v_i; the force pass
    # books only the springs' energy changes, and a moving or rotating wall's contact F_d . v_wall in the
    # wall-work book (change 104)
    books_in_integrate: bool = False
    # the warp hand-over (issue 8, change 88; packed scatter pass, CUDA by default): a pair's partner terms for a
    # row of the same warp 1-3 rows on go through shared memory into that row's own record reductions instead of
    # by vector reductions of their own (kernels.warp_merge2)
    warp_merge: bool = False
    # the packed particle state (issue 8, change 89; 2D float32, asked for): x, rad and inv_m are strided views of
    # one record [x.x, x.y, r, 1/m] a particle, and with damping v, vd of another [v, v~]; the scatter pass reads
    # each by one 128-bit load (kernels.load_xr)
    packed_state: bool = False
    # the displacement bound (issue 8, change 97; WARPDEM_DISP_BOUND=1, 0.90x on an H200): integrate keeps a
    # bound B on every row's displacement since the last rebuild (B + this step's, the largest of a warp noted in a
    # slot) and tests a row against x_ref only where its bound passes skin/2: the same rebuilds, no x_ref load a step
    disp_bound: bool = False
    # the history lookup of the rebuild's fill pass stops at the old slot that matches (issue 8, change 99; on by
    # default in Simulation, WARPDEM_REMAP_BREAK=0 off): a pair is at most once in a row, so the same springs carry
    # over
    remap_break: bool = False
    # the pair and wall searches' count passes compiled as kernels of their own (issue 8, change 100;
    # WARPDEM_SPLIT_SEARCH=1, not yet run on a GPU): without the fill pass's code the count pass needs fewer
    # registers (sm_90: the pair search 38-40, not 56) and so more rows run at once
    split_search: bool = False
    # the plain force pass's CUDA register cap (issue 8, change 101; WARPDEM_WAVE_FIT=1, not yet run on a GPU; 0:
    # the compiler's choice): where the rows fill the SMs' last wave only in part, a cap that fits more blocks an
    # SM runs them in fewer waves (kernels.wave_fit_cap). The same arithmetic: only the registers differ
    forces_cap: int = 0
    # integrate writes the lane pass's particle records (issue 8, change 108; the CPU's lane pass, on by default,
    # WARPDEM_LANE_PACK=0 off): the rows' records A, B, C of the state it leaves, which the next lane pass reads, so
    # that pass needs no packing pass of its own (one serial pass less a step; after a rebuild it packs as before)
    lane_pack: bool = False
    # the walls-only pass over the rows with wall candidates alone (issue 8, change 109; the CPU's lane pass, on by
    # default, WARPDEM_WALL_ROWS=0 off): a list of those rows, made at each rebuild, one a thread, instead of a
    # thread a row that returns where the row has none (the seed hopper: ~360 of 12,000 rows)
    wall_rows: bool = False

    @property
    def walls(self) -> bool:
        return self.segments or self.planes or self.rects or self.holed or self.cylinders

    @property
    def wall_work(self) -> bool:
        """The wall-work book is kept (walls that translate or rotate do work on the particles)."""
        return self.moving_walls or self.rotating_walls

    @property
    def spin(self) -> bool:
        return self.friction

    @staticmethod
    def of(
        scene: Scene, precision: str, *, gauge: bool = False, track_energy: bool = True, contact_books: bool = False,
        list_lanes: int = 1, list_sort: int = 0, full_list: bool = False, packed: int = 0, first_partner: bool = False,
        books_in_integrate: bool = False, warp_merge: bool = False, packed_state: bool = False,
        disp_bound: bool = False, remap_break: bool = False, split_search: bool = False, forces_cap: int = 0,
        lane_pack: bool = False, wall_rows: bool = False,
    ) -> Features:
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
            hertz=scene.hertz,
            local_damping=scene.local_damping > 0,
            rolling=scene.rolling,
            moving_walls=any(w.motion is not None for w in scene.walls),
            epsd=scene.rolling and scene.rolling_model == "epsd",
            dashpot3=scene.damping and not scene.clip_normal and not scene.hertz,
            cylinders=any(isinstance(w, Cylinder) for w in scene.walls),
            rotating_walls=any(w.rotation is not None for w in scene.walls),
            contact_books=bool(contact_books and track_energy),
            list_lanes=int(list_lanes),
            list_sort=int(list_sort),
            full_list=bool(full_list),
            packed=int(packed),
            first_partner=bool(first_partner),
            books_in_integrate=bool(
                books_in_integrate and track_energy and not contact_books and not scene.rolling
            ),
            warp_merge=bool(warp_merge and packed),
            packed_state=bool(packed_state and scene.dim == 2 and precision == "float32"),
            disp_bound=bool(disp_bound),
            remap_break=bool(remap_break),
            split_search=bool(split_search),
            forces_cap=int(forces_cap),
            lane_pack=bool(lane_pack),
            wall_rows=bool(wall_rows),
        )
