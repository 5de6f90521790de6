"""Scene configuration: TOML files validated once into frozen, typed dataclasses.

A scene file is parsed with :mod:`tomllib` and validated by :func:`load_config` into a
:class:`Config` tree. Unknown keys, wrong types, missing values and impossible combinations
raise :class:`ConfigError`, whose message names the file, the key path
(``geometry.aperture_m``), the bad value and what is allowed. Nothing downstream re-checks.

Units are SI and stated in key names (``_m``, ``_s``, ``_kg_m3``, ``_N_m``, ``_J``, ``_N``,
``_deg``); keys without a suffix are dimensionless. Vertical is ``y`` in 2D and ``z`` in 3D,
gravity points down it; the orifice plane is at height 0.

Schema (defaults in brackets; "one of A | B" = exactly one may be given)::

    [scene]      name (str), dim (2|3), seed (int >= 0), gravity_m_s2 [9.81]
    [particles]  density_kg_m3; one of diameter_m (monodisperse) | [particles.distribution];
                 count (int) -- or geometry.fill_height_m, exactly one of the two;
                 thickness_m [1.0, 2D only: disc mass = rho*pi*r^2*thickness, as in PFC2D]
    [particles.distribution]  kind = "uniform" (d_min_m, d_max_m; uniform in d, by number)
                 | "lognormal" (median_m, sigma = std of ln d, truncated to [d_min_m, d_max_m])
                 | "discrete" (diameters_m = [...], fractions = [...] summing to 1,
                   basis = "number" | "volume" [number])
    [material]   friction (particle-particle Coulomb mu);
                 [material.walls.NAME] named wall materials: the keys of [contact.wall],
                 each defaulting to [contact.wall]
    [contact]    model ["linear" | "hertz"]; tangential_damping_ratio [0.0],
                 clip_normal [true: the normal force is clipped at 0, no attraction];
                 linear: kn_N_m, kt_N_m, damping_ratio (normal VISCOUS ratio zeta:
                 c_n = 2 zeta sqrt(kn m_eff));
                 hertz (3D only; docs/contact-models.md): youngs_modulus_Pa, poisson_ratio,
                 restitution (e in (0, 1], the dashpot factor is derived from it),
                 impact_speed_max_m_s (highest expected impact speed: sets the Hertz
                 contact-time limit of the step, see Config.critical_dt_s);
                 local_damping [0.0]: Cundall's LOCAL (non-viscous) damping coefficient alpha
                 in [0, 1), -alpha |F| sign(v) per component on each particle's unbalanced force
                 and moment (PFC "damp local"); a damping number means the viscous ratio only
                 under damping_ratio and the local alpha only under local_damping;
                 rolling_friction [0.0]: rolling resistance mu_r (needs some friction > 0),
                 rolling_model ["constant": directional torque mu_r R* |F_n|, Ai et al. 2011
                 model A | "epsd": elastic-plastic spring-dashpot, model C], rolling_damping_ratio
                 [0.3, epsd's eta_r]
    [contact.wall]  the default wall material "wall": linear kn_N_m, kt_N_m, damping_ratio |
                 hertz youngs_modulus_Pa (inf = rigid), poisson_ratio, restitution; and
                 tangential_damping_ratio, friction; each defaulting to the particle values
    [geometry]   kind = "silo2d" (flat floor) | "wedge2d" (half_angle_deg from vertical, 0..90)
                 | "silo3d" (box; orifice = "slot" (along the depth, y) | "circle";
                 depth_m; depth_periodic [true for a slot, false for a circle]);
                 width_m (x extent), aperture_m (slot width D or orifice diameter),
                 orifice_offset_m [0.0, x of the orifice centre; silo only],
                 fill_height_m (settled bed height above the orifice; or particles.count),
                 packing_fraction [0.8 in 2D, 0.6 in 3D: settled solid fraction used to convert
                 between count and fill height], drop_height_m [max(3 D, 10 d_max): drop zone
                 below the floor], headroom_m [4 d_max: space above the initial loose fill],
                 wall_material ["wall"], gate_material [= wall_material],
                 vibration_amplitude_m [0.0] and vibration_frequency_Hz [0.0]: the whole container
                 (walls, floor, gate) vibrates vertically, u(t) = A sin(2 pi f t); both > 0 or both 0
    [numerics]   one of dt_s | dt_fraction [0.05] (fraction of the critical step 2/omega_max
                 of the stiffest contact mode on the lightest particle, see
                 Config.critical_dt_s; a dt_s above the critical step is refused);
                 precision ["float32" | "float64"], skin_fraction [0.4, Verlet skin / d_max: rebuilds
                 about half as often as 0.2, docs/performance.md change 21; with a wide size
                 distribution a smaller value keeps the small grains' pair lists short],
                 max_overlap_error [0.4: stop when a contact overlaps more than this fraction of
                 the smaller diameter, checked every step; a two-sided wall saturates at 0.5],
                 device ["auto" | "cpu" | "cuda" | "cuda:N"], force_pass ["auto": the lane pass
                 (eight contacts a vector) on the CPU for a float32 scene with the linear law,
                 no rolling resistance, else the
                 scatter pass; or "scatter" | "lanes" | "gather" | "pairs" | "records" | "full",
                 see Simulation's force_pass]
    [run]        one of settle_ke_ratio [1e-4] | settle_ke_J: settling ends when the kinetic
                 energy falls below settle_ke_J, or below settle_ke_ratio * N * m_mean * g *
                 d_mean; settle_max_s [2.0]; discharge_max_s [10.0, after the gate opens];
                 clog_timeout_s [1.0: no grain through the orifice for this long while grains
                 remain above it = clog]; drained_rate_fraction [0.01, in [0, 1): with no grain
                 above the opening, a discharge rate over the last clog_timeout_s below this
                 fraction of the steady (peak) rate = drained; 0 = off]; reinject [false; true:
                 grains that leave the domain are put back at the top without overlap after
                 each series sample, the run stops on discharge_max_s or a clog, the steady
                 window has no drain cut];
                 steady-window rule (see warpdem.measure.flow): steady_skip_start_s [0.25],
                 steady_end_mass_fraction [0.3], steady_batches [10], steady_min_events [50]
    [output]     dir ["runs/<scene.name>", the run directory], progress [true], quiet [false,
                 no console output at all], series_every_s [0.01, time-series CSV],
                 energy_books [true: the dissipation books and the run's energy balance; false: a
                 faster step (one CPU thread 1.14-1.18x on the seed hopper), no balance, no energy_total_J],
                 mcap = true | [output.mcap], rerun = true | [output.rerun] (absent/false: off)
    [output.mcap] / [output.rerun]  streams [["particles","contacts","scalars"]],
                 one of every_steps | every_s [0.01], t_start_s [0.0], t_end_s [none],
                 contact_min_force_N [0.0], contact_top_fraction [1.0, in (0, 1]],
                 roi_lo_m / roi_hi_m [none; dim numbers each, given together], path [none:
                 inside the run dir]; mcap only: compression ["zstd" | "lz4" | "none"],
                 chunk_size_bytes [1048576, 1024..2**30], foxglove [false]; rerun only: spawn [false: start a
                 local viewer on viewer_port [9876] and stream to it], connect [none: stream to a
                 viewer or gRPC server already listening at this URL, rerun+http://HOST:PORT/proxy]

Overrides (``--set``): ``load_config(path, overrides=["numerics.dt_s=1e-5"])`` applies dotted
``key.path=value`` assignments (value parsed as a TOML literal, else taken as a bare string)
to the raw tables BEFORE validation. An override that sets one member of an exclusive pair
(dt_s/dt_fraction, count/fill_height_m, diameter_m/distribution, settle_ke_J/settle_ke_ratio,
every_steps/every_s) drops the file's other member; in a file, both members are an error.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "ConfigError",
    "Config",
    "SceneConfig",
    "SizeDistribution",
    "ParticlesConfig",
    "WallMaterial",
    "MaterialConfig",
    "ContactConfig",
    "GeometryConfig",
    "NumericsConfig",
    "RunConfig",
    "RecorderConfig",
    "McapConfig",
    "RerunConfig",
    "OutputConfig",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "config_to_toml",
    "parse_override",
    "apply_overrides",
    "default_config_path",
    "particle_volume",
    "fill_area",
]

_NO_VALUE = object()


class ConfigError(ValueError):
    """A scene file (or override) is invalid. ``source`` is the file, ``key`` the dotted key
    path, ``value`` the offending value (absent for a missing key), ``allowed`` what is allowed."""

    def __init__(
        self,
        problem: str,
        *,
        source: str = "<config>",
        key: str = "",
        value: Any = _NO_VALUE,
        allowed: str = "",
    ) -> None:
        self.source = source
        self.key = key
        self.value = None if value is _NO_VALUE else value
        self.problem = problem
        self.allowed = allowed
        where = f"{source}: {key}" if key else source
        what = f" = {value!r}" if value is not _NO_VALUE else ""
        msg = f"{where}{what}: {problem}"
        if allowed:
            msg += f" (allowed: {allowed})"
        super().__init__(msg)


# ---------------------------------------------------------------------------------------------
# dataclasses
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneConfig:
    name: str
    dim: int
    seed: int
    gravity_m_s2: float = 9.81


@dataclass(frozen=True)
class SizeDistribution:
    """Particle diameters. ``kind``: "monodisperse" (from ``particles.diameter_m``), "uniform",
    "lognormal" or "discrete". ``d_min_m``/``d_max_m`` always hold the support (derived for
    monodisperse and discrete)."""

    kind: str
    d_min_m: float
    d_max_m: float
    median_m: float | None = None
    sigma: float | None = None
    diameters_m: tuple[float, ...] = ()
    fractions: tuple[float, ...] = ()
    basis: str = "number"

    def number_fractions(self, dim: int) -> tuple[float, ...]:
        """Discrete kind: fractions by number (converts volume fractions with d**dim)."""
        if self.kind != "discrete":
            raise ValueError("number_fractions() is defined for the discrete kind only")
        if self.basis == "number":
            return self.fractions
        w = [f / d**dim for f, d in zip(self.fractions, self.diameters_m, strict=True)]
        s = sum(w)
        return tuple(x / s for x in w)

    def moment(self, k: int, dim: int) -> float:
        """Number-weighted mean of d**k [m**k]."""
        if self.kind == "monodisperse":
            return self.d_min_m**k
        if self.kind == "uniform":
            a, b = self.d_min_m, self.d_max_m
            if b == a:
                return a**k
            return (b ** (k + 1) - a ** (k + 1)) / ((k + 1) * (b - a))
        if self.kind == "discrete":
            return sum(f * d**k for f, d in zip(self.number_fractions(dim), self.diameters_m, strict=True))
        # truncated lognormal: u = ln d ~ N(mu, s) on [ln a, ln b];
        # E[e^{ku}] = e^{k mu + k^2 s^2/2} [Phi(beta - k s) - Phi(alpha - k s)] / [Phi(beta) - Phi(alpha)]
        assert self.median_m is not None and self.sigma is not None
        mu, s = math.log(self.median_m), self.sigma
        al = (math.log(self.d_min_m) - mu) / s
        be = (math.log(self.d_max_m) - mu) / s
        z = _phi(be) - _phi(al)
        return math.exp(k * mu + 0.5 * (k * s) ** 2) * (_phi(be - k * s) - _phi(al - k * s)) / z

    def mean_m(self, dim: int) -> float:
        return self.moment(1, dim)


def _phi(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


@dataclass(frozen=True)
class ParticlesConfig:
    density_kg_m3: float
    size: SizeDistribution
    count: int | None = None
    thickness_m: float | None = None  # 2D only


@dataclass(frozen=True)
class WallMaterial:
    """A contact material. Linear model: kn_N_m, kt_N_m, damping_ratio (viscous zeta); Hertz
    model (contact.model = "hertz"): youngs_modulus_Pa (inf = rigid), poisson_ratio, restitution,
    and kn_N_m, kt_N_m, damping_ratio are None."""

    kn_N_m: float | None
    kt_N_m: float | None
    damping_ratio: float | None
    tangential_damping_ratio: float
    friction: float
    youngs_modulus_Pa: float | None = None
    poisson_ratio: float | None = None
    restitution: float | None = None
    rolling_friction: float = 0.0


@dataclass(frozen=True)
class MaterialConfig:
    friction: float
    walls: dict[str, WallMaterial] = field(default_factory=dict)


@dataclass(frozen=True)
class ContactConfig:
    """Particle contact law. ``model`` "linear" (kn_N_m, kt_N_m, damping_ratio) or "hertz"
    (youngs_modulus_Pa, poisson_ratio, restitution, impact_speed_max_m_s; the linear keys None)."""

    model: str
    kn_N_m: float | None
    kt_N_m: float | None
    damping_ratio: float | None
    tangential_damping_ratio: float
    clip_normal: bool
    wall: WallMaterial
    youngs_modulus_Pa: float | None = None
    poisson_ratio: float | None = None
    restitution: float | None = None
    impact_speed_max_m_s: float | None = None
    local_damping: float = 0.0
    rolling_friction: float = 0.0
    rolling_model: str = "constant"
    rolling_damping_ratio: float = 0.3


@dataclass(frozen=True)
class GeometryConfig:
    kind: str
    width_m: float
    aperture_m: float
    packing_fraction: float
    drop_height_m: float
    headroom_m: float
    fill_height_m: float | None = None
    orifice_offset_m: float = 0.0
    half_angle_deg: float | None = None
    orifice: str | None = None  # silo3d: "slot" | "circle"; None in 2D (always a slot)
    depth_m: float | None = None
    depth_periodic: bool | None = None
    wall_material: str = "wall"
    gate_material: str = "wall"
    vibration_amplitude_m: float = 0.0  # vertical vibration of the whole container (0: fixed)
    vibration_frequency_Hz: float = 0.0


@dataclass(frozen=True)
class NumericsConfig:
    dt_s: float | None = None
    dt_fraction: float | None = 0.05
    precision: str = "float32"
    skin_fraction: float = 0.4  # measured: docs/performance.md, change 21
    max_overlap_error: float = 0.4
    device: str = "auto"
    cpu_threads: int = 1  # threads of the CPU force pass (0: one per core); ignored on CUDA
    graph_block: int = 0  # steps per captured CUDA graph block (0: off, one step at a time)
    # steps per host sync without graphs (the rebuild test read back once per block); 0: auto, 64 on CUDA
    # (the seed hopper on an H100: 98.7 s against 112.0 s stepping one by one), 1 on CPU (a sync costs nothing there)
    sync_every: int = 0
    # the force pass: "auto" (the lane pass on the CPU where it applies, else the scatter pass; measured: the seed
    # hopper on one thread, 1.46-1.55x the scatter pass with the books, 1.20-1.74x without, docs/performance.md
    # change 102) or one by name
    force_pass: str = "auto"


@dataclass(frozen=True)
class RunConfig:
    settle_ke_ratio: float | None = 1e-4
    settle_ke_J: float | None = None
    settle_max_s: float = 2.0
    discharge_max_s: float = 10.0
    clog_timeout_s: float = 1.0
    drained_rate_fraction: float = 0.01
    reinject: bool = False
    steady_skip_start_s: float = 0.25
    steady_end_mass_fraction: float = 0.3
    steady_batches: int = 10
    steady_min_events: int = 50


STREAMS = ("particles", "contacts", "scalars")


@dataclass(frozen=True)
class RecorderConfig:
    """Fields common to the recorders. Times [s], forces [N], ROI corners [m]."""

    streams: tuple[str, ...] = STREAMS
    every_steps: int | None = None
    every_s: float | None = 0.01
    t_start_s: float = 0.0
    t_end_s: float | None = None
    contact_min_force_N: float = 0.0
    contact_top_fraction: float = 1.0
    roi_lo_m: tuple[float, ...] | None = None
    roi_hi_m: tuple[float, ...] | None = None
    path: str | None = None


@dataclass(frozen=True)
class McapConfig(RecorderConfig):
    compression: str = "zstd"
    chunk_size_bytes: int = 1 << 20
    foxglove: bool = False


@dataclass(frozen=True)
class RerunConfig(RecorderConfig):
    spawn: bool = False
    connect: str | None = None
    viewer_port: int = 9876


@dataclass(frozen=True)
class OutputConfig:
    dir: str
    progress: bool = True
    quiet: bool = False
    series_every_s: float = 0.01
    # the energy books (dissipated by damping and friction, carried out, injected) and so the run's energy balance;
    # off, the force pass and integrate do not book them: a faster step, no balance in results.json
    energy_books: bool = True
    mcap: McapConfig | None = None
    rerun: RerunConfig | None = None

    @property
    def show_progress(self) -> bool:
        return self.progress and not self.quiet


@dataclass(frozen=True)
class Config:
    scene: SceneConfig
    particles: ParticlesConfig
    material: MaterialConfig
    contact: ContactConfig
    geometry: GeometryConfig
    numerics: NumericsConfig
    run: RunConfig
    output: OutputConfig
    source: str = field(default="<dict>", compare=False)

    # ---- derived quantities (all SI) ----
    @property
    def dim(self) -> int:
        return self.scene.dim

    def particle_mass_kg(self, d_m: float) -> float:
        return self.particles.density_kg_m3 * particle_volume(d_m, self.dim, self.particles.thickness_m)

    @property
    def mass_min_kg(self) -> float:
        return self.particle_mass_kg(self.particles.size.d_min_m)

    @property
    def mass_mean_kg(self) -> float:
        """Number-mean particle mass [kg]."""
        s = self.particles.size
        if self.dim == 2:
            return self.particles.density_kg_m3 * math.pi / 4 * s.moment(2, 2) * self.particles.thickness_m
        return self.particles.density_kg_m3 * math.pi / 6 * s.moment(3, 3)

    @property
    def wall_materials(self) -> dict[str, WallMaterial]:
        """All wall materials by name: "wall" ([contact.wall]) and [material.walls.*]."""
        return {"wall": self.contact.wall, **self.material.walls}

    @property
    def k_max_N_m(self) -> float | None:
        """Largest linear stiffness [N/m] (None for the Hertz model)."""
        if self.contact.model == "hertz":
            return None
        ks = [self.contact.kn_N_m, self.contact.kt_N_m]
        for m in self.wall_materials.values():
            ks += [m.kn_N_m, m.kt_N_m]
        return max(ks)

    @property
    def critical_dt_s(self) -> float:
        """Stability limit 2/omega_max [s] that dt_fraction refers to, the same rule as the
        engine's ``Scene.critical_time_step``: for the lightest particle (mass m),
        omega_max^2 = max(2 kn/m, kn_w/m, 2 kt R/m, kt_w R/m) with R = 1 + m r^2/I = 3 for discs,
        3.5 for spheres (the tangential spring also drives spin), tangential terms only where
        that contact has friction. For equal masses and no friction: 2 sqrt(m_eff/k).
        Hertz model: min(Rayleigh time, 2/omega_max at the largest overlap of an impact at
        contact.impact_speed_max_m_s), as ``Scene.critical_time_step`` (over all wall materials)."""
        if self.contact.model == "hertz":
            t = self.hertz_time_steps()
            return min(t["rayleigh_s"], t["stability_s"])
        m = self.mass_min_kg
        rot = 3.0 if self.dim == 2 else 3.5
        c = self.contact
        w2 = [2.0 * c.kn_N_m / m]
        if self.material.friction > 0:
            w2.append(2.0 * c.kt_N_m * rot / m)
        for wm in self.wall_materials.values():
            w2.append(wm.kn_N_m / m)
            if wm.friction > 0:
                w2.append(wm.kt_N_m * rot / m)
        return 2.0 / math.sqrt(max(w2))

    def hertz_time_steps(self) -> dict[str, float]:
        """Hertz model: the time-step limits [s] of ``warpdem.engine.scene.hertz_time_steps``
        (rayleigh_s, contact_s, stability_s) for the smallest sphere at contact.impact_speed_max_m_s,
        over all wall materials (imports the engine, hence Warp)."""
        from warpdem.engine.laws import hertz_damping_factor
        from warpdem.engine.scene import effective_modulus, effective_shear_modulus, hertz_time_steps

        c = self.contact
        p = hertz_material(c, self.material.friction)
        cases = []
        for m, pair in [(p, True)] + [(hertz_material(w, w.friction), False) for w in self.wall_materials.values()]:
            g = hertz_damping_factor(m.restitution, c.clip_normal)
            mix = (effective_modulus(p, m), effective_shear_modulus(p, m))
            cases.append(((*mix, g, m.tangential_damping_ratio, m.friction), pair))
        r0 = 0.5 * self.particles.size.d_min_m
        m0 = self.mass_min_kg
        return hertz_time_steps(
            m0, r0, 0.4 * m0 * r0 * r0, r0, self.particles.density_kg_m3, p, c.impact_speed_max_m_s, cases
        )

    @property
    def dt_s(self) -> float:
        """The time step [s]: numerics.dt_s, or dt_fraction * critical_dt_s."""
        if self.numerics.dt_s is not None:
            return self.numerics.dt_s
        assert self.numerics.dt_fraction is not None
        return self.numerics.dt_fraction * self.critical_dt_s

    @property
    def particle_count(self) -> int:
        """Number of particles: particles.count, or from geometry.fill_height_m."""
        if self.particles.count is not None:
            return self.particles.count
        assert self.geometry.fill_height_m is not None
        return _count_for_height(self.geometry, self.particles, self.dim, self.geometry.fill_height_m)

    @property
    def fill_height_m(self) -> float:
        """Settled bed height above the orifice [m]: given, or estimated from the count with
        geometry.packing_fraction."""
        if self.geometry.fill_height_m is not None:
            return self.geometry.fill_height_m
        assert self.particles.count is not None
        return _height_for_count(self.geometry, self.particles, self.dim, self.particles.count)

    @property
    def settle_ke_threshold_J(self) -> float:
        """Kinetic energy below which settling is complete [J]."""
        if self.run.settle_ke_J is not None:
            return self.run.settle_ke_J
        assert self.run.settle_ke_ratio is not None
        n = self.particle_count
        d_mean = self.particles.size.mean_m(self.dim)
        return self.run.settle_ke_ratio * n * self.mass_mean_kg * self.scene.gravity_m_s2 * d_mean

    def derived(self) -> dict[str, Any]:
        """Derived values for run metadata (not loadable config keys)."""
        s = self.particles.size
        return {
            "particle_count": self.particle_count,
            "fill_height_m": self.fill_height_m,
            "dt_s": self.dt_s,
            "critical_dt_s": self.critical_dt_s,
            "d_min_m": s.d_min_m,
            "d_max_m": s.d_max_m,
            "d_mean_m": s.mean_m(self.dim),
            "mass_min_kg": self.mass_min_kg,
            "mass_mean_kg": self.mass_mean_kg,
            "k_max_N_m": self.k_max_N_m,
            "settle_ke_threshold_J": self.settle_ke_threshold_J,
        }


def hertz_material(m: ContactConfig | WallMaterial, friction: float):
    """The engine's ``HertzContact`` of a Hertz-model material table (``friction``: its mu)."""
    from warpdem.engine.scene import HertzContact

    return HertzContact(
        youngs_modulus_Pa=m.youngs_modulus_Pa,
        poisson_ratio=m.poisson_ratio,
        restitution=m.restitution,
        friction=friction,
        tangential_damping_ratio=m.tangential_damping_ratio,
        rolling_friction=m.rolling_friction,
    )


