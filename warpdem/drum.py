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
    [numerics]   dt_fraction [0.2, of the critical step], precision ["float64" | "float32"],
                 device ["auto": cuda:0 where there is a GPU, else cpu | "cpu" | "cuda" | "cuda:N"],
                 cpu_threads [1; 0: one per core]
    [run]        duration_s, sample_every_s [0.05]

``warpdem run DRUM.toml`` (:func:`run_drum_cli`) writes the run directory: ``config.toml`` (the resolved
scene, loads back), ``results.json`` (status, the dynamic angle of repose with its standard error, the
energy books), ``series.csv`` (a row per sample) and ``drum.png``; all of them also when the run is
interrupted (SIGINT/SIGTERM: the samples so far) or fails.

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
    "numerics": ("dt_fraction", "precision", "device", "cpu_threads"),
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
    device: str = "auto"
    cpu_threads: int = 1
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
        device=nu.str("device", "auto", pattern=r"auto|cpu|cuda(:\d+)?", allowed='"auto" | "cpu" | "cuda" | "cuda:N"'),
        cpu_threads=nu.int("cpu_threads", 1, ge=0),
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


def drum_to_toml(cfg: DrumConfig) -> str:
    """The resolved drum scene as TOML text (the run directory's ``config.toml``); loads back to an equal
    DrumConfig (:func:`load_drum`), but for ``source``."""
    from warpdem.config import _toml_table

    tables = {t: {k: getattr(cfg, k) for k in keys} for t, keys in _KEYS.items() if t}  # (a key is its field's name)
    lines = [f"# resolved warpdem drum scene (from {cfg.source})", ""]
    _toml_table(lines, "", tables)
    return "\n".join(lines).rstrip() + "\n"


def angle_stats(angles_deg: np.ndarray) -> dict[str, float]:
    """Mean of a series of angle samples [deg] and its standard error, corrected for the samples'
    correlation: the series is taken as AR(1) with the lag-1 autocorrelation rho estimated from it, so
    the effective sample count is n (1 - rho) / (1 + rho) (rho < 0 taken as 0, rho capped at 0.95:
    fewer than ~20 samples estimate rho poorly). Keys: ``mean``, ``stderr``, ``n``, ``rho``, ``n_eff``
    (NaN where n < 2)."""
    a = np.asarray(angles_deg, dtype=float)
    a = a[np.isfinite(a)]
    n = int(a.size)
    nan = float("nan")
    if n < 2:
        return {"mean": float(a.mean()) if n else nan, "stderr": nan, "n": n, "rho": nan, "n_eff": nan}
    dev = a - a.mean()
    var = float(np.dot(dev, dev))
    rho = float(np.dot(dev[1:], dev[:-1]) / var) if var > 0 and n > 2 else 0.0
    rho = min(max(rho, 0.0), 0.95)
    n_eff = n * (1.0 - rho) / (1.0 + rho)
    se = float(np.std(a, ddof=1) / math.sqrt(n_eff))
    return {"mean": float(a.mean()), "stderr": se, "n": n, "rho": rho, "n_eff": n_eff}


