"""The hopper run: fill, settle, open the gate, discharge; measure the flow rate with an
error bar and the free-fall arch; the arch model and Beverloo beside it.

``warpdem run [SCENE.toml] [--set key=value ...] [--device D] [--out DIR] [--quiet]``
(no scene: ``configs/hopper2d_seed.toml``, the seed paper's DEM).

The loop owns the schedule: it advances the simulation exactly to the next step somebody
needs (a series sample, a recorder's frame, a progress refresh, a stop check) and copies
off the device only the fields the consumers due at that step asked for.

Run directory (``output.dir``): ``config.toml`` (resolved scene), ``results.json`` (every
key documented in ``docs/result.schema.json``, a JSON Schema, draft 2020-12),
``series.csv`` (time series), ``crossings.csv`` (discharge events), ``flow.png``
(cumulative discharged grains with the fitted rate), ``profile.png`` (centreline velocity and
acceleration vs height with g and the three arch heights, the seed's Fig. 3) and
``forcechains.png`` (the force network near the orifice during steady discharge with the
detected arch, the seed's Fig. 4), plus recorder files if configured. Written at the end and
also when the run fails or is interrupted (status says which). Without matplotlib the PNGs are
skipped and ``results.json`` says so (``plots``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.config import Config, ConfigError, config_to_toml, default_config_path, load_config

#: the results file of a run directory (its keys: the JSON Schema ``docs/result.schema.json``)
RESULTS_NAME = "results.json"


# ------------------------------------------------------------------ scene from config
def resolve_device(name: str) -> str:
    """``auto`` -> ``cuda:0`` when a GPU is present, else ``cpu``; ``cuda`` -> ``cuda:0``."""
    import warp as wp

    if name == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if name == "cuda":
        name = "cuda:0"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise ConfigError("no CUDA device is available here", key="numerics.device", value=name, allowed="auto | cpu")
    return name


#: steps per host sync on CUDA when numerics.sync_every = 0 (auto): measured on the seed hopper,
#: H100, whole run to drained: 98.7 s with 16 against 112.0 s one step at a time (docs/performance.md, change 12);
#: with the blocks captured (change 34) an empty step costs no host time: 33.8 s with 64 and the captures against
#: 46.6 s with 16 and none (same call), 38.9 s with 16 and the captures (change 35)
CUDA_SYNC_EVERY = 64


def build_simulation(cfg: Config, *, device: str | None = None):
    """(Simulation, HopperGeometry) for a validated hopper config, gate closed."""
    from warpdem.engine import Gauge, LinearContact, Scene, Simulation
    from warpdem.fill import initial_particles
    from warpdem.hopper import build_hopper

    geom = build_hopper(cfg)
    pos, radii = initial_particles(cfg, geom)
    c = cfg.contact
    hertz = c.model == "hertz"

    def law(w, friction: float):
        if hertz:
            from warpdem.config import hertz_material

            return hertz_material(w, friction)
        return LinearContact(
            kn=w.kn_N_m,
            kt=w.kt_N_m,
            damping_ratio=w.damping_ratio,
            tangential_damping_ratio=w.tangential_damping_ratio,
            friction=friction,
            rolling_friction=w.rolling_friction,
        )

    wall_laws = {"wall": law(c.wall, c.wall.friction)} | {
        name: law(m, m.friction) for name, m in cfg.material.walls.items()
    }
    scene = Scene(
        dim=cfg.dim,
        radius=radii,
        density=cfg.particles.density_kg_m3,
        contact=law(c, cfg.material.friction),
        domain=geom.domain,
        walls=tuple(geom.walls),
        wall_contacts=wall_laws,
        gravity=geom.gravity,
        thickness=cfg.particles.thickness_m or 1.0,
        clip_normal=c.clip_normal,
        impact_speed_m_s=c.impact_speed_max_m_s,
        local_damping=c.local_damping,
        rolling_model=c.rolling_model,
        rolling_damping_ratio=c.rolling_damping_ratio,
    )
    o = geom.orifice
    ax = o.axis
    lo = [o.center[a] - 0.5 * o.width_m if a == 0 else -math.inf for a in range(cfg.dim)]
    hi = [o.center[a] + 0.5 * o.width_m if a == 0 else math.inf for a in range(cfg.dim)]
    if o.kind == "circle":
        # crossings counted inside the circle: the bounding square, then the radius
        lo = [o.center[a] - o.radius_m if a != ax else -math.inf for a in range(cfg.dim)]
        hi = [o.center[a] + o.radius_m if a != ax else math.inf for a in range(cfg.dim)]
        gauge = Gauge(
            axis=ax,
            level=o.height_m,
            lo=tuple(lo),
            hi=tuple(hi),
            radius=o.radius_m,
            center=tuple(float(c) for c in o.center),
        )
    else:
        gauge = Gauge(axis=ax, level=o.height_m, lo=tuple(lo), hi=tuple(hi))
    n = cfg.numerics
    dev = device or resolve_device(n.device)
    sim = Simulation(
        scene,
        pos,
        device=dev,
        precision=n.precision,
        dt=n.dt_s,
        dt_fraction=n.dt_fraction or 0.05,
        skin=n.skin_fraction * cfg.particles.size.d_max_m,
        gauge=gauge,
        track_energy=cfg.output.energy_books,
        state_dir=cfg.output.dir,
        max_overlap_error=n.max_overlap_error,
        cpu_threads=n.cpu_threads,
        graphs=n.graph_block > 0,
        graph_block=max(n.graph_block, 1),
        sync_every=n.sync_every or (CUDA_SYNC_EVERY if str(dev).startswith("cuda") else 1),
        force_pass=_force_pass(n, scene, dev, cfg.output.energy_books),
    )
    return sim, geom


def _force_pass(n, scene, device, energy_books: bool) -> str | None:
    """numerics.force_pass resolved (``n``: the NumericsConfig): "auto" is :func:`auto_force_pass`."""
    if n.force_pass != "auto":
        return n.force_pass
    return auto_force_pass(scene, device, n.precision, energy_books, n.cpu_threads)


def auto_force_pass(scene, device, precision: str, energy_books: bool, cpu_threads: int) -> str | None:
    """The force pass a run takes for ``numerics.force_pass = "auto"``: the lane pass on the CPU where it covers the
    scene (2D or 3D float32, the linear law, no rolling resistance), else the Simulation's default (None). Also
    ``warpdem bench``'s and ``tools/compare_lammps.py``'s default, so that they time the pass a run uses."""
    if os.environ.get("WARPDEM_FORCE_PASS"):  # (the measurement switch picks the pass: docs/switches.md)
        return None
    from warpdem.engine.simulation import lanes_refusals

    if str(device) == "cpu" and not lanes_refusals(scene, precision, energy_books, cpu_threads, None):
        return "lanes"
    return None


# ------------------------------------------------------------------ result
@dataclass
class RunResult:
    status: str
    config: Config
    device: str
    dt_s: float
    wall_s: float
    t_settle_s: float | None = None
    t_open_s: float | None = None
    t_end_s: float | None = None
    flow: Any = None
    arch: dict[str, Any] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)
    particles: int = 0
    steps: int = 0
    rebuilds: int = 0  # neighbour-list rebuilds over the run
    cpu_threads: int = 1  # the threads the run used (numerics.cpu_threads resolved; 1 on CUDA)
    force_pass: str = "scatter"  # the force pass the run used (numerics.force_pass resolved)
    books: dict[str, int] = field(default_factory=dict)
    energy: dict[str, Any] = field(default_factory=dict)
    overlap: dict[str, Any] = field(default_factory=dict)  # the deepest overlap seen and its bounds (_overlap)
    plots: dict[str, str] = field(default_factory=dict)
    note: str = ""
    out_dir: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        from warpdem import __version__

        return {
            "status": self.status,
            "scene": self.config.scene.name,
            "device": self.device,
            "dt_s": self.dt_s,
            "wall_s": self.wall_s,
            "particles": self.particles,
            "books": self.books,
            "steps": self.steps,
            "t_settle_s": self.t_settle_s,
            "t_open_s": self.t_open_s,
            "t_end_s": self.t_end_s,
            "flow": self.flow.to_dict() if self.flow is not None else None,
            "flow_rate": self.flow.results_flow_rate(self.config.dim) if self.flow is not None else None,
            "arch": _arch_keys(self.arch),
            "model": _model_keys(self.model),
            "comparison": comparison(self),
            "energy": self.energy,
            "overlap": self.overlap,
            "plots": self.plots,
            "perf": {
                "wall_s": self.wall_s,
                "device": self.device,
                # initial particle count x steps / wall time (an upper bound once grains leave)
                "particle_steps_per_s": self.particles * self.steps / self.wall_s if self.wall_s > 0 else None,
                "cpu_threads": self.cpu_threads,  # used (numerics.cpu_threads = 0 resolved to the cores)
                "force_pass": self.force_pass,  # used (numerics.force_pass = "auto" resolved)
                "rebuilds": self.rebuilds,
                "steps_per_rebuild": self.steps / self.rebuilds if self.rebuilds else None,
            },
            "note": self.note,
            "version": __version__,
        }


_ARCH_HEIGHTS = ("force_chain_height", "accel_height", "velocity_min_height")
_MODEL_Q = ("Q_eq5", "Q_eq6", "Q_beverloo")


def _arch_keys(arch: dict[str, Any]) -> dict[str, Any]:
    """The arch block with the three heights always present (None + ``*_reason`` if missing)."""
    out = arch | _force_chain_keys(arch)
    for k in _ARCH_HEIGHTS[1:]:
        if f"{k}_m" not in out:
            out[f"{k}_m"] = None
            out[f"{k}_stderr_m"] = None
            out[f"{k}_reason"] = "no profile (the run did not reach the discharge analysis)"
    return out


def _model_keys(model: dict[str, Any]) -> dict[str, Any]:
    """The model block with ``S0_m`` and the three rates always present (None if not computed)."""
    out = dict(model)
    for k in ("S0_m", *_MODEL_Q):
        out.setdefault(k, None)
    if not model:
        out["reason"] = "no model prediction (the run did not reach the discharge analysis)"
    return out


def _rel(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return (a - b) / b


def comparison(res: RunResult) -> dict[str, Any]:
    """Relative differences ``(a - b) / b`` between the DEM, the arch model and Beverloo: flow
    rates (``flow_rate.solid_rate`` against ``model.Q_*``, same units) and arch heights (against
    the model's ``S0_m``). None where either side is missing."""
    fr = res.flow.results_flow_rate(res.config.dim) if res.flow is not None else {}
    q = fr.get("solid_rate")
    m = _model_keys(res.model)
    a = _arch_keys(res.arch)
    out: dict[str, Any] = {"definition": "(a - b) / b, dimensionless"}
    for k in _MODEL_Q:
        out[f"dem_vs_{k[2:]}"] = _rel(q, m[k])
    out["eq5_vs_beverloo"] = _rel(m["Q_eq5"], m["Q_beverloo"])
    out["eq6_vs_beverloo"] = _rel(m["Q_eq6"], m["Q_beverloo"])
    for k in _ARCH_HEIGHTS:
        out[f"{k}_vs_S0"] = _rel(a[f"{k}_m"], m["S0_m"])
    return out


def model_predictions(cfg: Config, porosity: float, *, orifice=None) -> dict[str, Any]:
    """The arch model (closure A, Eq. 5 and 6) and Beverloo for the scene's grains and slot.

    ``*_m2_s``: the slot laws per unit length [m^2/s]. ``Q_eq5``, ``Q_eq6``, ``Q_beverloo``: the
    same in the units of ``flow_rate.solid_rate`` (2D: m^2/s per unit thickness, equal to the
    ``*_m2_s``; a 3D slot: times the slot length ``orifice.length_m``, m^3/s; a 3D circle: None,
    the laws are for slots)."""
    from model import arch as am
    from model import beverloo

    d = cfg.particles.size.mean_m(cfg.dim)
    D = cfg.geometry.aperture_m
    phi = math.degrees(math.atan(cfg.material.friction))
    out: dict[str, Any] = {"d_m": d, "D_m": D, "friction_angle_deg": phi, "porosity": porosity}
    r = am.predict(d, D, phi, porosity)  # failures are flagged in r.status, never raised
    out.update(
        {
            "status": r.status.name,
            "reason": r.reason,
            "M": r.M,
            "S0_m": r.S0,
            "R0_m": r.R0,
            "Q_eq5_m2_s": r.Q_eq5,
            "Q_eq6_m2_s": r.Q_eq6,
            "closure": r.closure,
        }
    )
    out["Q_beverloo_m2_s"] = float(beverloo.beverloo_slot(d, D, porosity))
    scale: float | None = 1.0
    if cfg.dim == 3:
        slot = orifice is not None and orifice.kind == "slot" and orifice.length_m
        scale = float(orifice.length_m) if slot else None
    for k in _MODEL_Q:
        v = out[f"{k}_m2_s"]
        out[k] = None if (v is None or scale is None) else float(v) * scale
    out["Q_units"] = "m^2/s per unit thickness" if cfg.dim == 2 else ("m^3/s" if scale else None)
    if scale is None:
        out["Q_reason"] = "the arch model and Beverloo's law here are slot laws; the orifice is a circle"
    return out


# ------------------------------------------------------------------ the run loop
class _Interrupted(Exception):
    pass


def run(cfg: Config, *, device: str | None = None, quiet: bool | None = None) -> RunResult:
    """Run a hopper scene to the end (drained, clogged or time limit); writes the run dir."""
    from warpdem.measure.flow import DischargeMonitor, SteadyWindowRule, analyze_discharge

    quiet = cfg.output.quiet if quiet is None else quiet
    show = cfg.output.show_progress and not quiet
    out_dir = Path(cfg.output.dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.toml").write_text(config_to_toml(cfg))
    t_wall0 = time.perf_counter()
    sim, geom = build_simulation(cfg, device=device)
    res = RunResult(
        status="running", config=cfg, device=str(sim.device), dt_s=sim.dt, wall_s=0.0, particles=sim.n, out_dir=out_dir
    )
    pid_mass = dict(zip(sim.ids().tolist(), sim.masses().tolist(), strict=True))
    sim.advance(0, store=True)  # the energy books at step 0, for the balance in results.json
    energy0 = sim.diagnostics()
    series: list[dict[str, float]] = []
    arch_samples: list[dict[str, Any]] = []
    writers = _make_writers(cfg, sim)
    interrupted = {"flag": False}

    def on_sigint(signum, frame):  # finish the current step, then close files cleanly
        interrupted["flag"] = True

    handlers = (signal.SIGINT, signal.SIGTERM)
    old = {sig: signal.signal(sig, on_sigint) for sig in handlers} if _main_thread() else None
    prog = _Progress(show, cfg)
    snapshot = None
    reinjector = None  # set at discharge; the books in ``finally`` must not mask an earlier error
    try:
        if writers is not None:
            writers.open(_meta(cfg, sim, geom), sim.dt, sim.dim)
        # ---------------- settle
        ke_limit = _settle_limit(cfg, sim)
        sample = max(1, int(round(cfg.output.series_every_s / sim.dt)))
        prog.start("settling", cfg.run.settle_max_s)
        while True:
            _advance_to(sim, sim.step_count + sample, writers, interrupted)
            diag = sim.diagnostics()
            series.append(_row("settle", diag, 0, cfg.output.energy_books))
            prog.update(sim, 0, None)
            ke = diag["kinetic_energy_J"] + diag["rotational_energy_J"]
            if ke < ke_limit or sim.time >= cfg.run.settle_max_s:
                break
        res.t_settle_s = sim.time
        res.note += f"settled to KE = {ke:.3g} J (limit {ke_limit:.3g} J) at t = {sim.time:.4g} s. "
        porosity = _bed_porosity(sim, geom)
        porosity_source = "measured settled bed above the orifice"
        if not math.isfinite(porosity):
            porosity, porosity_source = 1.0 - cfg.geometry.packing_fraction, "1 - geometry.packing_fraction"
        # ---------------- discharge
        sim.set_wall_active("gate", False)
        res.t_open_s = t_open = sim.time
        mon = DischargeMonitor(
            t_open_s=t_open,
            clog_timeout_s=cfg.run.clog_timeout_s,
            time_limit_s=cfg.run.discharge_max_s,
            drained_rate_fraction=cfg.run.drained_rate_fraction,
        )
        prog.start("discharge", cfg.run.discharge_max_s)
        profile = _profile(cfg, geom)
        reinjector = _Reinjector(cfg, sim, geom) if cfg.run.reinject else None
        keeper = _FrameKeeper()
        n_seen = 0
        status = None
        while status is None:
            _advance_to(sim, sim.step_count + sample, writers, interrupted)
            pid, times = sim.crossings()
            for t in times[n_seen:]:
                mon.record(float(t), 1)
            n_seen = times.size
            # what the sample's measurements read (the arch: i, j, fn; the profile: velocities), and the
            # full contacts only for a frame the keeper keeps for forcechains.png
            frame = sim.frame(_SAMPLE_FIELDS | (_KEPT_FIELDS if keeper.due() else frozenset()))
            diag = sim.diagnostics()
            row = _row("discharge", diag, n_seen, cfg.output.energy_books)
            row["injected"] = sim.injected_count
            arch = _arch(frame, geom)
            row["arch_height_m"] = arch.get("height_m", float("nan"))
            series.append(row)
            arch_samples.append(arch)
            profile.add(sim.time, frame)
            keeper.add(frame)
            pos = frame.position
            prog.update(sim, n_seen, _recent_rate(times, pid, pid_mass, sim.time))
            row["above_orifice"] = n_above = int(geom.above_orifice(pos).sum())
            row["reaching_opening"] = n_reach = _reaching(geom, pos, frame.radius, cfg.material.friction)
            status = mon.check(
                sim.time,
                particles_above_orifice=n_above,
                particles_in_silo=int(geom.in_silo(pos).sum()),
                particles_reaching_opening=n_reach,
            )
            if reinjector is not None and status is None:
                reinjector.step(frame.position, frame.radius)
        res.t_end_s = sim.time
        pid, times = sim.crossings()
        masses = np.array([pid_mass[int(p)] for p in pid])
        pos = sim.positions()
        rule = SteadyWindowRule.from_run_config(cfg.run)
        res.flow = analyze_discharge(
            times,
            masses,
            t_open_s=t_open,
            t_end_s=sim.time,
            density_kg_m3=cfg.particles.density_kg_m3,
            length_m=geom.orifice.length_m,
            clog_timeout_s=cfg.run.clog_timeout_s,
            particles_above_orifice=int(geom.above_orifice(pos).sum()),
            particles_in_silo=int(geom.in_silo(pos).sum()),
            mass_initial_kg=None if reinjector is not None else float(sum(pid_mass.values())),
            rule=rule,
            drained_rate_fraction=cfg.run.drained_rate_fraction,
            # the repose rule's window mean, once a full window has passed (as the monitor uses it)
            reaching_opening_mean=mon.reaching_mean if sim.time - t_open >= cfg.run.clog_timeout_s else None,
        )
        res.status = res.flow.status
        res.arch = _arch_summary(arch_samples, series, res.flow)
        res.arch.update(profile.summary(res.flow.window_s if res.flow is not None else None))
        res.model = model_predictions(cfg, porosity, orifice=geom.orifice)
        res.model["porosity_source"] = porosity_source
        snapshot = keeper.pick(res.flow.window_s, geom)
    except _Interrupted:
        res.status = "interrupted"
        res.note += f"interrupted (SIGINT/SIGTERM) at t = {sim.time:.4g} s. "
    except Exception as exc:
        res.status = "failed"
        res.note += f"{type(exc).__name__}: {exc}"
        raise
    finally:
        if old is not None:
            for sig, h in old.items():
                signal.signal(sig, h)
        prog.stop()
        if writers is not None:
            writers.close()
        res.steps = sim.step_count
        res.rebuilds = sim.rebuild_count
        res.cpu_threads = sim.cpu_threads
        res.force_pass = sim.force_pass
        res.books = _books(res, sim, geom, reinjector)
        res.energy = _energy_balance(energy0, sim) if cfg.output.energy_books else {
            "reason": "not kept: output.energy_books = false (no dissipation books, so no balance)"}
        res.overlap = _overlap(sim)
        res.wall_s = time.perf_counter() - t_wall0
        _write_outputs(res, series, sim, geom, snapshot)
    return res


def _overlap(sim) -> dict[str, Any]:
    """The deepest contact overlap the run saw, over the smaller grain's diameter (a wall's: the grain's), at its
    diagnostics steps (every output row; ``Simulation.max_overlap_seen``), beside the level that warns and the one
    that stops the run. Soft contacts (the seed's kn = 1e5 N/m) squeeze grains and the warning is given once, so
    the deepest value is kept here."""
    return {
        "max_over_d": float(sim.max_overlap_seen),
        "warn_over_d": float(sim.max_overlap_warn),
        "error_over_d": None if sim.max_overlap_error is None else float(sim.max_overlap_error),
    }


#: the fields of a discharge sample's frame, and those added to one the frame keeper keeps
_SAMPLE_FIELDS = frozenset({"id", "position", "velocity", "radius", "i", "j", "fn"})
_KEPT_FIELDS = frozenset({"point", "normal", "ft"})


class _FrameKeeper:
    """Discharge frames kept in memory for ``forcechains.png``: every ``stride``-th sample, the
    stride doubling whenever more than ``2 * cap`` are held, so at most ``2 * cap`` frames evenly
    spread over the discharge are kept, whatever its length."""

    def __init__(self, cap: int = 12) -> None:
        self.cap, self.stride, self.count = cap, 1, 0
        self.frames: list[Any] = []

    def due(self) -> bool:
        """Whether the next :meth:`add` keeps its frame (the run reads the full contacts for it only)."""
        return self.count % self.stride == 0

    def add(self, frame) -> None:
        if self.due():
            self.frames.append(frame)
            if len(self.frames) > 2 * self.cap:
                self.frames = self.frames[::2]
                self.stride *= 2
        self.count += 1

    def pick(self, window_s: tuple[float, float] | None, geom) -> tuple[Any, Any] | None:
        """``(frame, ArchResult)``: the kept frame nearest the middle of the steady window (of
        the discharge if none) among those with a spanning arch, else the nearest one."""
        from warpdem.measure.arch import Orifice, find_arch

        if not self.frames:
            return None
        a, b = window_s if window_s is not None else (self.frames[0].time, self.frames[-1].time)
        inside = [f for f in self.frames if a <= f.time < b] or self.frames
        inside.sort(key=lambda f: abs(f.time - 0.5 * (a + b)))
        o = Orifice.from_any(_arch_orifice(geom))
        first = None
        for f in inside:
            try:
                arch = find_arch(f, o)
            except ValueError:
                continue
            first = first or (f, arch)
            if arch.found:
                return f, arch
        return first or (inside[0], None)


def _books(res: RunResult, sim, geom, reinjector) -> dict[str, int]:
    """Grain books: ``in`` (initial + injected) = ``live`` + ``removed``; ``out`` = grains that
    crossed the orifice (crossing events); ``lost`` = grains that left the silo another way
    (``removed`` + live grains below the orifice plane - ``out``: 0 unless one tunnelled through a
    wall or left the domain sideways); ``unaccounted`` = ``in - live - removed`` (0)."""
    pos = sim.positions()
    below = int((~geom.in_silo(pos)).sum()) if pos.size else 0
    out = int(sim.crossings()[1].size)
    n_in = res.particles + int(sim.injected_count)
    return {
        "initial": res.particles,
        "live": int(sim.n),
        "removed": int(sim.removed_count),
        "injected": int(sim.injected_count),
        "pending_reinjection": reinjector.due if reinjector is not None else 0,
        "in": n_in,
        "out": out,
        "lost": int(sim.removed_count) + below - out,
        "in_silo": int(sim.n) - below,
        "below_orifice": below,
        "unaccounted": n_in - int(sim.n) - int(sim.removed_count),
    }


def _energy_balance(e0: dict[str, float], sim) -> dict[str, Any]:
    """Energy books at step 0 and at the end [J]: ``residual_J`` = change of the total (kinetic +
    rotational + gravitational + elastic + dissipated + carried out - injected, which the engine
    conserves up to the integrator's error), ``residual_relative`` = that over the energy
    dissipated (damping + friction) during the run."""
    try:
        e1 = sim.diagnostics()
    except Exception as exc:  # the last step was not stored (a failure mid-advance)
        return {"total_initial_J": e0["energy_total_J"], "reason": f"no final energy books: {exc}"}
    diss = e1["damping_dissipated_J"] + e1["friction_dissipated_J"]
    resid = e1["energy_total_J"] - e0["energy_total_J"]
    keys = ("kinetic_energy_J", "rotational_energy_J", "gravity_energy_J", "elastic_energy_J")
    keys += ("damping_dissipated_J", "friction_dissipated_J", "removed_energy_J", "injected_energy_J")
    return {
        "total_initial_J": e0["energy_total_J"],
        "total_final_J": e1["energy_total_J"],
        "residual_J": resid,
        "dissipated_J": diss,
        "residual_relative": resid / diss if diss > 0 else None,
        "final": {k: e1[k] for k in keys},
    }


class _Reinjector:
    """``run.reinject``: grains removed from the domain since the last sample (the engine's
    ``removed_ids`` books) go back in at the top, at rest and clear of every particle
    (:func:`warpdem.fill.reinject_positions`, random stream "reinject" of the scene seed), with
    their id and radius; those without a free spot wait for the next sample."""

    def __init__(self, cfg: Config, sim, geom) -> None:
        from warpdem.fill import make_rng

        self.sim, self.geom = sim, geom
        self.rng = make_rng(cfg.scene.seed, "reinject")
        self.radius = dict(zip(sim.ids().tolist(), sim.radii().tolist(), strict=True))
        self.seen = len(sim.removed_ids)  # grains lost before the gate opened stay out
        self.pending: list[int] = []

    def step(self, positions: np.ndarray, radii: np.ndarray) -> int:
        """Reinject what is due; ``positions``/``radii``: all particles now. Returns how many."""
        from warpdem.fill import reinject_positions

        books = self.sim.removed_ids
        for a in books[self.seen :]:
            self.pending.extend(int(i) for i in a)
        self.seen = len(books)
        if not self.pending:
            return 0
        ids = np.array(self.pending, dtype=np.int64)
        r = np.array([self.radius[i] for i in self.pending])
        pos, placed = reinject_positions(self.geom, r, positions, radii, self.rng)
        if placed.any():
            self.sim.add_particles(pos[placed], r[placed], ids[placed])
        self.pending = ids[~placed].tolist()
        return int(placed.sum())

    @property
    def due(self) -> int:
        """Grains removed since the gate opened and not reinjected yet."""
        return len(self.pending) + sum(a.size for a in self.sim.removed_ids[self.seen :])


def _reaching(geom, pos: np.ndarray, radii: np.ndarray, tan_repose: float) -> int:
    """Grains in the silo that gravity can still bring to the opening: the repose rule of
    :mod:`warpdem.measure.flow` (angle of repose atan(mu) from the edges of the opening)."""
    from warpdem.measure.flow import reachable_by_gravity

    o = geom.orifice
    pos = np.asarray(pos, dtype=np.float64).reshape(-1, o.dim)
    dx = pos[:, 0] - o.center[0]
    if o.kind == "slot":
        s = np.abs(dx) - 0.5 * o.width_m
    else:
        dy = pos[:, 1] - o.center[1]
        if o.periods[1] > 0:
            dy = dy - o.periods[1] * np.round(dy / o.periods[1])
        s = np.hypot(dx, dy) - o.radius_m
    h = pos[:, o.axis] - o.height_m
    return int(reachable_by_gravity(h, s, radii, float(tan_repose)).sum())


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _settle_limit(cfg: Config, sim) -> float:
    if cfg.run.settle_ke_J is not None:
        return cfg.run.settle_ke_J
    d = cfg.particles.size.mean_m(cfg.dim)
    return cfg.run.settle_ke_ratio * sim.n * float(sim.masses().mean()) * cfg.scene.gravity_m_s2 * d


def _advance_to(sim, target: int, writers, interrupted) -> None:
    """Advance to step ``target`` exactly, stopping at every step a recorder wants."""
    while sim.step_count < target:
        stop = target
        nxt = writers.next_step if writers is not None else None
        if nxt is not None and sim.step_count < nxt < stop:
            stop = nxt
        sim.advance(stop - sim.step_count, store=True)
        if writers is not None and writers.due(sim.step_count):
            writers.write(sim.frame(writers.fields(sim.step_count)))
        if interrupted["flag"]:
            raise _Interrupted


def _row(phase: str, diag: dict[str, float], crossed: int, books: bool = True) -> dict[str, float]:
    """A series.csv row; without the energy books (``output.energy_books = false``) no ``energy_total_J``: the
    diagnostics' total then leaves out the energy dissipated and is no balance."""
    keys = (
        "time_s",
        "particles",
        "removed",
        "contacts",
        "kinetic_energy_J",
        "rotational_energy_J",
        "elastic_energy_J",
        "energy_total_J",
        "max_overlap_over_d",
    )
    row: dict[str, Any] = {"phase": phase}
    row.update({k: float(diag[k]) for k in keys if books or k != "energy_total_J"})
    row["crossed"] = crossed
    return row


def _recent_rate(times, pid, pid_mass, t_now, span=0.25) -> float | None:
    sel = times > t_now - span
    if not sel.any():
        return 0.0
    return float(sum(pid_mass[int(p)] for p in pid[sel]) / span)


def _bed_porosity(sim, geom) -> float:
    """Porosity of the settled bed above the orifice: 1 - solid fraction of the particles
    whose centres lie in a box 4 D wide (cut to the container: the side walls, and a wedge's
    walls), from one mean diameter above the floor up to two diameters below the bed surface (at
    most 4 D high), over the whole depth in 3D. Grains are counted whole, so the estimate is
    good to about d / (box size)."""
    o = geom.orifice
    reg = geom.fill
    x = sim.positions()
    r = sim.radii()
    ax = o.axis
    D = o.width_m
    d = 2 * float(r.mean())
    xc = float(o.center[0])
    lo_x, hi_x = max(xc - 2 * D, reg.x_lo_m), min(xc + 2 * D, reg.x_hi_m)

    def limits(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # the box's x range at height h
        lo, hi = np.full_like(h, lo_x), np.full_like(h, hi_x)
        if reg.wedge_half_angle_rad is not None:
            half = 0.5 * reg.aperture_m + np.maximum(h - reg.floor_m, 0.0) * math.tan(reg.wedge_half_angle_rad)
            lo, hi = np.maximum(lo, reg.center_x_m - half), np.minimum(hi, reg.center_x_m + half)
        return lo, hi

    lo_c, hi_c = limits(x[:, ax])
    near = (x[:, 0] > lo_c) & (x[:, 0] < hi_c)
    top = float(np.quantile(x[near, ax], 0.98)) if near.any() else o.height_m
    y0 = o.height_m + d
    y1 = min(y0 + 4 * D, top - 2 * d)
    if y1 <= y0 + d:
        return float("nan")
    inside = near & (x[:, ax] > y0) & (x[:, ax] < y1)
    hs = np.linspace(y0, y1, 401)  # the box area: the width integrated over height (trapezoids)
    lo_h, hi_h = limits(hs)
    wid = np.maximum(hi_h - lo_h, 0.0)
    box = float(np.sum(0.5 * (wid[1:] + wid[:-1]) * np.diff(hs)))
    if sim.dim == 2:
        solid = np.pi * (r[inside] ** 2).sum()
    else:
        assert reg.y_lo_m is not None and reg.y_hi_m is not None
        solid = 4.0 / 3.0 * np.pi * (r[inside] ** 3).sum()
        box *= reg.y_hi_m - reg.y_lo_m
    if not box > 0:
        return float("nan")
    return float(min(max(1.0 - solid / box, 0.0), 0.99))


def _arch(frame, geom) -> dict[str, Any]:
    from warpdem.measure.arch import find_arch

    try:
        a = find_arch(frame, _arch_orifice(geom))
    except ValueError as exc:
        return {"found": False, "reason": str(exc)}
    return a.to_dict()


def _profile(cfg: Config, geom):
    """The centreline velocity profile accumulator (warpdem.measure.profile) for this scene."""
    from warpdem.measure.profile import CentrelineProfile

    g = float(np.linalg.norm(geom.gravity))
    return CentrelineProfile(_arch_orifice(geom), cfg.particles.size.mean_m(cfg.dim), g)


def _force_chain_keys(arch: dict[str, Any]) -> dict[str, Any]:
    """``force_chain_height_m`` (+ stderr) from the arch summary; None with a reason if missing."""
    if arch.get("height_mean_m") is not None:
        return {
            "force_chain_height_m": arch["height_mean_m"],
            "force_chain_height_stderr_m": arch.get("height_stderr_m"),
        }
    why = "no spanning force-chain arch in two or more steady-window samples"
    if not arch:
        why = "no arch measurement (the run did not reach the discharge analysis)"
    return {"force_chain_height_m": None, "force_chain_height_reason": why, "force_chain_height_stderr_m": None}


def _arch_summary(samples, series, flow) -> dict[str, Any]:
    """Arch height S over the steady window: mean, standard error (batch means of 10), and
    the fraction of samples with a spanning arch."""
    if flow is None or flow.window_s is None:
        return {"samples": len(samples)}
    a, b = flow.window_s
    rows = [(s, r) for s, r in zip(samples, [r for r in series if r["phase"] == "discharge"], strict=False)]
    h = np.array([s.get("height_m", np.nan) for s, r in rows if a <= r["time_s"] < b and s.get("found")])
    n_all = sum(1 for s, r in rows if a <= r["time_s"] < b)
    out: dict[str, Any] = {"samples": n_all, "found_fraction": (h.size / n_all) if n_all else 0.0}
    if h.size >= 2:
        nb = min(10, h.size)
        batches = [x.mean() for x in np.array_split(h, nb)]
        out.update(
            {
                "height_mean_m": float(h.mean()),
                "height_std_m": float(h.std(ddof=1)),
                "height_stderr_m": float(np.std(batches, ddof=1) / math.sqrt(nb)) if nb > 1 else None,
            }
        )
    return out


def _make_writers(cfg: Config, sim):
    if cfg.output.mcap is None and cfg.output.rerun is None:
        return None
    from warpdem.writers import make_writers
    from warpdem.writers.options import McapOptions, RerunOptions

    m, r = cfg.output.mcap, cfg.output.rerun
    return make_writers(
        mcap=McapOptions.from_config(m) if m is not None else None,
        rerun=RerunOptions.from_config(r) if r is not None else None,
    )


def _arch_orifice(geom) -> dict[str, Any]:
    """The arch rule's orifice (warpdem.measure.arch.Orifice) in the hopper frame: 2D floor
    y = y0; 3D floor z = z0, slot along the depth y (periodic: ``depth_period``)."""
    o = geom.orifice
    if o.dim == 2:
        return {"x0": float(o.center[0]), "y0": float(o.height_m), "width": float(o.width_m)}
    return {
        "x0": float(o.center[0]),
        "y0": float(o.center[1]),
        "z0": float(o.height_m),
        "width": float(o.width_m),
        "shape": o.kind,
        "depth_period": float(o.periods[1]),
    }


def _meta(cfg: Config, sim, geom) -> dict[str, Any]:
    import warp as wp

    from warpdem import __version__
    from warpdem.config import config_to_dict

    return {
        "config": config_to_dict(cfg),
        "versions": {"warpdem": __version__, "warp": wp.__version__, "numpy": np.__version__},
        "units": "SI",
        "device": str(sim.device),
        "precision": sim.precision,
        "dt_s": sim.dt,
        "run_dir": cfg.output.dir,
        "orifice": _arch_orifice(geom),
    }


def _write_outputs(res: RunResult, series: list[dict[str, Any]], sim, geom=None, snapshot=None) -> None:
    out = res.out_dir
    assert out is not None
    pid, times = sim.crossings()
    write_plots(res, times, geom, snapshot)
    (out / RESULTS_NAME).write_text(json.dumps(res.to_dict(), indent=1, default=_json_default))
    if series:
        with open(out / "series.csv", "w", newline="") as fh:
            keys = sorted({k for r in series for k in r}, key=lambda k: (k != "phase", k != "time_s", k))
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(series)
    with open(out / "crossings.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "time_s"])
        w.writerows(zip(pid.tolist(), times.tolist(), strict=True))


def write_plots(res: RunResult, times: np.ndarray, geom=None, snapshot=None) -> dict[str, str]:
    """``flow.png``, ``profile.png`` and ``forcechains.png`` into the run directory; records in
    ``res.plots`` (file -> "written" or why not) what happened. Without matplotlib every plot is
    skipped (the run itself is unaffected) and ``res.note`` says so."""
    out = res.out_dir
    assert out is not None
    jobs = {
        "flow.png": lambda p: _plot_flow(res, times, p),
        "profile.png": lambda p: plot_profile(res, p),
        "forcechains.png": lambda p: _plot_forcechains(snapshot, geom, p),
    }
    for name, job in jobs.items():
        try:
            why = job(out / name)
        except ImportError as exc:
            res.plots[name] = f"skipped: {exc}"
            continue
        res.plots[name] = "written" if why is None else f"skipped: {why}"
    if any(v.startswith("skipped: No module") for v in res.plots.values()):
        res.note += "plots skipped (matplotlib is not installed). "
    return res.plots


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _plot_flow(res: RunResult, times: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if times.size == 0:
        return "no grain crossed the orifice"
    t = np.sort(times)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.step(t, np.arange(1, t.size + 1), where="post", label="DEM: grains through the orifice")
    fl = res.flow
    if fl is not None and fl.window_s is not None and fl.particles_per_s:
        a, b = fl.window_s
        n_a = np.searchsorted(t, a)
        xs = np.array([a, b])
        ax.plot(
            xs,
            n_a + fl.particles_per_s * (xs - a),
            "r--",
            label=f"steady rate {fl.particles_per_s:.4g} ± {fl.particles_per_s_err:.2g} grains/s",
        )
        ax.axvspan(a, b, color="0.9", zorder=0, label="steady window")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("grains discharged")
    ax.set_title(f"{res.config.scene.name}: {res.status}")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


def plot_profile(res: RunResult, path: Path) -> str | None:
    """The seed's Fig. 3 from ``results.json``'s binned profile: (A) centreline mean downward
    velocity and (B) acceleration vs height above the orifice over the steady window, with g and
    the three measured arch heights (and the model's S0) marked. Returns why not, if not drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    a = _arch_keys(res.arch)
    h = a.get("profile_height_m")
    v, acc = a.get("profile_v_m_s"), a.get("profile_accel_m_s2")
    if not h or v is None or acc is None or all(x is None for x in v):
        return "no centreline profile (no steady window)"
    h = 1e3 * np.asarray(h, dtype=float)
    u = np.array([np.nan if x is None else -x for x in v], dtype=float)  # downward speed
    acc = np.array([np.nan if x is None else x for x in acc], dtype=float)
    g = float(res.config.scene.gravity_m_s2)
    fig = Figure(figsize=(8, 5))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2, sharey=True)
    ax1.plot(u, h, "o-", ms=3, color="C0")
    ax1.set_xlabel("downward velocity -v [m/s]")
    ax1.set_ylabel("height above the orifice h [mm]")
    ax1.set_title("(A) centreline velocity", fontsize=9)
    ax2.plot(acc, h, "o-", ms=3, color="C1")
    ax2.axvline(g, color="k", ls=":", lw=1, label=f"g = {g:.3g} m/s$^2$")
    ax2.set_xlabel("downward acceleration a [m/s$^2$]")
    ax2.set_title("(B) centreline acceleration", fontsize=9)
    marks = [
        ("force_chain_height_m", "force-chain arch", "C3", "-"),
        ("accel_height_m", "end of free fall (a < 0.8 g)", "C2", "--"),
        ("velocity_min_height_m", "velocity minimum", "C4", "-."),
    ]
    for key, label, color, ls in marks:
        if a.get(key) is not None:
            for ax in (ax1, ax2):
                ax.axhline(1e3 * a[key], color=color, ls=ls, lw=1.2, label=f"{label}: {1e3 * a[key]:.1f} mm")
    s0 = res.model.get("S0_m")
    if s0 is not None:
        for ax in (ax1, ax2):
            ax.axhline(1e3 * s0, color="0.4", ls=(0, (1, 3)), lw=1.2, label=f"model S0: {1e3 * s0:.1f} mm")
    for ax in (ax1, ax2):
        ax.axhline(0.0, color="red", lw=2)
        ax.grid(alpha=0.3)
    ax2.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{res.config.scene.name}: centreline profile over the steady window ({res.status})", fontsize=10)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)
    return None


def _plot_forcechains(snapshot, geom, path: Path) -> str | None:
    """The seed's Fig. 4: one kept steady-discharge frame, zoomed on the orifice, line width
    proportional to |F_n|, the detected arch drawn (:func:`warpdem.replay.render_png`)."""
    if snapshot is None or geom is None:
        return "no discharge frame with contacts"
    import matplotlib  # noqa: F401  (render_png needs it; ImportError = skipped)

    from warpdem.measure.arch import Orifice
    from warpdem.replay import render_png

    frame, arch = snapshot
    walls = [{"p0": w.p0, "p1": w.p1} for w in geom.walls if getattr(w, "p0", None) is not None and w.name != "gate"]
    render_png(frame, path, orifice=Orifice.from_any(_arch_orifice(geom)), walls=walls, arch=arch, zoom=True, dpi=120)
    return None


# ------------------------------------------------------------------ progress
class _Progress:
    """A rich progress bar: sim time, grains out, flow rate so far, steps per second."""

    def __init__(self, show: bool, cfg: Config) -> None:
        self.show = show
        self.bar = None
        self.task = None
        self.t0 = time.perf_counter()
        self.s0 = 0

    def start(self, phase: str, t_max: float) -> None:
        if not self.show:
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        if self.bar is None:
            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.fields[info]}"),
                TimeElapsedColumn(),
                transient=False,
            )
            self.bar.start()
        self.task = self.bar.add_task(phase, total=t_max, info="")
        self.t_phase = None

    def update(self, sim, n_out: int, rate: float | None) -> None:
        if not self.show or self.bar is None:
            return
        now = time.perf_counter()
        sps = (sim.step_count - self.s0) / max(now - self.t0, 1e-9)
        self.t0, self.s0 = now, sim.step_count
        if self.t_phase is None:
            self.t_phase = sim.time
        info = f"t = {sim.time:.3f} s  out = {n_out}"
        if rate is not None:
            info += f"  W = {rate:.4g} kg/s"
        info += f"  {sps:,.0f} steps/s"
        self.bar.update(self.task, completed=sim.time - self.t_phase, info=info)

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()


# ------------------------------------------------------------------ CLI
def summary_table(res: RunResult) -> str:
    d = res.to_dict()
    lines = [
        f"scene {d['scene']} on {d['device']}: {d['status']}  ({d['particles']} grains, dt = {d['dt_s']:.3g} s, "
        f"{d['steps']} steps, {d['wall_s']:.1f} s wall)"
    ]
    fl = res.flow
    if fl is not None and fl.has_rate:
        lines.append(
            f"  DEM flow rate   Q = {fl.q_m2_s:.4g} ± {fl.q_err_m2_s:.2g} m^2/s   "
            f"W = {fl.mass_rate_kg_s:.4g} ± {fl.mass_rate_err_kg_s:.2g} kg/s  (window {fl.window_s[0]:.3g}-"
            f"{fl.window_s[1]:.3g} s, {fl.window_events} grains)"
        )
    elif fl is not None:
        lines.append(
            f"  DEM flow rate: none ({fl.note or fl.status})"
            + (f"; clogged at t = {fl.clog_time_s:.4g} s" if fl.clog_time_s is not None else "")
        )
    a = res.arch
    if a.get("height_mean_m") is not None:
        lines.append(
            f"  DEM arch height S = {a['height_mean_m'] * 1e3:.2f} ± {a.get('height_stderr_m', 0) * 1e3:.2f} mm "
            f"(arch found in {a['found_fraction']:.0%} of samples)"
        )
    m = res.model
    if m:
        if m.get("Q_eq5_m2_s") is not None:
            lines.append(
                f"  arch model (closure A, porosity {m['porosity']:.3f}): S0 = {m['S0_m'] * 1e3:.2f} mm, "
                f"Q_eq5 = {m['Q_eq5_m2_s']:.4g}, Q_eq6 = {m['Q_eq6_m2_s']:.4g} m^2/s"
            )
        lines.append(f"  Beverloo (C = 1.03, k = 1.5): Q = {m['Q_beverloo_m2_s']:.4g} m^2/s")
    skipped = [k for k, v in res.plots.items() if v.startswith("skipped")]
    if skipped:
        lines.append(f"  plots skipped: {', '.join(f'{k} ({res.plots[k][9:]})' for k in skipped)}")
    lines.append(f"  results in {res.out_dir / RESULTS_NAME if res.out_dir else None}")
    return "\n".join(lines)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="run a hopper scene (default: the seed paper's DEM)", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("scene", nargs="?", help="scene TOML (default: configs/hopper2d_seed.toml)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set numerics.dt_s=1e-5 (repeatable)",
    )
    p.add_argument("--device", help="cpu | cuda:0 | auto (overrides numerics.device)")
    p.add_argument("--out", help="run directory (overrides output.dir)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=main)


def _is_drum_scene(path: str | Path) -> bool:
    """A scene file with a top-level [drum] table runs as a rotating drum (warpdem.drum)."""
    try:
        return "drum" in tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return False  # the hopper path reports it


def main(args: argparse.Namespace) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    path = args.scene or default_config_path()
    if _is_drum_scene(path):
        from warpdem.drum import run_drum_cli

        return run_drum_cli(path, list(args.overrides), device=args.device, out=args.out, quiet=args.quiet)
    overrides = list(args.overrides)
    if args.device:
        overrides.append(f"numerics.device={json.dumps(args.device)}")
    if args.out:
        overrides.append(f"output.dir={json.dumps(args.out)}")
    if args.quiet:
        overrides.append("output.quiet=true")
    try:
        cfg = load_config(path, overrides)
        res = run(cfg)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"warpdem run: {exc}", file=sys.stderr)
        return 2
    if not cfg.output.quiet:
        print(summary_table(res))
    return 0 if res.status in ("drained", "clogged", "time_limit") else 1