def particle_volume(d_m: float, dim: int, thickness_m: float | None = None) -> float:
    """Volume of one particle [m^3]: a disc of thickness ``thickness_m`` in 2D, a sphere in 3D."""
    if dim == 2:
        return math.pi * d_m * d_m / 4.0 * (1.0 if thickness_m is None else thickness_m)
    return math.pi * d_m**3 / 6.0


def fill_area(geom: GeometryConfig, height_m: float) -> float:
    """Cross-section of the container between the orifice plane and ``height_m`` [m^2 in 2D
    (per unit thickness), m^3 in 3D]."""
    h = max(0.0, height_m)
    if geom.kind == "silo2d":
        return geom.width_m * h
    if geom.kind == "wedge2d":
        assert geom.half_angle_deg is not None
        t = math.tan(math.radians(geom.half_angle_deg))
        hw = (geom.width_m - geom.aperture_m) / (2.0 * t)  # height where the wedge meets the walls
        hl = min(h, hw)
        area = geom.aperture_m * hl + t * hl * hl
        return area + geom.width_m * max(0.0, h - hw)
    assert geom.depth_m is not None
    return geom.width_m * geom.depth_m * h


def _solid_per_particle(p: ParticlesConfig, dim: int) -> float:
    """Mean particle volume [m^2 per unit thickness in 2D, m^3 in 3D]."""
    if dim == 2:
        return math.pi / 4.0 * p.size.moment(2, 2)
    return math.pi / 6.0 * p.size.moment(3, 3)