def _plot_drum(rows: list[dict[str, float]], stats: dict[str, float], t_from_s: float, omega: float,
               path: Path) -> None:
    """``drum.png``: the dynamic angle of repose against time, its mean and standard error over the window the
    results take (from ``t_from_s``), and the energy books (kinetic energy, energy dissipated, the drum's work
    and the balance's residual) against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t_s"] for r in rows])
    ang = np.array([r["angle_deg"] for r in rows])
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True)
    ax.plot(t, ang, "o-", ms=3, label="free-surface slope")
    if math.isfinite(stats["mean"]):
        m, se = stats["mean"], stats["stderr"]
        ax.axvspan(t_from_s, t[-1], color="0.92", zorder=0, label="averaging window")
        ax.axhline(m, color="r", ls="--", label=f"mean {m:.1f} ± {se:.1f} deg")
        if math.isfinite(se):
            ax.axhspan(m - se, m + se, color="r", alpha=0.15, lw=0)
    ax.set_ylabel("dynamic angle of repose [deg]")
    ax.set_title(f"rotating drum, omega = {omega:g} rad/s")
    ax.legend(loc="best", fontsize=8)
    e0 = rows[0].get("energy_total_J", float("nan"))
    for key, label in (("kinetic_energy_J", "kinetic"), ("dissipated_J", "dissipated (damping + friction)"),
                       ("wall_work_J", "work done by the drum")):
        y = np.array([r.get(key, float("nan")) for r in rows])
        if np.isfinite(y).any():
            bx.plot(t, y, label=label)
    res = np.array([r.get("energy_total_J", float("nan")) for r in rows]) - e0
    if np.isfinite(res).any():
        bx.plot(t, res, "k:", label="balance residual")
    bx.set_xlabel("time [s]")
    bx.set_ylabel("energy [J]")
    bx.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: the energy keys of a drum sample (Simulation.diagnostics), in series.csv
_ENERGY_KEYS = ("kinetic_energy_J", "rotational_energy_J", "gravity_energy_J", "elastic_energy_J",
                "damping_dissipated_J", "friction_dissipated_J", "wall_work_J", "energy_total_J")


def run_drum_cli(path: str | Path, overrides: list[str], *, device: str | None, out: str | None,
                 quiet: bool) -> int:
    """``warpdem run DRUM.toml``: validate, run, and write the run directory: ``config.toml`` (the resolved
    scene), ``results.json`` (status; the dynamic angle of repose over the second half of the run with its
    correlation-corrected standard error, :func:`angle_stats`; the energy balance with the drum's work),
    ``series.csv`` (one row per sample) and ``drum.png`` (:func:`_plot_drum`). SIGINT or SIGTERM ends the run
    at the next sample, and an error in the run ends it: the files then hold the samples so far and
    ``status`` says which ("interrupted", "failed"). ``device`` (the command line's ``--device``) overrides
    ``numerics.device``. Exit status 0 (done), 1 (interrupted or failed), 2 (bad input)."""
    import csv
    import json
    import signal
    import sys
    import time

    from warpdem.engine import Simulation
    from warpdem.run import _main_thread, resolve_device

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
        cfg = drum_from_dict(_apply_drum_overrides(data, list(overrides), str(p)), source=str(p))
        dev = resolve_device(device or cfg.device)
    except tomllib.TOMLDecodeError as e:
        print(f"warpdem run: {p}: not valid TOML: {e}", file=sys.stderr)
        return 2
    except ConfigError as e:
        print(f"warpdem run: {e}", file=sys.stderr)
        return 2
    out_dir = Path(out or f"runs/{cfg.name}")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.toml").write_text(drum_to_toml(cfg))
    scene, x0 = build_drum(cfg)
    t0 = time.perf_counter()
    sim = Simulation(scene, x0, device=dev, precision=cfg.precision, dt_fraction=cfg.dt_fraction,
                     cpu_threads=cfg.cpu_threads, state_dir=out_dir)
    stop = {"flag": False}

    def on_signal(signum, frame):  # finish the current sample, then write everything
        stop["flag"] = True

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)} if _main_thread() else {}
    rows: list[dict[str, float]] = []
    status, note, failure = "done", "", None
    k = 0
    last = [0, t0]  # step count and wall clock at the last sample
    try:
        while True:
            d = sim.diagnostics()
            row = {"t_s": sim.time, "angle_deg": surface_angle_deg(sim.positions(), sim.radii(), cfg.radius_m),
                   **{key: d[key] for key in _ENERGY_KEYS if key in d}}
            row["dissipated_J"] = row.get("damping_dissipated_J", 0.0) + row.get("friction_dissipated_J", 0.0)
            rows.append(row)
            if not quiet:  # (steps/s over the last sample: the first one's includes the kernels' compile)
                now = time.perf_counter()
                rate = (sim.step_count - last[0]) / max(now - last[1], 1e-9)
                last[:] = [sim.step_count, now]
                print(f"\rdrum: t = {sim.time:.3f} / {cfg.duration_s:g} s, angle {row['angle_deg']:5.1f} deg, "
                      f"{rate:.3g} steps/s ", end="", file=sys.stderr)
            if sim.time >= cfg.duration_s - 1e-12:
                break
            if stop["flag"]:
                status, note = "interrupted", f"interrupted (SIGINT/SIGTERM) at t = {sim.time:.4g} s"
                break
            k += 1
            sim.run_until(min(k * cfg.sample_every_s, cfg.duration_s), store=True)
    except Exception as exc:  # written below with the samples so far, then reported
        status, note, failure = "failed", f"{type(exc).__name__}: {exc}", exc
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    wall = time.perf_counter() - t0
    if not quiet:
        print(file=sys.stderr)
    t_from = 0.5 * cfg.duration_s
    st = angle_stats(np.array([r["angle_deg"] for r in rows if r["t_s"] >= t_from]))
    e0, e1 = rows[0]["energy_total_J"], rows[-1]["energy_total_J"]
    diss = rows[-1]["dissipated_J"]
    res = {
        "status": status, "note": note,
        "scene": cfg.name, "source": str(p), "device": dev, "cpu_threads": int(sim.cpu_threads),
        "particles": int(sim.n), "steps": int(sim.step_count),
        "dt_s": float(sim.dt), "wall_s": wall, "t_end_s": float(sim.time), "omega_rad_s": cfg.omega_rad_s,
        "repose_angle_deg": st["mean"], "repose_angle_stderr_deg": st["stderr"], "repose_angle_samples": st["n"],
        "repose_angle_rho": st["rho"], "repose_angle_n_eff": st["n_eff"],
        "repose_angle_note": f"free-surface slope over the central {_SURFACE_SPAN:.0%} of the diameter, samples "
                             f"from t = {t_from:g} s (the second half of the run); stderr from the effective "
                             "sample count of an AR(1) series (lag-1 autocorrelation rho; angle_stats)",
        "energy": {"total_initial_J": e0, "total_final_J": e1, "residual_J": e1 - e0, "dissipated_J": diss,
                   "wall_work_J": rows[-1].get("wall_work_J", 0.0),
                   "residual_relative": (e1 - e0) / diss if diss > 0 else None},
        "plots": {},
        "units": "SI; angles in degrees",
    }
    with open(out_dir / "series.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    try:
        _plot_drum(rows, st, t_from, cfg.omega_rad_s, out_dir / "drum.png")
        res["plots"]["drum.png"] = "written"
    except ImportError as exc:
        res["plots"]["drum.png"] = f"skipped: {exc}"
    (out_dir / "results.json").write_text(json.dumps(res, indent=2))
    if failure is not None:
        print(f"warpdem run: {cfg.name} failed at t = {sim.time:.4g} s: {note} (the samples so far are in "
              f"{out_dir})", file=sys.stderr)
        return 1
    if not quiet:
        rr = res["energy"]["residual_relative"]
        print(f"{cfg.name}: {status}; {sim.n} spheres, {sim.step_count} steps in {wall:.1f} s on {dev}; dynamic "
              f"angle of repose {st['mean']:.1f} +- {st['stderr']:.1f} deg (omega {cfg.omega_rad_s:g} rad/s); "
              f"energy residual {rr if rr is None else f'{rr:.2g}'} of the dissipated {diss:.3g} J, drum work "
              f"{res['energy']['wall_work_J']:.3g} J\n  results in {out_dir / 'results.json'}")
    return 0 if status == "done" else 1
