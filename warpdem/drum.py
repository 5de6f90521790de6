"""A rotating-drum scene from a TOML file: spheres tumbling in a horizontal 3D drum (axis y) that
turns at a prescribed angular velocity, with turning end caps or periodic along the axis.

Validated once like the hopper scenes (:mod:`warpdem.config`): unknown keys, wrong types, missing
values and out-of-range numbers raise :class:`~warpdem.config.ConfigError` naming the file, the key
path, the value and what is allowed. SI units in the key names. Schema (defaults in brackets)::

    [scene]      name ["drum3d"], seed [0], gravity_m_s2 [9.81] (along -z)
    [particles]  count (int >= 1), density_kg_m3, d_min_m, d_max_m (uniform in d, by number)
    [contact]    kn_N_m, kt_N_m [= kn_N_m], damping_ratio [0.0] (normal viscous zeta),
                 tangential_damping_ratio [0.0], friction [0.5], rolling_friction [0.0],
                 rolling_model ["constant" | "epsd"]; the drum's material is the same
    [drum]       radius_m, length_m, omega_rad_s (about +y; > 0 turns the bottom towards -x),
                 end_caps [true: planes at y = 0 and y = length_m turning with the drum;
                 false: periodic along y]
    [numerics]   dt_fraction [0.2, of the critical step], precision ["float64" | "float32"]
    [run]        duration_s, sample_every_s [0.05]

:func:`build_drum` gives the engine's Scene and the initial positions (lowest lattice sites inside
the drum, jittered, no overlap); :func:`run_drum` runs it and returns the energy books per sample
(docs/contact-models.md, "Rotating walls and drums").
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.config import ConfigError, _Tab

__all__ = ["DrumConfig", "load_drum", "drum_from_dict", "build_drum", "run_drum"]

_KEYS = {
    "": ("scene", "particles", "contact", "drum", "numerics", "run"),
    "scene": ("name", "seed", "gravity_m_s2"),
    "particles": ("count", "density_kg_m3", "d_min_m", "d_max_m"),
    "contact": ("kn_N_m", "kt_N_m", "damping_ratio", "tangential_damping_ratio", "friction", "rolling_friction",
                "rolling_model"),
    "drum": ("radius_m", "length_m", "omega_rad_s", "end_caps"),
    "numerics": ("dt_fraction", "precision"),
    "run": ("duration_s", "sample_every_s"),
}


@dataclass(frozen=True)
class DrumConfig:
    """A validated drum scene (fields as in the module docstring's schema, SI units)."""

    name: str
    seed: int
    gravity_m_s2: float
    count: int
    density_kg_m3: float
    d_min_m: float
    d_max_m: float
    kn_N_m: float
    kt_N_m: float
    damping_ratio: float
    tangential_damping_ratio: float
    friction: float
    rolling_friction: float
    rolling_model: str
    radius_m: float
    length_m: float
    omega_rad_s: float
    end_caps: bool
    dt_fraction: float
    precision: str
    duration_s: float
    sample_every_s: float
    source: str = "<dict>"


def _table(top: _Tab, name: str, required: bool = True) -> _Tab:
    if name not in top.data:
        if required:
            raise ConfigError("missing required table", source=top.source, key=name, allowed=f"a table [{name}]")
        return _Tab({}, name, top.source, allowed=_KEYS[name])
    return _Tab(top.data[name], name, top.source, allowed=_KEYS[name])


def drum_from_dict(data: dict[str, Any], *, source: str = "<dict>") -> DrumConfig:
    """Validate a drum scene given as parsed TOML tables."""
    top = _Tab(data, "", source, allowed=_KEYS[""])
    sc, pa, co = _table(top, "scene", False), _table(top, "particles"), _table(top, "contact")
    dr, nu, ru = _table(top, "drum"), _table(top, "numerics", False), _table(top, "run")
    d_min = pa.float("d_min_m", gt=0.0)
    d_max = pa.float("d_max_m", gt=0.0)
    if d_max < d_min:
        raise pa.err("d_max_m", f"smaller than particles.d_min_m = {d_min!r}", f"a number >= {d_min:g}")
    kn = co.float("kn_N_m", gt=0.0)
    radius = dr.float("radius_m", gt=0.0)
    if radius <= 2.0 * d_max:
        raise dr.err("radius_m", "too small for the particles", f"a number > 2 particles.d_max_m = {2 * d_max:g}")
    length = dr.float("length_m", gt=0.0)
    end_caps = dr.bool("end_caps", True)
    if not end_caps and length <= 2.0 * (2.0 * d_max + 0.5 * d_min):
        raise dr.err("length_m", "too short for a periodic axis (twice the neighbour reach)",
                     f"a number > {2.0 * (2.0 * d_max + 0.5 * d_min):g} with end_caps = false")
    cfg = DrumConfig(
        name=sc.str("name", "drum3d"),
        seed=sc.int("seed", 0, ge=0),
        gravity_m_s2=sc.float("gravity_m_s2", 9.81, ge=0.0),
        count=pa.int("count", ge=1),
        density_kg_m3=pa.float("density_kg_m3", gt=0.0),
        d_min_m=d_min,
        d_max_m=d_max,
        kn_N_m=kn,
        kt_N_m=co.float("kt_N_m", kn, gt=0.0),
        damping_ratio=co.float("damping_ratio", 0.0, ge=0.0, lt=1.0),
        tangential_damping_ratio=co.float("tangential_damping_ratio", 0.0, ge=0.0, lt=1.0),
        friction=co.float("friction", 0.5, ge=0.0),
        rolling_friction=co.float("rolling_friction", 0.0, ge=0.0),
        rolling_model=co.str("rolling_model", "constant", choices=("constant", "epsd")),
        radius_m=radius,
        length_m=length,
        omega_rad_s=dr.float("omega_rad_s"),
        end_caps=end_caps,
        dt_fraction=nu.float("dt_fraction", 0.2, gt=0.0, le=1.0),
        precision=nu.str("precision", "float64", choices=("float64", "float32")),
        duration_s=ru.float("duration_s", gt=0.0),
        sample_every_s=ru.float("sample_every_s", 0.05, gt=0.0),
        source=source,
    )
    if cfg.rolling_friction > 0 and cfg.friction == 0:
        raise co.err("rolling_friction", "needs contact.friction > 0 (no spin is integrated without friction)",
                     "0 with friction = 0")
    sites = _sites(cfg)
    if sites.shape[0] < cfg.count:
        raise pa.err("count", f"more particles than the {sites.shape[0]} lattice sites in the drum",
                     f"an integer <= {sites.shape[0]} for this drum")
    return cfg


def load_drum(path: str | Path) -> DrumConfig:
    """Read and validate a drum scene file (configs/drum3d.toml)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"not valid TOML: {e}", source=str(p), key="<file>", allowed="a TOML file") from e
    return drum_from_dict(data, source=str(p))


def _sites(cfg: DrumConfig) -> np.ndarray:
    """Lattice sites (pitch 1.02 d_max) inside the drum, lowest first."""
    rmax = 0.5 * cfg.d_max_m
    pitch = 2.04 * rmax
    reach = cfg.radius_m - rmax * 1.05
    xs = np.arange(-reach, reach + 1e-12, pitch)
    ys = rmax + pitch * np.arange(int(math.floor((cfg.length_m - 2 * rmax) / pitch)) + 1)
    gx, gy, gz = np.meshgrid(xs, ys, xs, indexing="ij")
    s = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], 1)
    s = s[np.hypot(s[:, 0], s[:, 2]) <= reach]
    return s[np.argsort(s[:, 2], kind="stable")]


def build_drum(cfg: DrumConfig):
    """The engine Scene of ``cfg`` and the initial positions [m], shape (count, 3)."""
    from warpdem.engine import LinearContact, Scene
    from warpdem.walls import Cylinder, Domain, Plane, Rotation

    rng = np.random.default_rng(cfg.seed)
    x = _sites(cfg)[: cfg.count]
    d = rng.uniform(cfg.d_min_m, cfg.d_max_m, cfg.count)
    jitter = 0.5 * (1.02 * cfg.d_max_m - cfg.d_max_m)
    x = x + rng.uniform(-jitter, jitter, x.shape)
    rot = Rotation(cfg.omega_rad_s, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    walls = [Cylinder((0.0, 0.0, 0.0), cfg.radius_m, (0.0, 1.0, 0.0), rotation=rot, name="drum")]
    pad = 2.0 * cfg.d_max_m
    if cfg.end_caps:
        walls += [Plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), rotation=rot, name="cap0"),
                  Plane((0.0, cfg.length_m, 0.0), (0.0, -1.0, 0.0), rotation=rot, name="cap1")]
        lo_y, hi_y = -pad, cfg.length_m + pad
    else:
        lo_y, hi_y = 0.0, cfg.length_m
    big = cfg.radius_m + pad
    dom = Domain(np.array([-big, lo_y, -big]), np.array([big, hi_y, big]), (False, not cfg.end_caps, False))
    contact = LinearContact(kn=cfg.kn_N_m, kt=cfg.kt_N_m, damping_ratio=cfg.damping_ratio,
                            tangential_damping_ratio=cfg.tangential_damping_ratio, friction=cfg.friction,
                            rolling_friction=cfg.rolling_friction)
    scene = Scene(dim=3, radius=0.5 * d, density=cfg.density_kg_m3, contact=contact, walls=tuple(walls),
                  domain=dom, gravity=np.array([0.0, 0.0, -cfg.gravity_m_s2]), rolling_model=cfg.rolling_model)
    return scene, x


def run_drum(cfg: DrumConfig, *, device: str = "cpu", duration_s: float | None = None) -> list[dict[str, float]]:
    """Run the drum for ``duration_s`` [s] (default ``cfg.duration_s``); the diagnostics
    (``Simulation.diagnostics``: energies, ``wall_work_J``, ``energy_total_J``) at t = 0 and every
    ``sample_every_s``."""
    from warpdem.engine import Simulation

    scene, x = build_drum(cfg)
    sim = Simulation(scene, x, device=device, precision=cfg.precision, dt_fraction=cfg.dt_fraction)
    t_end = cfg.duration_s if duration_s is None else float(duration_s)
    out = [sim.diagnostics()]
    k = 1
    while sim.time < t_end - 1e-12:
        sim.run_until(min(k * cfg.sample_every_s, t_end), store=True)
        out.append(sim.diagnostics())
        k += 1
    return out


# ---------------------------------------------------------------------------------------------
# `warpdem run DRUM.toml`: a run directory with results.json and series.csv
# ---------------------------------------------------------------------------------------------

#: dynamic angle of repose: surface bins across the drum, inner fraction of the diameter used
_SURFACE_SPAN = 0.7


def surface_angle_deg(x: np.ndarray, r: np.ndarray, drum_radius_m: float) -> float:
    """Dynamic angle of repose [deg] of the bed's free surface, from positions ``x`` (n, 3) [m]
    and radii ``r`` (n,) [m] in a drum about +y through the origin (gravity along -z).

    The free surface is the top of the bed in bins of width 2 r_max across x (the drum's width),
    over the central ``_SURFACE_SPAN`` of the diameter (the wall bends the surface near the
    drum); a least-squares line z(x) through the bins' highest grain tops gives the angle,
    ``atan(-slope)``: positive when the surface rises towards -x (the side a positive omega about
    +y lifts the bed on). NaN if fewer than 3 bins hold grains."""
    rmax = float(r.max())
    half = 0.5 * _SURFACE_SPAN * 2.0 * drum_radius_m
    edges = np.arange(-half, half + 1e-12, 2.0 * rmax)
    xs, zs = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (x[:, 0] >= a) & (x[:, 0] < b)
        if m.any():
            top = x[m, 2] + r[m]
            xs.append(0.5 * (a + b))
            zs.append(float(top.max()))
    if len(xs) < 3:
        return float("nan")
    slope = np.polyfit(np.asarray(xs), np.asarray(zs), 1)[0]
    return float(np.degrees(np.arctan(-slope)))


def _apply_drum_overrides(data: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    """``--set table.key=value`` on the raw tables (validation follows in :func:`drum_from_dict`)."""
    from warpdem.config import parse_override

    for text in overrides:
        key, value = parse_override(text)
        parts = key.split(".")
        if len(parts) != 2 or parts[0] not in _KEYS[""]:
            raise ConfigError(f"override {text!r}: not a drum key", source="--set", key=key,
                              allowed="table.key with table in " + ", ".join(_KEYS[""]))
        data.setdefault(parts[0], {})[parts[1]] = value
    return data


def run_drum_cli(path: str | Path, overrides: list[str], *, device: str | None, out: str | None,
                 quiet: bool) -> int:
    """``warpdem run DRUM.toml``: validate, run, write ``OUT/results.json`` (energy balance with
    the drum's work, dynamic angle of repose with its standard error over the second half of
    the run) and ``OUT/series.csv`` (one row per sample). Exit status 0 (done), 2 (bad input)."""
    import csv
    import json
    import sys
    import time

    from warpdem.engine import Simulation

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
        cfg = drum_from_dict(_apply_drum_overrides(data, list(overrides), str(p)), source=str(p))
    except tomllib.TOMLDecodeError as e:
        print(f"warpdem run: {p}: not valid TOML: {e}", file=sys.stderr)
        return 2
    except ConfigError as e:
        print(f"warpdem run: {e}", file=sys.stderr)
        return 2
    dev = device or "cpu"
    out_dir = Path(out or f"runs/{cfg.name}")
    out_dir.mkdir(parents=True, exist_ok=True)
    scene, x0 = build_drum(cfg)
    t0 = time.perf_counter()
    sim = Simulation(scene, x0, device=dev, precision=cfg.precision, dt_fraction=cfg.dt_fraction,
                     state_dir=out_dir)
    rows = []
    k = 0
    while True:
        d = sim.diagnostics()
        rows.append({"t_s": sim.time, "angle_deg": surface_angle_deg(sim.positions(), sim.radii(), cfg.radius_m),
                     **{key: d[key] for key in ("kinetic_energy_J", "rotational_energy_J", "gravity_energy_J",
                                                "elastic_energy_J", "damping_dissipated_J", "friction_dissipated_J",
                                                "wall_work_J", "energy_total_J") if key in d}})
        if not quiet:
            print(f"\rdrum: t = {sim.time:.3f} / {cfg.duration_s:g} s, angle {rows[-1]['angle_deg']:.1f} deg",
                  end="", file=sys.stderr)
        if sim.time >= cfg.duration_s - 1e-12:
            break
        k += 1
        sim.run_until(min(k * cfg.sample_every_s, cfg.duration_s), store=True)
    wall = time.perf_counter() - t0
    if not quiet:
        print(file=sys.stderr)
    second = [r["angle_deg"] for r in rows if r["t_s"] >= 0.5 * cfg.duration_s and math.isfinite(r["angle_deg"])]
    mean = float(np.mean(second)) if second else float("nan")
    se = float(np.std(second, ddof=1) / math.sqrt(len(second))) if len(second) > 1 else float("nan")
    e0, e1 = rows[0]["energy_total_J"], rows[-1]["energy_total_J"]
    diss = rows[-1]["damping_dissipated_J"] + rows[-1]["friction_dissipated_J"]
    res = {
        "scene": cfg.name, "source": str(p), "device": dev, "particles": int(sim.n), "steps": int(sim.step_count),
        "dt_s": float(sim.dt), "wall_s": wall, "t_end_s": float(sim.time), "omega_rad_s": cfg.omega_rad_s,
        "repose_angle_deg": mean, "repose_angle_stderr_deg": se, "repose_angle_samples": len(second),
        "repose_angle_note": "free-surface slope over the central 70 % of the diameter, samples in the "
                             "second half of the run; stderr assumes independent samples",
        "energy": {"total_initial_J": e0, "total_final_J": e1, "residual_J": e1 - e0, "dissipated_J": diss,
                   "wall_work_J": rows[-1].get("wall_work_J", 0.0),
                   "residual_relative": (e1 - e0) / diss if diss > 0 else None},
        "units": "SI; angles in degrees",
    }
    (out_dir / "results.json").write_text(json.dumps(res, indent=2))
    with open(out_dir / "series.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    if not quiet:
        print(f"{cfg.name}: {sim.n} spheres, {sim.step_count} steps in {wall:.1f} s on {dev}; dynamic angle of "
              f"repose {mean:.1f} +- {se:.1f} deg (omega {cfg.omega_rad_s:g} rad/s); energy residual "
              f"{res['energy']['residual_relative']:.2g} of the dissipated {diss:.3g} J, drum work "
              f"{res['energy']['wall_work_J']:.3g} J\n  results in {out_dir / 'results.json'}")
    return 0