def _count_for_height(g: GeometryConfig, p: ParticlesConfig, dim: int, h: float) -> int:
    return max(1, round(g.packing_fraction * fill_area(g, h) / _solid_per_particle(p, dim)))


def _height_for_count(g: GeometryConfig, p: ParticlesConfig, dim: int, n: int) -> float:
    target = n * _solid_per_particle(p, dim) / g.packing_fraction
    lo, hi = 0.0, 1.0
    while fill_area(g, hi) < target:
        hi *= 2.0
    for _ in range(200):  # bisection: fill_area is monotone in the height
        mid = 0.5 * (lo + hi)
        if fill_area(g, mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ---------------------------------------------------------------------------------------------
# schema: allowed keys per table ("*" = any name)
# ---------------------------------------------------------------------------------------------

_LINEAR_KEYS = ("kn_N_m", "kt_N_m", "damping_ratio")
_HERTZ_KEYS = ("youngs_modulus_Pa", "poisson_ratio", "restitution")
_WALL_KEYS = _LINEAR_KEYS + ("tangential_damping_ratio", "friction", "rolling_friction") + _HERTZ_KEYS
_REC_KEYS = (
    "streams",
    "every_steps",
    "every_s",
    "t_start_s",
    "t_end_s",
    "contact_min_force_N",
    "contact_top_fraction",
    "roi_lo_m",
    "roi_hi_m",
    "path",
)
SCHEMA: dict[str, tuple[str, ...]] = {
    "": ("scene", "particles", "material", "contact", "geometry", "numerics", "run", "output"),
    "scene": ("name", "dim", "seed", "gravity_m_s2"),
    "particles": ("count", "density_kg_m3", "diameter_m", "distribution", "thickness_m"),
    "particles.distribution": (
        "kind",
        "d_min_m",
        "d_max_m",
        "median_m",
        "sigma",
        "diameters_m",
        "fractions",
        "basis",
    ),
    "material": ("friction", "walls"),
    "material.walls": ("*",),
    "material.walls.*": _WALL_KEYS,
    "contact": (
        "model",
        "kn_N_m",
        "kt_N_m",
        "damping_ratio",
        "tangential_damping_ratio",
        "clip_normal",
        "wall",
        "youngs_modulus_Pa",
        "poisson_ratio",
        "restitution",
        "impact_speed_max_m_s",
        "local_damping",
        "rolling_friction",
        "rolling_model",
        "rolling_damping_ratio",
    ),
    "contact.wall": _WALL_KEYS,
    "geometry": (
        "kind",
        "width_m",
        "aperture_m",
        "orifice_offset_m",
        "fill_height_m",
        "packing_fraction",
        "half_angle_deg",
        "orifice",
        "depth_m",
        "depth_periodic",
        "drop_height_m",
        "headroom_m",
        "wall_material",
        "gate_material",
        "vibration_amplitude_m",
        "vibration_frequency_Hz",
    ),
    "numerics": (
        "dt_s", "dt_fraction", "precision", "skin_fraction", "max_overlap_error", "device", "cpu_threads",
        "graph_block", "sync_every", "force_pass",
    ),
    "run": (
        "settle_ke_ratio",
        "settle_ke_J",
        "settle_max_s",
        "discharge_max_s",
        "clog_timeout_s",
        "drained_rate_fraction",
        "reinject",
        "steady_skip_start_s",
        "steady_end_mass_fraction",
        "steady_batches",
        "steady_min_events",
    ),
    "output": ("dir", "progress", "quiet", "series_every_s", "energy_books", "mcap", "rerun"),
    "output.mcap": _REC_KEYS + ("compression", "chunk_size_bytes", "foxglove"),
    "output.rerun": _REC_KEYS + ("spawn", "connect", "viewer_port"),
}
#: tables that may also be given as a bool (true = defaults, false = off)
_BOOL_TABLES = ("output.mcap", "output.rerun")
#: exclusive pairs: an override of one member drops the file's other member
_EXCLUSIVE = (
    ("numerics.dt_s", "numerics.dt_fraction"),
    ("particles.count", "geometry.fill_height_m"),
    ("particles.diameter_m", "particles.distribution"),
    ("run.settle_ke_J", "run.settle_ke_ratio"),
    ("output.mcap.every_steps", "output.mcap.every_s"),
    ("output.rerun.every_steps", "output.rerun.every_s"),
)


def _schema_table(path: str) -> tuple[str, ...] | None:
    if path in SCHEMA:
        return SCHEMA[path]
    parts = path.split(".")
    for i in range(len(parts)):
        cand = ".".join(parts[:i] + ["*"] + parts[i + 1 :])
        if cand in SCHEMA:
            return SCHEMA[cand]
    return None


def _schema_is_table(path: str) -> bool:
    return _schema_table(path) is not None


# ---------------------------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------------------------


class _Tab:
    """One TOML table under validation; rejects keys outside the schema at construction."""

    def __init__(self, data: Any, path: str, source: str, *, allowed: Sequence[str] | None = None):
        self.path, self.source = path, source
        if not isinstance(data, dict):
            raise ConfigError(
                "must be a table",
                source=source,
                key=path or "<top level>",
                value=data,
                allowed="a TOML table [" + path + "]",
            )
        self.data: dict[str, Any] = data
        keys = tuple(allowed) if allowed is not None else (_schema_table(path) or ())
        if "*" not in keys:
            for k in self.data:
                if k not in keys:
                    where = f"[{path}]" if path else "the top level"
                    raise ConfigError(
                        "unknown key",
                        source=source,
                        key=self.key(k),
                        value=self.data[k],
                        allowed=f"keys in {where}: " + ", ".join(keys),
                    )

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def err(self, k: str, problem: str, allowed: str = "", value: Any = _NO_VALUE) -> ConfigError:
        if value is _NO_VALUE and k in self.data:
            value = self.data[k]
        return ConfigError(problem, source=self.source, key=self.key(k), value=value, allowed=allowed)

    def has(self, k: str) -> bool:
        return k in self.data

    def _get(self, k: str, default: Any, allowed: str) -> Any:
        if k in self.data:
            return self.data[k]
        if default is _NO_VALUE:
            raise ConfigError("missing required key", source=self.source, key=self.key(k), allowed=allowed)
        return default

    def float(
        self,
        k: str,
        default: Any = _NO_VALUE,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
        allowed: str = "",
    ) -> Any:
        rng = allowed or _range_text(gt, ge, lt, le) or "a finite number"
        v = self._get(k, default, rng)
        if v is None or (k not in self.data):
            return v
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(k, f"wrong type {type(v).__name__}, expected a number", rng)
        v = float(v)
        if not math.isfinite(v):
            raise self.err(k, "must be finite", rng)
        if (
            (gt is not None and not v > gt)
            or (ge is not None and not v >= ge)
            or (lt is not None and not v < lt)
            or (le is not None and not v <= le)
        ):
            raise self.err(k, "out of range", rng)
        return v

    def int(
        self,
        k: str,
        default: Any = _NO_VALUE,
        *,
        ge: int | None = None,
        le: int | None = None,
        choices: Sequence[int] = (),
        allowed: str = "",
    ) -> Any:
        rng = allowed or (
            " | ".join(map(str, choices))
            if choices
            else (f"an integer >= {ge}" if ge is not None else "an integer")
            + (f" and <= {le}" if le is not None else "")
        )
        v = self._get(k, default, rng)
        if v is None or (k not in self.data):
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"wrong type {type(v).__name__}, expected an integer", rng)
        if (choices and v not in choices) or (ge is not None and v < ge) or (le is not None and v > le):
            raise self.err(k, "out of range", rng)
        return v

    def bool(self, k: str, default: Any = _NO_VALUE) -> Any:
        v = self._get(k, default, "true | false")
        if k in self.data and not isinstance(v, bool):
            raise self.err(k, f"wrong type {type(v).__name__}, expected a boolean", "true | false")
        return v

    def str(
        self, k: str, default: Any = _NO_VALUE, *, choices: Sequence[str] = (), pattern: str = "", allowed: str = ""
    ) -> Any:
        al = allowed or (" | ".join(f'"{c}"' for c in choices) if choices else "a string")
        v = self._get(k, default, al)
        if k not in self.data:
            return v
        if not isinstance(v, str):
            raise self.err(k, f"wrong type {type(v).__name__}, expected a string", al)
        if choices and v not in choices:
            raise self.err(k, "not an allowed value", al)
        if pattern and not re.fullmatch(pattern, v):
            raise self.err(k, "not an allowed value", al)
        if not choices and not pattern and not v.strip():
            raise self.err(k, "must not be empty", al)
        return v

    def float_list(
        self, k: str, default: Any = _NO_VALUE, *, length: int | None = None, gt: float | None = None, allowed: str = ""
    ) -> Any:
        al = allowed or (f"a list of {length} numbers" if length else "a non-empty list of numbers")
        if gt is not None:
            al += f", each > {gt:g}"
        v = self._get(k, default, al)
        if k not in self.data:
            return v
        if not isinstance(v, list) or not v or (length is not None and len(v) != length):
            raise self.err(k, "wrong type or length", al)
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
                raise self.err(k, f"element {x!r} is not a finite number", al)
            if gt is not None and not float(x) > gt:
                raise self.err(k, f"element {x!r} out of range", al)
            out.append(float(x))
        return tuple(out)

    def forbid(self, keys: Iterable[str], why: str, allowed: str = "") -> None:
        for k in keys:
            if k in self.data:
                raise self.err(k, f"not used {why}", allowed)


def _range_text(gt: float | None, ge: float | None, lt: float | None, le: float | None) -> str:
    lo = f"> {gt:g}" if gt is not None else (f">= {ge:g}" if ge is not None else "")
    hi = f"< {lt:g}" if lt is not None else (f"<= {le:g}" if le is not None else "")
    if lo and hi:
        return f"a number {lo} and {hi}"
    return f"a number {lo or hi}" if (lo or hi) else ""


def _exclusive(t: _Tab, a: str, b: str, note: str = "") -> None:
    if t.has(a) and t.has(b):
        raise t.err(
            b, f"given together with {t.key(a)} = {t.data[a]!r}{note}", f"exactly one of {t.key(a)} | {t.key(b)}"
        )


# ---------------------------------------------------------------------------------------------
# section validators
# ---------------------------------------------------------------------------------------------


def _scene(t: _Tab) -> SceneConfig:
    return SceneConfig(
        name=t.str("name", pattern=r"[A-Za-z0-9_.\-]+", allowed="a name of letters, digits, _ . -"),
        dim=t.int("dim", choices=(2, 3)),
        seed=t.int("seed", ge=0),
        gravity_m_s2=t.float("gravity_m_s2", 9.81, ge=0.0),
    )


def _distribution(t: _Tab, dim: int) -> SizeDistribution:
    kinds = ("uniform", "lognormal", "discrete")
    kind = t.str("kind", choices=kinds)
    per_kind = {
        "uniform": ("kind", "d_min_m", "d_max_m"),
        "lognormal": ("kind", "d_min_m", "d_max_m", "median_m", "sigma"),
        "discrete": ("kind", "diameters_m", "fractions", "basis"),
    }
    ok = per_kind[kind]
    t.forbid([k for k in t.data if k not in ok], f"by kind = {kind!r}", f"keys for {kind}: " + ", ".join(ok))
    if kind == "discrete":
        ds = t.float_list("diameters_m", gt=0.0)
        fr = t.float_list("fractions", allowed="a list of numbers >= 0 summing to 1, one per diameter")
        if len(fr) != len(ds):
            raise t.err(
                "fractions", f"has {len(fr)} entries for {len(ds)} diameters", "one fraction per entry of diameters_m"
            )
        if any(f < 0 for f in fr) or abs(sum(fr) - 1.0) > 1e-6:
            raise t.err(
                "fractions",
                f"must be >= 0 and sum to 1 (sum {sum(fr):.9g})",
                "a list of numbers >= 0 summing to 1 within 1e-6",
            )
        if len(set(ds)) != len(ds):
            raise t.err("diameters_m", "has repeated diameters", "distinct diameters")
        basis = t.str("basis", "number", choices=("number", "volume"))
        used = [d for d, f in zip(ds, fr, strict=True) if f > 0]
        return SizeDistribution(kind, min(used), max(used), diameters_m=ds, fractions=fr, basis=basis)
    dmin = t.float("d_min_m", gt=0.0)
    dmax = t.float("d_max_m", gt=0.0)
    if not dmax > dmin:
        raise t.err("d_max_m", f"must exceed d_min_m = {dmin!r}", "d_max_m > d_min_m")
    if kind == "uniform":
        return SizeDistribution(kind, dmin, dmax)
    med = t.float("median_m", gt=0.0)
    sig = t.float("sigma", gt=0.0, le=3.0)
    if not dmin <= med <= dmax:
        raise t.err("median_m", "outside [d_min_m, d_max_m]", f"{dmin:g} <= median_m <= {dmax:g}")
    dist = SizeDistribution(kind, dmin, dmax, median_m=med, sigma=sig)
    z = _phi((math.log(dmax) - math.log(med)) / sig) - _phi((math.log(dmin) - math.log(med)) / sig)
    if z < 1e-3:
        raise t.err(
            "sigma",
            f"truncation to [d_min_m, d_max_m] keeps only {z:.2e} of the distribution",
            "a truncation keeping >= 1e-3 of the probability",
        )
    return dist


def _particles(t: _Tab, dim: int) -> ParticlesConfig:
    rho = t.float("density_kg_m3", gt=0.0)
    _exclusive(t, "diameter_m", "distribution")
    if t.has("distribution"):
        size = _distribution(_Tab(t.data["distribution"], t.key("distribution"), t.source), dim)
    elif t.has("diameter_m"):
        d = t.float("diameter_m", gt=0.0)
        size = SizeDistribution("monodisperse", d, d)
    else:
        raise ConfigError(
            "missing: give diameter_m (monodisperse) or a [particles.distribution] table",
            source=t.source,
            key=t.key("diameter_m"),
            allowed="exactly one of particles.diameter_m | particles.distribution",
        )
    count = t.int("count", None, ge=1)
    if dim == 2:
        thick = t.float("thickness_m", 1.0, gt=0.0)
    else:
        t.forbid(["thickness_m"], "in 3D (spheres)", "thickness_m only when scene.dim = 2")
        thick = None
    return ParticlesConfig(density_kg_m3=rho, size=size, count=count, thickness_m=thick)


def _wall_material(t: _Tab, base: WallMaterial) -> WallMaterial:
    if base.youngs_modulus_Pa is not None:  # Hertz model
        t.forbid(_LINEAR_KEYS, 'with contact.model = "hertz"', "Hertz keys: " + ", ".join(_HERTZ_KEYS))
        return WallMaterial(
            kn_N_m=None,
            kt_N_m=None,
            damping_ratio=None,
            tangential_damping_ratio=t.float("tangential_damping_ratio", base.tangential_damping_ratio, ge=0.0, lt=1.0),
            friction=t.float("friction", base.friction, ge=0.0),
            rolling_friction=t.float("rolling_friction", base.rolling_friction, ge=0.0),
            youngs_modulus_Pa=_modulus(t, base.youngs_modulus_Pa),
            poisson_ratio=t.float("poisson_ratio", base.poisson_ratio, gt=-1.0, le=0.5),
            restitution=t.float("restitution", base.restitution, gt=0.0, le=1.0),
        )
    t.forbid(_HERTZ_KEYS, 'with contact.model = "linear"', 'kn_N_m, kt_N_m, damping_ratio (or model = "hertz")')
    return WallMaterial(
        kn_N_m=t.float("kn_N_m", base.kn_N_m, gt=0.0),
        kt_N_m=t.float("kt_N_m", base.kt_N_m, ge=0.0),
        damping_ratio=t.float("damping_ratio", base.damping_ratio, ge=0.0, lt=1.0),
        tangential_damping_ratio=t.float("tangential_damping_ratio", base.tangential_damping_ratio, ge=0.0, lt=1.0),
        friction=t.float("friction", base.friction, ge=0.0),
        rolling_friction=t.float("rolling_friction", base.rolling_friction, ge=0.0),
    )


def _modulus(t: _Tab, default: Any = _NO_VALUE) -> Any:
    """Young's modulus [Pa]: > 0, or inf (a rigid material: TOML ``inf``)."""
    if t.data.get("youngs_modulus_Pa") == math.inf:
        return math.inf
    return t.float("youngs_modulus_Pa", default, gt=0.0, allowed="a number > 0 (Pa), or inf for a rigid material")


def _contact(t: _Tab, friction: float, dim: int = 3) -> ContactConfig:
    model = t.str("model", "linear", choices=("linear", "hertz"))
    if model == "hertz":
        if dim != 3:
            raise t.err(
                "model",
                "Hertz contact is for 3D spheres (2D discs are cylinders: no delta^(3/2) law)",
                'model = "linear" when scene.dim = 2',
            )
        t.forbid(_LINEAR_KEYS, 'with contact.model = "hertz"', "Hertz keys: " + ", ".join(_HERTZ_KEYS))
        e_mod = t.float("youngs_modulus_Pa", gt=0.0)
        nu = t.float("poisson_ratio", gt=-1.0, le=0.5)
        e = t.float("restitution", gt=0.0, le=1.0)
        zeta_t = t.float("tangential_damping_ratio", 0.0, ge=0.0, lt=1.0)
        v_max = t.float("impact_speed_max_m_s", gt=0.0)
        clip = t.bool("clip_normal", True)
        mur = t.float("rolling_friction", 0.0, ge=0.0)
        base = WallMaterial(None, None, None, zeta_t, friction, e_mod, nu, e, mur)
        wall = _wall_material(_Tab(t.data.get("wall", {}), t.key("wall"), t.source), base)
        alpha = t.float("local_damping", 0.0, ge=0.0, lt=1.0)
        return ContactConfig(
            model, None, None, None, zeta_t, clip, wall, e_mod, nu, e, v_max, alpha, mur, *_rolling_keys(t)
        )
    t.forbid(
        _HERTZ_KEYS + ("impact_speed_max_m_s",),
        'with contact.model = "linear"',
        'linear keys: kn_N_m, kt_N_m, damping_ratio (or model = "hertz")',
    )
    kn = t.float("kn_N_m", gt=0.0)
    kt = t.float("kt_N_m", ge=0.0)
    zeta = t.float("damping_ratio", ge=0.0, lt=1.0)
    zeta_t = t.float("tangential_damping_ratio", 0.0, ge=0.0, lt=1.0)
    clip = t.bool("clip_normal", True)
    mur = t.float("rolling_friction", 0.0, ge=0.0)
    base = WallMaterial(kn, kt, zeta, zeta_t, friction, rolling_friction=mur)
    wall = _wall_material(_Tab(t.data.get("wall", {}), t.key("wall"), t.source), base)
    alpha = t.float("local_damping", 0.0, ge=0.0, lt=1.0)
    rm, eta = _rolling_keys(t)
    return ContactConfig(
        model, kn, kt, zeta, zeta_t, clip, wall, local_damping=alpha, rolling_friction=mur, rolling_model=rm,
        rolling_damping_ratio=eta,
    )


def _rolling_keys(t: _Tab) -> tuple[str, float]:
    return (
        t.str("rolling_model", "constant", choices=("constant", "epsd")),
        t.float("rolling_damping_ratio", 0.3, ge=0.0),
    )


def _geometry(t: _Tab, dim: int, particles: ParticlesConfig, walls: Mapping[str, WallMaterial]) -> GeometryConfig:
    kinds2, kinds3 = ("silo2d", "wedge2d"), ("silo3d",)
    kind = t.str("kind", choices=kinds2 + kinds3)
    allowed_kinds = kinds2 if dim == 2 else kinds3
    if kind not in allowed_kinds:
        raise t.err("kind", f"not a {dim}D geometry (scene.dim = {dim})", " | ".join(f'"{k}"' for k in allowed_kinds))
    d_min, d_max = particles.size.d_min_m, particles.size.d_max_m
    width = t.float("width_m", gt=0.0)
    ap = t.float("aperture_m", gt=0.0)
    if not ap > d_min:
        raise t.err(
            "aperture_m",
            f"no particle fits through it (d_min = {d_min:g} m)",
            f"aperture_m > the smallest diameter {d_min:g}",
        )
    if not width >= ap + 2 * d_max:
        raise t.err(
            "width_m",
            f"too narrow for aperture_m = {ap:g} and d_max = {d_max:g}",
            f"width_m >= aperture_m + 2 d_max = {ap + 2 * d_max:g}",
        )
    if kind == "wedge2d":
        half = t.float("half_angle_deg", gt=0.0, lt=90.0)
        offset = t.float("orifice_offset_m", 0.0)
        if offset != 0.0:
            raise t.err("orifice_offset_m", "the wedge2d hopper is symmetric", "0.0 for wedge2d")
    else:
        t.forbid(["half_angle_deg"], f"by kind = {kind!r}", "half_angle_deg only for wedge2d")
        half = None
        offset = t.float("orifice_offset_m", 0.0)
        if not abs(offset) + ap / 2 <= width / 2 - d_max:
            raise t.err(
                "orifice_offset_m",
                "puts the orifice too close to a side wall",
                f"|orifice_offset_m| <= {width / 2 - d_max - ap / 2:g}",
            )
    if kind == "silo3d":
        orifice = t.str("orifice", "slot", choices=("slot", "circle"))
        depth = t.float("depth_m", gt=0.0)
        if not depth >= 2 * d_max:
            raise t.err("depth_m", "too shallow", f"depth_m >= 2 d_max = {2 * d_max:g}")
        periodic = t.bool("depth_periodic", orifice == "slot")
        if orifice == "circle" and not (ap <= depth - 2 * d_max):
            raise t.err(
                "aperture_m",
                f"circular orifice does not fit in depth_m = {depth:g}",
                f"aperture_m <= depth_m - 2 d_max = {depth - 2 * d_max:g}",
            )
    else:
        t.forbid(["orifice", "depth_m", "depth_periodic"], f"by kind = {kind!r}", "only for silo3d")
        orifice, depth, periodic = None, None, None
    packing = t.float("packing_fraction", 0.8 if dim == 2 else 0.6, gt=0.0, lt=1.0)
    fill_h = t.float("fill_height_m", None, gt=0.0)
    drop = t.float("drop_height_m", max(3 * ap, 10 * d_max), gt=0.0)
    head = t.float("headroom_m", 4 * d_max, ge=0.0)
    names = ", ".join(f'"{n}"' for n in walls)
    wmat = t.str("wall_material", "wall")
    if wmat not in walls:
        raise t.err("wall_material", "no such wall material", names)
    gmat = t.str("gate_material", wmat)
    if gmat not in walls:
        raise t.err("gate_material", "no such wall material", names)
    amp = t.float("vibration_amplitude_m", 0.0, ge=0.0)
    freq = t.float("vibration_frequency_Hz", 0.0, ge=0.0)
    if (amp > 0.0) != (freq > 0.0):
        key = "vibration_frequency_Hz" if amp > 0.0 else "vibration_amplitude_m"
        problem = "a vibration needs both an amplitude and a frequency"
        raise t.err(key, problem if t.has(key) else "missing: " + problem, "> 0 with the other > 0, or both 0")
    return GeometryConfig(
        kind=kind,
        width_m=width,
        aperture_m=ap,
        packing_fraction=packing,
        drop_height_m=drop,
        headroom_m=head,
        fill_height_m=fill_h,
        orifice_offset_m=offset,
        half_angle_deg=half,
        orifice=orifice,
        depth_m=depth,
        depth_periodic=periodic,
        wall_material=wmat,
        gate_material=gmat,
        vibration_amplitude_m=amp,
        vibration_frequency_Hz=freq,
    )


def _numerics(t: _Tab) -> NumericsConfig:
    _exclusive(t, "dt_s", "dt_fraction")
    dt = t.float("dt_s", None, gt=0.0)
    frac = t.float("dt_fraction", None if dt is not None else 0.05, gt=0.0, le=1.0)
    return NumericsConfig(
        dt_s=dt,
        dt_fraction=frac,
        precision=t.str("precision", "float32", choices=("float32", "float64")),
        skin_fraction=t.float("skin_fraction", 0.4, gt=0.0, le=1.0),
        max_overlap_error=t.float("max_overlap_error", 0.4, gt=0.0, le=2.0),
        device=t.str("device", "auto", pattern=r"auto|cpu|cuda(:\d+)?", allowed='"auto" | "cpu" | "cuda" | "cuda:N"'),
        cpu_threads=t.int("cpu_threads", 1, ge=0),
        graph_block=t.int("graph_block", 0, ge=0),
        sync_every=t.int("sync_every", 0, ge=0),
        force_pass=t.str("force_pass", "auto", choices=("auto", "scatter", "lanes", "gather", "pairs", "records",
                                                        "full")),
    )


def _run(t: _Tab) -> RunConfig:
    _exclusive(t, "settle_ke_J", "settle_ke_ratio")
    ke = t.float("settle_ke_J", None, gt=0.0)
    r = RunConfig(
        settle_ke_ratio=t.float("settle_ke_ratio", None if ke is not None else 1e-4, gt=0.0),
        settle_ke_J=ke,
        settle_max_s=t.float("settle_max_s", 2.0, gt=0.0),
        discharge_max_s=t.float("discharge_max_s", 10.0, gt=0.0),
        clog_timeout_s=t.float("clog_timeout_s", 1.0, gt=0.0),
        drained_rate_fraction=t.float("drained_rate_fraction", 0.01, ge=0.0, lt=1.0),
        reinject=t.bool("reinject", False),
        steady_skip_start_s=t.float("steady_skip_start_s", 0.25, ge=0.0),
        steady_end_mass_fraction=t.float("steady_end_mass_fraction", 0.3, ge=0.0, lt=1.0),
        steady_batches=t.int("steady_batches", 10, ge=2),
        steady_min_events=t.int("steady_min_events", 50, ge=1),
    )
    if r.steady_skip_start_s >= r.discharge_max_s:
        raise t.err(
            "steady_skip_start_s",
            f"leaves no steady window before discharge_max_s = {r.discharge_max_s:g}",
            "steady_skip_start_s < run.discharge_max_s",
        )
    if r.steady_min_events < r.steady_batches:
        raise t.err(
            "steady_min_events",
            f"fewer than steady_batches = {r.steady_batches}",
            "steady_min_events >= steady_batches",
        )
    return r


def _recorder(raw: Any, path: str, source: str, dim: int, cls: type) -> RecorderConfig | None:
    if isinstance(raw, bool):
        return cls() if raw else None
    if not isinstance(raw, dict):
        raise ConfigError(
            "must be a boolean or a table",
            source=source,
            key=path,
            value=raw,
            allowed=f"true | false | a [{path}] table",
        )
    t = _Tab(raw, path, source)
    streams = t._get("streams", list(STREAMS), "a non-empty list from " + ", ".join(f'"{s}"' for s in STREAMS))
    al = "a non-empty list, without repeats, from " + ", ".join(f'"{s}"' for s in STREAMS)
    if (
        not isinstance(streams, list)
        or not streams
        or len(set(map(str, streams))) != len(streams)
        or any(not isinstance(s, str) or s not in STREAMS for s in streams)
    ):
        raise t.err("streams", "not an allowed list of streams", al, value=streams)
    _exclusive(t, "every_steps", "every_s")
    every_steps = t.int("every_steps", None, ge=1)
    every_s = t.float("every_s", None if every_steps is not None else 0.01, gt=0.0)
    t0 = t.float("t_start_s", 0.0, ge=0.0)
    t1 = t.float("t_end_s", None, ge=t0)
    fmin = t.float("contact_min_force_N", 0.0, ge=0.0)
    top = t.float("contact_top_fraction", 1.0, gt=0.0, le=1.0)
    lo = t.float_list("roi_lo_m", None, length=dim)
    hi = t.float_list("roi_hi_m", None, length=dim)
    if (lo is None) != (hi is None):
        k = "roi_hi_m" if lo is not None else "roi_lo_m"
        raise ConfigError(
            "missing: roi_lo_m and roi_hi_m go together",
            source=source,
            key=f"{path}.{k}",
            allowed="both roi_lo_m and roi_hi_m, or neither",
        )
    if lo is not None and not all(b > a for a, b in zip(lo, hi, strict=True)):
        raise t.err("roi_hi_m", f"must exceed roi_lo_m = {list(lo)!r} on every axis", "roi_hi_m > roi_lo_m")
    path_v = t.str("path", None)
    common = dict(
        streams=tuple(streams),
        every_steps=every_steps,
        every_s=every_s,
        t_start_s=t0,
        t_end_s=t1,
        contact_min_force_N=fmin,
        contact_top_fraction=top,
        roi_lo_m=lo,
        roi_hi_m=hi,
        path=path_v,
    )
    if cls is McapConfig:
        return McapConfig(
            **common,
            compression=t.str("compression", "zstd", choices=("zstd", "lz4", "none")),
            chunk_size_bytes=t.int("chunk_size_bytes", 1 << 20, ge=1024, le=1 << 30),
            foxglove=t.bool("foxglove", False),
        )
    spawn = t.bool("spawn", False)
    url = r"rerun(\+https?)?://[^/:\s]+:[0-9]{1,5}(/.*)?"
    connect = t.str("connect", None, pattern=url, allowed="a rerun gRPC URL like rerun+http://127.0.0.1:9876/proxy")
    if spawn and connect is not None:
        raise t.err("connect", "spawn and connect are exclusive", "connect without spawn = true")
    port = t.int("viewer_port", 9876, ge=1, le=65535)
    return RerunConfig(**common, spawn=spawn, connect=connect, viewer_port=port)


def _output(t: _Tab, scene: SceneConfig) -> OutputConfig:
    return OutputConfig(
        dir=t.str("dir", f"runs/{scene.name}"),
        progress=t.bool("progress", True),
        quiet=t.bool("quiet", False),
        series_every_s=t.float("series_every_s", 0.01, gt=0.0),
        energy_books=t.bool("energy_books", True),
        mcap=_recorder(t.data.get("mcap", False), t.key("mcap"), t.source, scene.dim, McapConfig),
        rerun=_recorder(t.data.get("rerun", False), t.key("rerun"), t.source, scene.dim, RerunConfig),
    )


def _required_table(top: _Tab, name: str) -> _Tab:
    if name not in top.data:
        raise ConfigError("missing required table", source=top.source, key=name, allowed=f"a [{name}] table")
    return _Tab(top.data[name], name, top.source)


def config_from_dict(data: Mapping[str, Any], *, source: str = "<dict>", overrides: Sequence[str] = ()) -> Config:
    """Validate raw TOML-like tables (after applying ``overrides``) into a :class:`Config`."""
    raw = apply_overrides(data, overrides, source=source) if overrides else copy.deepcopy(dict(data))
    top = _Tab(raw, "", source)
    scene = _scene(_required_table(top, "scene"))
    particles_t = _required_table(top, "particles")
    particles = _particles(particles_t, scene.dim)
    mat_t = _required_table(top, "material")
    friction = mat_t.float("friction", ge=0.0)
    contact = _contact(_required_table(top, "contact"), friction, scene.dim)
    named: dict[str, WallMaterial] = {}
    walls_t = _Tab(mat_t.data.get("walls", {}), "material.walls", source)
    for name, sub in walls_t.data.items():
        if name == "wall" or not re.fullmatch(r"[A-Za-z0-9_\-]+", name):
            raise ConfigError(
                "invalid wall material name",
                source=source,
                key=f"material.walls.{name}",
                allowed='names of letters, digits, _ -, other than "wall" (that is [contact.wall])',
            )
        named[name] = _wall_material(_Tab(sub, f"material.walls.{name}", source), contact.wall)
    material = MaterialConfig(friction=friction, walls=named)
    mats = [contact.wall, *named.values()]
    if (contact.rolling_friction > 0 or any(m.rolling_friction > 0 for m in mats)) and not (
        friction > 0 or any(m.friction > 0 for m in mats)
    ):
        raise ConfigError(
            "rolling resistance needs Coulomb friction (no spin is integrated without it)",
            source=source,
            key="contact.rolling_friction",
            value=contact.rolling_friction,
            allowed="material.friction > 0 (or a wall friction > 0), or rolling_friction = 0",
        )
    geom_t = _required_table(top, "geometry")
    geometry = _geometry(geom_t, scene.dim, particles, {"wall": contact.wall, **named})
    if particles.count is not None and geometry.fill_height_m is not None:
        raise ConfigError(
            f"given together with particles.count = {particles.count!r}",
            source=source,
            key="geometry.fill_height_m",
            value=geometry.fill_height_m,
            allowed="exactly one of particles.count | geometry.fill_height_m",
        )
    if particles.count is None and geometry.fill_height_m is None:
        raise ConfigError(
            "missing: give particles.count or geometry.fill_height_m",
            source=source,
            key="particles.count",
            allowed="exactly one of particles.count | geometry.fill_height_m",
        )
    numerics = _numerics(_Tab(raw.get("numerics", {}), "numerics", source))
    run = _run(_Tab(raw.get("run", {}), "run", source))
    output = _output(_Tab(raw.get("output", {}), "output", source), scene)
    cfg = Config(scene, particles, material, contact, geometry, numerics, run, output, source=source)
    if numerics.dt_s is not None and numerics.dt_s > cfg.critical_dt_s:
        why = (
            f"m_min = {cfg.mass_min_kg:.4g} kg, k_max = {cfg.k_max_N_m:.4g} N/m"
            if cfg.k_max_N_m is not None
            else "Hertz: min(Rayleigh time, 2/omega_max at contact.impact_speed_max_m_s)"
        )
        raise ConfigError(
            f"above the critical time step 2/omega_max = {cfg.critical_dt_s:.4g} s ({why})",
            source=source,
            key="numerics.dt_s",
            value=numerics.dt_s,
            allowed=f"0 < dt_s <= {cfg.critical_dt_s:.4g}, or numerics.dt_fraction",
        )
    if cfg.particle_count < 1:  # pragma: no cover - guarded by count >= 1 and max(1, ...)
        raise ConfigError("no particles", source=source, key="particles.count")
    return cfg


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> Config:
    """Read a TOML scene file, apply ``--set``-style ``overrides``, validate, return the Config."""
    source = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as e:
        raise ConfigError(f"cannot read the file: {e.strerror or e}", source=source) from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"not UTF-8 text: {e}", source=source) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"not valid TOML: {e}", source=source) from None
    return config_from_dict(data, source=source, overrides=overrides)


def default_config_path() -> Path:
    """``configs/hopper2d_seed.toml`` of the source tree (the default scene of ``warpdem run``)."""
    return Path(__file__).resolve().parent.parent / "configs" / "hopper2d_seed.toml"


# ---------------------------------------------------------------------------------------------
# overrides
# ---------------------------------------------------------------------------------------------


def parse_override(text: str) -> tuple[str, Any]:
    """``"numerics.dt_s=1e-5"`` -> ``("numerics.dt_s", 1e-05)``. The value is parsed as a TOML
    literal (number, bool, string in quotes, list, inline table); otherwise kept as a bare string."""
    if "=" not in text:
        raise ConfigError(
            "an override must look like key.path=value",
            source="--set",
            value=text,
            allowed="key.path=value, e.g. numerics.dt_s=1e-5",
        )
    key, _, val = text.partition("=")
    key, val = key.strip(), val.strip()
    if not key or not all(re.fullmatch(r"[A-Za-z0-9_\-]+", p) for p in key.split(".")):
        raise ConfigError(
            "invalid key path", source="--set", key=key, value=text, allowed="dotted names, e.g. geometry.aperture_m"
        )
    try:
        value = tomllib.loads(f"v = {val}")["v"]
    except tomllib.TOMLDecodeError:
        value = val
    return key, value


def _check_override_path(key: str, value: Any, text: str, source: str) -> None:
    where = f"--set on {source}"
    parts = key.split(".")
    table = ""
    for i, p in enumerate(parts):
        keys = _schema_table(table)
        if keys is None:
            raise ConfigError(
                f"override {text!r}: {table} is not a table",
                source=where,
                key=key,
                allowed=f"a value of {table}, not a sub-key",
            )
        if "*" not in keys and p not in keys:
            where = f"[{table}]" if table else "the top level"
            raise ConfigError(
                f"override {text!r}: unknown key", source=where, key=key, allowed=f"keys in {where}: " + ", ".join(keys)
            )
        table = f"{table}.{p}" if table else p
        if i < len(parts) - 1 and not _schema_is_table(table):
            raise ConfigError(
                f"override {text!r}: {table} is a value, not a table", source=where, key=key, allowed=f"{table}=value"
            )
    if _schema_is_table(key) and not isinstance(value, dict) and not (key in _BOOL_TABLES and isinstance(value, bool)):
        raise ConfigError(
            f"override {text!r}: {key} is a table",
            source=where,
            key=key,
            value=value,
            allowed=f"{key}.KEY=value, or an inline table {key}={{...}}",
        )


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str], *, source: str = "<config>") -> dict:
    """Return a deep copy of ``data`` with the ``key.path=value`` overrides applied (see module doc)."""
    out = copy.deepcopy(dict(data))
    parsed = [(text, *parse_override(text)) for text in overrides]
    set_keys = [k for _, k, _ in parsed]
    for text, key, value in parsed:
        _check_override_path(key, value, text, source)
        # an override of one member of an exclusive pair drops the other (unless also overridden)
        for a, b in _EXCLUSIVE:
            for mine, other in ((a, b), (b, a)):
                if (key == mine or key.startswith(mine + ".")) and not any(
                    s == other or s.startswith(other + ".") for s in set_keys
                ):
                    _delete(out, other)
        parts = key.split(".")
        node: dict = out
        path = ""
        for p in parts[:-1]:
            path = f"{path}.{p}" if path else p
            nxt = node.get(p)
            if nxt is None or (isinstance(nxt, bool) and path in _BOOL_TABLES):
                nxt = node[p] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(
                    f"override {text!r}: {path} is not a table in {source}", source="--set", key=key, value=nxt
                )
            node = nxt
        node[parts[-1]] = value
    return out


def _delete(data: dict, key: str) -> None:
    parts = key.split(".")
    node: Any = data
    for p in parts[:-1]:
        node = node.get(p) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            return
    node.pop(parts[-1], None)


# ---------------------------------------------------------------------------------------------
# back to plain tables / TOML
# ---------------------------------------------------------------------------------------------


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def _dc_dict(obj: Any, skip: Iterable[str] = ()) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fields(obj):
        if f.name in skip:
            continue
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = _dc_dict(v) if is_dataclass(v) else _plain(v)
    return out


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The resolved config (every default filled in) as plain TOML-able tables; validating it
    again (``config_from_dict``) gives an equal Config. ``cfg.derived()`` has the derived values."""
    p = cfg.particles
    particles: dict[str, Any] = {"density_kg_m3": p.density_kg_m3}
    if p.count is not None:
        particles["count"] = p.count
    if p.thickness_m is not None:
        particles["thickness_m"] = p.thickness_m
    s = p.size
    if s.kind == "monodisperse":
        particles["diameter_m"] = s.d_min_m
    elif s.kind == "discrete":
        particles["distribution"] = {
            "kind": "discrete",
            "diameters_m": list(s.diameters_m),
            "fractions": list(s.fractions),
            "basis": s.basis,
        }
    else:
        dist = {"kind": s.kind, "d_min_m": s.d_min_m, "d_max_m": s.d_max_m}
        if s.kind == "lognormal":
            dist |= {"median_m": s.median_m, "sigma": s.sigma}
        particles["distribution"] = dist
    material: dict[str, Any] = {"friction": cfg.material.friction}
    if cfg.material.walls:
        material["walls"] = {k: _dc_dict(v) for k, v in cfg.material.walls.items()}
    output = _dc_dict(cfg.output, skip=("mcap", "rerun"))
    output["mcap"] = _dc_dict(cfg.output.mcap) if cfg.output.mcap is not None else False
    output["rerun"] = _dc_dict(cfg.output.rerun) if cfg.output.rerun is not None else False
    return {
        "scene": _dc_dict(cfg.scene),
        "particles": particles,
        "material": material,
        "contact": _dc_dict(cfg.contact),
        "geometry": _dc_dict(cfg.geometry),
        "numerics": _dc_dict(cfg.numerics),
        "run": _dc_dict(cfg.run),
        "output": output,
    }


_BARE = re.compile(r"[A-Za-z0-9_\-]+")


def _toml_key(k: str) -> str:
    return k if _BARE.fullmatch(k) else json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v == math.inf:  # a rigid wall material's youngs_modulus_Pa (TOML has inf)
            return "inf"
        if not math.isfinite(v):
            raise ValueError(f"cannot write a non-finite float {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(lines: list[str], path: str, table: Mapping[str, Any]) -> None:
    scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
    subs = {k: v for k, v in table.items() if isinstance(v, dict)}
    if path:
        lines.append(f"[{path}]")
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars.items()]
    if path:
        lines.append("")
    for k, v in subs.items():
        _toml_table(lines, f"{path}.{_toml_key(k)}" if path else _toml_key(k), v)


def config_to_toml(cfg: Config) -> str:
    """The resolved config as TOML text (for the run directory); loads back to an equal Config."""
    lines = [f"# resolved warpdem config (from {cfg.source})", ""]
    _toml_table(lines, "", config_to_dict(cfg))
    return "\n".join(lines).rstrip() + "\n"
