"""Studies over many runs of one scene. ``warpdem study accuracy``: error against run time.

``warpdem study accuracy [SCENE.toml] [--quick] [--dt-fraction F ...] [--stiffness S ...]
[--precision P ...] [--window-s W ...] [--device D ...] [--seeds N ...] [--design star|full]
[--out DIR] [--report-dir DIR] [--budget-s S] [--report-only] [--experiment-q Q ...]``

Runs the scene (:func:`warpdem.run.run`) at a grid of numerical settings, several times each
with other ``scene.seed`` values (other random fills), and reports for each setting the wall
time, the particle-steps and the error of the results that matter against a **reference**
setting (float64, the smallest ``numerics.dt_fraction`` of the grid, the stiffest contacts, the
longest window): the steady flow rate Q [m^2/s in 2D], the force-chain arch height and the
free-fall (acceleration) height [m] from result.json's ``arch`` block, and the settled bed
porosity. Axes:

* ``dt_fraction``: ``numerics.dt_fraction``, the step as a fraction of the critical step;
* ``stiffness_scale``: kn and kt of the particles and of every wall material multiplied by it
  (softer contacts: a larger critical step, so fewer steps for the same fraction);
* ``precision``: float32 | float64;
* ``window_s``: the measurement window, ``run.discharge_max_s = run.steady_skip_start_s +
  window_s`` (on a scene with ``run.reinject`` the flow is steady for that long; on a draining
  scene the window also ends at the drain cut);
* ``device``: cpu | cuda:0 (a device that is absent is recorded as refused).

Design ``star`` (default): the dt_fraction x stiffness_scale plane at the base precision,
window and device (the scene's own), plus each other precision, window and device alone at the
base point, plus the reference. ``full``: every combination of the five axes.

**Error rule.** For a metric x, a setting's error is e = (mean_x - mean_ref) / mean_ref over the
seeds that ran to a result; its statistical noise is sigma = sqrt(se^2 + se_ref^2) / |mean_ref|,
se = seed standard deviation / sqrt(n) (one seed: the run's own batch-means stderr). An error is
called discretisation error only when |e| > 2 sigma; otherwise it is reported as within noise.
A setting *meets* a target accuracy T when |e| + 2 sigma <= T for Q (the recommended default
per target is the cheapest one that does); where none does, the cheapest with |e| <= T is shown
as unresolved, with its noise.

Results are never lost: each (setting, seed) run appends one line to ``results.jsonl`` in the
study directory as it finishes (flushed and synced), a crashed, refused or blown-up run is a
result (status, error message), and a rerun of the same command skips the lines already there
(records of another scene configuration are ignored, matched by a fingerprint of the resolved
scene). ``--report-only`` re-renders ``report.md`` and ``accuracy.png`` from ``results.jsonl``.
The arch model (``model.arch.predict``) and Beverloo (``model.beverloo``) are timed here and
put on the same plot, against the reference DEM and, with ``--experiment-q``, against an
experiment. Exit status 0 when the study is complete, 3 when runs remain (``--budget-s``).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import os
import platform
import sys
import time
import timeit
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.config import Config, ConfigError, apply_overrides, default_config_path, load_config

#: metric name -> (result.json path of the value, path of its run stderr, label)
METRICS: dict[str, tuple[tuple[str, ...], tuple[str, ...] | None, str]] = {
    "q": (("flow_rate", "solid_rate"), ("flow_rate", "stderr", "solid_rate"), "flow rate Q"),
    "fc_height": (("arch", "force_chain_height_m"), ("arch", "force_chain_height_stderr_m"), "force-chain arch height"),
    "accel_height": (("arch", "accel_height_m"), ("arch", "accel_height_stderr_m"), "free-fall (acceleration) height"),
    "porosity": (("model", "porosity"), None, "settled bed porosity"),
}
RESULT_STATUSES = ("time_limit", "drained")  # runs with a steady flow rate to compare
TARGETS = (0.01, 0.05, 0.10)
NOISE_K = 2.0  # |e| > NOISE_K * sigma = discretisation error


# ------------------------------------------------------------------ settings and grid
@dataclass(frozen=True)
class Setting:
    """One point of the grid (the seed is separate: every setting runs with each seed)."""

    dt_fraction: float
    stiffness_scale: float
    precision: str
    window_s: float
    device: str

    @property
    def key(self) -> str:
        return (
            f"dt{self.dt_fraction:g}_k{self.stiffness_scale:g}_{self.precision}_w{self.window_s:g}_"
            f"{self.device.replace(':', '')}"
        )

    def overrides(self, cfg: Config) -> list[str]:
        """``--set`` overrides realising this setting on the scene ``cfg``."""
        s = self.stiffness_scale
        c = cfg.contact
        out = [
            f"numerics.dt_fraction={self.dt_fraction!r}",
            f'numerics.precision="{self.precision}"',
            f'numerics.device="{self.device}"',
            f"run.discharge_max_s={cfg.run.steady_skip_start_s + self.window_s!r}",
            f"contact.kn_N_m={c.kn_N_m * s!r}",
            f"contact.kt_N_m={c.kt_N_m * s!r}",
            f"contact.wall.kn_N_m={c.wall.kn_N_m * s!r}",
            f"contact.wall.kt_N_m={c.wall.kt_N_m * s!r}",
        ]
        for name, w in cfg.material.walls.items():
            out += [f"material.walls.{name}.kn_N_m={w.kn_N_m * s!r}", f"material.walls.{name}.kt_N_m={w.kt_N_m * s!r}"]
        return out

    def cost(self) -> float:
        """Relative cost: steps ~ window / dt, dt ~ dt_fraction sqrt(m / k)."""
        return self.window_s * math.sqrt(self.stiffness_scale) / self.dt_fraction

    def label(self) -> str:
        return (
            f"dt {self.dt_fraction:g}, k x{self.stiffness_scale:g}, {self.precision[-2:]}-bit, "
            f"window {self.window_s:g} s, {self.device}"
        )


@dataclass
class Grid:
    """The axes of an accuracy study; None = derived from the scene (see :func:`default_grid`)."""

    dt_fraction: tuple[float, ...] = (0.2, 0.1, 0.05, 0.02, 0.01)
    stiffness_scale: tuple[float, ...] = (1.0, 0.1, 0.01)
    precision: tuple[str, ...] = ("float32", "float64")
    window_s: tuple[float, ...] | None = None
    device: tuple[str, ...] | None = None
    seeds: tuple[int, ...] | None = None
    design: str = "star"

    def validate(self) -> None:
        def bad(key: str, value: Any, allowed: str) -> None:
            raise ConfigError("bad study axis", source="command line", key=key, value=value, allowed=allowed)

        for f in self.dt_fraction:
            if not (0.0 < f <= 1.0):
                bad("--dt-fraction", f, "numbers in (0, 1]")
        for s in self.stiffness_scale:
            if not (math.isfinite(s) and s > 0):
                bad("--stiffness", s, "positive factors on kn and kt")
        for p in self.precision:
            if p not in ("float32", "float64"):
                bad("--precision", p, "float32 | float64")
        for w in self.window_s or ():
            if not (math.isfinite(w) and w > 0):
                bad("--window-s", w, "positive times in s")
        for s in self.seeds or ():
            if s < 0:
                bad("--seeds", s, "integers >= 0")
        if self.design not in ("star", "full"):
            bad("--design", self.design, "star | full")
        for name in ("dt_fraction", "stiffness_scale", "precision"):
            if not getattr(self, name):
                bad(name, (), "at least one value")


def default_grid(quick: bool = False) -> Grid:
    """The default grid (``--quick``: 3 steps x 2 stiffnesses, two precisions, two windows, 2 seeds)."""
    if quick:
        return Grid(dt_fraction=(0.1, 0.05, 0.02), stiffness_scale=(1.0, 0.1), window_s=None, design="star")
    return Grid()


@dataclass
class Plan:
    """The settings to run, the base point and the reference, for one scene."""

    base: Setting
    reference: Setting
    settings: list[Setting]
    seeds: tuple[int, ...]
    grid: Grid


def make_plan(cfg: Config, grid: Grid, quick: bool = False) -> Plan:
    """Expand the grid on the scene ``cfg`` into the list of settings (reference first)."""
    grid.validate()
    base_window = cfg.run.discharge_max_s - cfg.run.steady_skip_start_s
    if base_window <= 0:
        raise ConfigError(
            "the scene has no measurement window",
            key="run.discharge_max_s",
            value=cfg.run.discharge_max_s,
            allowed=f"> run.steady_skip_start_s = {cfg.run.steady_skip_start_s}",
        )
    windows = grid.window_s or (
        (0.5 * base_window, base_window) if quick else (0.5 * base_window, base_window, 2.0 * base_window)
    )
    devices = grid.device or (_scene_device(cfg),)
    seeds = grid.seeds or tuple(cfg.scene.seed + i for i in range(2 if quick else 3))
    scene_dt = cfg.numerics.dt_fraction or 0.05

    def pick(scene_value, axis):  # the scene's value if the axis has it, else the axis value closest to it
        if scene_value in axis:
            return scene_value
        if isinstance(scene_value, str):
            return axis[0]
        return min(axis, key=lambda v: abs(math.log(v / scene_value)))

    base = Setting(
        dt_fraction=pick(scene_dt, grid.dt_fraction),
        stiffness_scale=pick(1.0, grid.stiffness_scale),
        precision=pick(cfg.numerics.precision, grid.precision),
        window_s=pick(base_window, windows),
        device=devices[0],
    )
    reference = Setting(
        dt_fraction=min(grid.dt_fraction),
        stiffness_scale=max(grid.stiffness_scale),
        precision="float64",
        window_s=max(windows),
        device=devices[0],
    )
    if grid.design == "full":
        pts = [
            Setting(*c)
            for c in itertools.product(grid.dt_fraction, grid.stiffness_scale, grid.precision, windows, devices)
        ]
    else:
        pts = [replace(base, dt_fraction=f, stiffness_scale=s) for f in grid.dt_fraction for s in grid.stiffness_scale]
        pts += [replace(base, precision=p) for p in grid.precision]
        pts += [replace(base, window_s=w) for w in windows]
        pts += [replace(base, device=d) for d in devices]
    seen: set[str] = {reference.key}
    settings = [reference]
    for p in sorted(pts, key=Setting.cost):
        if p.key not in seen:
            seen.add(p.key)
            settings.append(p)
    return Plan(base=base, reference=reference, settings=settings, seeds=seeds, grid=grid)


def _scene_device(cfg: Config) -> str:
    d = cfg.numerics.device
    if d == "auto":
        from warpdem.run import resolve_device

        return resolve_device(d)
    return "cuda:0" if d == "cuda" else d


def fingerprint(scene: str | Path, base_overrides: Sequence[str], cfg: Config) -> str:
    """Short hash of the scene file's tables with the base overrides applied, what the study
    varies (the Setting's keys, the seed) set to fixed values and the output table left out: equal
    for every run of one study, and unchanged by new defaults of the config schema."""
    import tomllib

    norm = Setting(dt_fraction=0.05, stiffness_scale=1.0, precision="float64", window_s=1.0, device="cpu")
    raw = tomllib.loads(Path(scene).read_text())
    data = apply_overrides(raw, [*base_overrides, *norm.overrides(cfg), "scene.seed=0"])
    data.pop("output", None)
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


# ------------------------------------------------------------------ one run
def _get(d: dict, path: Sequence[str]) -> Any:
    for p in path:
        if not isinstance(d, dict):
            return None
        d = d.get(p)  # type: ignore[assignment]
    return d


def run_one(
    scene: str | Path, base_overrides: Sequence[str], cfg: Config, setting: Setting, seed: int, run_dir: Path
) -> dict[str, Any]:
    """Run one (setting, seed); never raises for a refused or failed run: returns its record."""
    from warpdem.run import run

    rec: dict[str, Any] = {"key": setting.key, "seed": seed, "setting": asdict(setting), "status": None, "error": None}
    overrides = [
        *base_overrides,
        *setting.overrides(cfg),
        f"scene.seed={seed}",
        f"output.dir={json.dumps(str(run_dir))}",
        "output.quiet=true",
        "output.progress=false",
    ]
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rcfg = load_config(scene, overrides)
            res = run(rcfg, quiet=True)
            d = res.to_dict()
        except Exception as exc:
            rec.update(_classify(exc))
            d = None
    rec["wall_total_s"] = time.perf_counter() - t0
    rec["load_avg_1min"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    rec["warnings"] = sorted({str(w.message).split(" at t =")[0] for w in caught})[:5]
    if d is None:
        rec["wall_s"] = rec["wall_total_s"]
        return rec
    rec.update(
        status=d["status"],
        wall_s=d["wall_s"],
        steps=d["steps"],
        particles=d["particles"],
        dt_s=d["dt_s"],
        device_name=d["device"],
        particle_steps=d["particles"] * d["steps"],
        clog_time_s=_get(d, ("flow", "clog_time_s")),
        note=d.get("note", ""),
        flow_window_s=_get(d, ("flow_rate", "window_s")),
        window_events=_get(d, ("flow_rate", "window_events")),
    )
    if d["status"] == "interrupted":
        rec["status"] = "interrupted"
    for name, (vpath, epath, _) in METRICS.items():
        v = _get(d, vpath)
        if name == "porosity" and _get(d, ("model", "porosity_source")) != "measured settled bed above the orifice":
            v = None
        rec[name] = v
        rec[name + "_se"] = _get(d, epath) if epath else None
    rec["model"] = {k: _get(d, ("model", k)) for k in ("d_m", "D_m", "friction_angle_deg", "porosity")}
    rec["max_overlap_over_d"] = _max_overlap(run_dir)
    return rec


def _classify(exc: BaseException) -> dict[str, str]:
    """Status and message of a run that raised: ``refused`` for a ValueError (ConfigError,
    SceneError: the setting is not allowed), ``failed`` otherwise (SimulationError from the guard,
    anything else). An UnboundLocalError raised while cleaning up after another exception (the
    run loop's ``finally``) is reported as that original exception, which it would hide."""
    orig = exc
    if isinstance(exc, UnboundLocalError) and exc.__context__ is not None:
        orig = exc.__context__
    status = "refused" if isinstance(orig, ValueError) else "failed"
    return {"status": status, "error": f"{type(orig).__name__}: {orig}"}


def _max_overlap(run_dir: Path) -> float | None:
    import csv

    p = run_dir / "series.csv"
    if not p.exists():
        return None
    with open(p, newline="") as fh:
        vals = [float(r["max_overlap_over_d"]) for r in csv.DictReader(fh) if r.get("max_overlap_over_d")]
    return max(vals) if vals else None


# ------------------------------------------------------------------ the results file
def read_results(path: Path, fp: str | None = None) -> tuple[list[dict[str, Any]], int]:
    """Records of ``results.jsonl`` (a torn last line is skipped); with ``fp``, only those of that
    scene fingerprint. Returns (records, number ignored)."""
    if not path.exists():
        return [], 0
    out, ignored = [], 0
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            ignored += 1
            continue
        if fp is not None and rec.get("fingerprint") != fp:
            ignored += 1
            continue
        out.append(rec)
    last = {(r["key"], r["seed"]): r for r in out}  # a retried run supersedes its earlier record
    return list(last.values()), ignored


def append_result(path: Path, rec: dict[str, Any]) -> None:
    with open(path, "a") as fh:
        fh.write(json.dumps(rec, default=_json_default) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


# ------------------------------------------------------------------ statistics
@dataclass
class Stat:
    """A metric over the seeds of one setting: mean, standard error of the mean, n."""

    mean: float | None
    se: float | None
    n: int


def metric_stat(recs: list[dict[str, Any]], name: str) -> Stat:
    vals = [(r[name], r.get(name + "_se")) for r in recs if r.get(name) is not None and math.isfinite(r[name])]
    if not vals:
        return Stat(None, None, 0)
    x = np.array([v for v, _ in vals], dtype=float)
    if x.size >= 2:
        return Stat(float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size)), x.size)
    se = vals[0][1]
    return Stat(float(x[0]), float(se) if se is not None else None, 1)


@dataclass
class PointSummary:
    setting: Setting
    records: list[dict[str, Any]]
    ok: list[dict[str, Any]]
    stats: dict[str, Stat]
    errors: dict[str, tuple[float | None, float | None]] = field(default_factory=dict)  # (e, sigma)
    cost_s: float = float("nan")  # the time the comparisons use [s] (see summarize's time_basis)

    @property
    def wall_s(self) -> float:
        """Median wall time per run over the seeds [s] (the median: robust to a run slowed by
        other work on the machine)."""
        use = self.ok or self.records
        return float(np.median([r["wall_s"] for r in use])) if use else float("nan")

    @property
    def particle_steps(self) -> float | None:
        v = [r["particle_steps"] for r in self.ok if r.get("particle_steps")]
        return float(np.mean(v)) if v else None

    @property
    def dt_s(self) -> float | None:
        v = [r["dt_s"] for r in self.records if r.get("dt_s")]
        return v[0] if v else None

    def status_text(self) -> str:
        n = len(self.records)
        if len(self.ok) == n:
            return f"ok {n}/{n}"
        bad = sorted(
            {r["status"] if r["status"] not in RESULT_STATUSES else "no rate" for r in self.records if r not in self.ok}
        )
        return f"ok {len(self.ok)}/{n} ({', '.join(bad)})"

    def verdict(self, name: str) -> str:
        e, s = self.errors.get(name, (None, None))
        if e is None:
            return "-"
        if s is None or s == 0:
            return "disc." if e != 0 else "-"
        return "disc." if abs(e) > NOISE_K * s else "noise"

    def meets(self, target: float, names: Iterable[str] = ("q",)) -> tuple[bool, bool]:
        """(proven: |e| + 2 sigma <= target for every metric, estimate: |e| <= target for every metric)."""
        proven = estimate = True
        any_metric = False
        for n in names:
            e, s = self.errors.get(n, (None, None))
            if e is None:
                if n == "q":
                    return False, False
                continue
            any_metric = True
            estimate &= abs(e) <= target
            proven &= abs(e) + NOISE_K * (s or 0.0) <= target
        return proven and any_metric, estimate and any_metric


def summarize(
    plan: Plan, records: list[dict[str, Any]], time_basis: str = "wall"
) -> tuple[PointSummary | None, list[PointSummary]]:
    """Per-setting summaries (those with at least one record) and errors against the reference.

    ``time_basis``: "wall" (cost = median wall time per run) or "best-rate" (cost = particle-steps
    / the best particle-steps per second any run of the same precision and device reached in this
    study: the run time on an unloaded machine, for a machine shared with other work)."""
    by_key: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_key.setdefault(r["key"], []).append(r)
    points = []
    for s in plan.settings:
        recs = [r for r in by_key.get(s.key, []) if r["seed"] in plan.seeds]
        if not recs:
            continue
        ok = [r for r in recs if r["status"] in RESULT_STATUSES and r.get("q") is not None]
        points.append(PointSummary(s, recs, ok, {m: metric_stat(ok, m) for m in METRICS}))
    best: dict[tuple[str, str], float] = {}
    for p in points:
        for r in p.ok:
            k = (p.setting.precision, p.setting.device)
            best[k] = max(best.get(k, 0.0), r["particle_steps"] / r["wall_s"])
    for p in points:
        rate = best.get((p.setting.precision, p.setting.device))
        use_rate = time_basis == "best-rate" and rate and p.particle_steps
        p.cost_s = p.particle_steps / rate if use_rate else p.wall_s
    ref = next((p for p in points if p.setting == plan.reference), None)
    if ref is not None:
        for p in points:
            for m in METRICS:
                a, b = p.stats[m], ref.stats[m]
                if a.mean is None or b.mean is None or b.mean == 0:
                    p.errors[m] = (None, None)
                    continue
                e = (a.mean - b.mean) / b.mean
                if a.se is None or b.se is None:
                    sig = None
                else:
                    sig = (
                        math.sqrt(a.se**2 + b.se**2) / abs(b.mean)
                        if p is not ref
                        else math.sqrt(2) * b.se / abs(b.mean)
                    )
                p.errors[m] = (e, sig)
    return ref, points


def pareto(points: list[PointSummary], ref: PointSummary | None = None, metric: str = "q") -> list[PointSummary]:
    """Settings (other than the reference) not dominated in (wall time, |error|): nothing else is
    both faster and more accurate."""
    cand = [
        p
        for p in points
        if p is not ref and p.errors.get(metric, (None,))[0] is not None and p.ok and len(p.ok) == len(p.records)
    ]
    cand.sort(key=lambda p: (p.cost_s, abs(p.errors[metric][0])))
    front, best = [], math.inf
    for p in cand:
        e = abs(p.errors[metric][0])
        if e < best:
            front.append(p)
            best = e
    return front


def recommend(points: list[PointSummary], ref: PointSummary | None) -> list[dict[str, Any]]:
    """For each target accuracy, the cheapest setting that meets it (Q alone, and all metrics)."""
    cand = [p for p in points if p is not ref and p.ok and len(p.ok) == len(p.records)]
    out = []
    for t in TARGETS:
        row: dict[str, Any] = {"target": t}
        for tag, names in (("q", ("q",)), ("all", tuple(METRICS))):
            proven = sorted((p for p in cand if p.meets(t, names)[0]), key=lambda p: p.cost_s)
            est = sorted((p for p in cand if p.meets(t, names)[1]), key=lambda p: p.cost_s)
            if proven:
                row[tag] = (proven[0], "meets")
            elif est:
                row[tag] = (est[0], "unresolved")
            else:
                row[tag] = (None, "none")
        out.append(row)
    return out


# ------------------------------------------------------------------ analytical models
@dataclass
class ModelPoint:
    name: str
    q: float | None
    time_s: float
    err_ref: float | None
    err_exp: float | None
    inputs: dict[str, float]


def time_call(fn, *args, **kwargs) -> float:
    """Best-of-5 time of one call [s] (timeit, 50 calls per repeat)."""
    t = timeit.Timer(lambda: fn(*args, **kwargs))
    return min(t.repeat(repeat=5, number=50)) / 50


def model_points(ref: PointSummary | None, experiment: dict[str, float] | None) -> list[ModelPoint]:
    """Arch model (closure A, Eq. 5 and Eq. 6) and Beverloo, timed here: at the reference run's
    grains, slot and measured porosity (error vs the reference DEM Q); with ``experiment``, also at
    the experiment's inputs (error vs its measured Q)."""
    from model import arch as am
    from model import beverloo

    out: list[ModelPoint] = []
    cases = []
    if ref is not None and ref.ok:
        m = ref.ok[0]["model"]
        por = ref.stats["porosity"].mean or m["porosity"]
        cases.append(("DEM inputs", dict(d=m["d_m"], D=m["D_m"], phi=m["friction_angle_deg"], eps=por)))
    if experiment:
        cases.append(
            (
                "experiment inputs",
                dict(
                    d=experiment["d_m"],
                    D=experiment["D_m"],
                    phi=experiment["friction_angle_deg"],
                    eps=experiment["porosity"],
                ),
            )
        )
    q_ref = ref.stats["q"].mean if ref is not None else None
    q_exp = experiment["q_m2_s"] if experiment else None
    for where, c in cases:
        r = am.predict(c["d"], c["D"], c["phi"], c["eps"])
        t_model = time_call(am.predict, c["d"], c["D"], c["phi"], c["eps"])
        t_bev = time_call(beverloo.beverloo_slot, c["d"], c["D"], c["eps"])
        qb = float(beverloo.beverloo_slot(c["d"], c["D"], c["eps"]))
        for name, q, t in (
            ("arch model Eq. 5", r.Q_eq5, t_model),
            ("arch model Eq. 6", r.Q_eq6, t_model),
            ("Beverloo", qb, t_bev),
        ):

            def rel(x, y):
                return (x - y) / y if (x is not None and y) else None

            is_exp = where == "experiment inputs"
            out.append(
                ModelPoint(
                    f"{name} ({where})", q, t, None if is_exp else rel(q, q_ref), rel(q, q_exp) if is_exp else None, c
                )
            )
    return out


# ------------------------------------------------------------------ report
def _pct(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{100 * x:+.{digits}f} %"


def _fmt_err(p: PointSummary, m: str) -> str:
    e, s = p.errors.get(m, (None, None))
    if e is None:
        return "-"
    txt = f"{100 * e:+.1f}"
    if s is not None:
        txt += f" ± {100 * s:.1f}"
    return txt + (" *" if p.verdict(m) == "disc." else "")


def render_report(
    plan: Plan,
    records: list[dict[str, Any]],
    *,
    scene: str,
    report_dir: Path,
    command: str,
    experiment: dict[str, float] | None = None,
    remaining: int = 0,
    time_basis: str = "wall",
) -> Path:
    """Write ``report.md`` and ``accuracy.png`` (if matplotlib is there) into ``report_dir``."""
    report_dir.mkdir(parents=True, exist_ok=True)
    ref, points = summarize(plan, records, time_basis)
    mpts = model_points(ref, experiment)
    front = pareto(points, ref)
    png = report_dir / "accuracy.png"
    xlabel = "wall time per run [s]" if time_basis == "wall" else "run time [s] at the best rate seen (see report)"
    try:  # a plotting problem must never cost the report
        plotted = plot(
            points,
            ref,
            front,
            mpts,
            png,
            title=f"{Path(scene).stem}: flow-rate error against run time",
            xlabel=xlabel,
            base=plan.base,
        )
    except Exception as exc:
        warnings.warn(f"accuracy plot not written: {exc}", RuntimeWarning, stacklevel=2)
        plotted = False
    devices = sorted({r.get("device_name", r["setting"]["device"]) for r in records})
    L: list[str] = []
    L.append(f"# Accuracy against run time: `{Path(scene).name}`\n")
    L.append(
        f"Regenerate: `{command}` (runs only what its study directory lacks; add `--report-only` to re-render "
        "from the recorded `results.jsonl`, e.g. `--out` pointing at a folder holding the copy next to this report)."
    )
    L.append("")
    L.append(
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, devices {', '.join(devices) or '-'}; "
        f"{len(records)} runs recorded"
        + (f", **{remaining} still to run** (rerun the command)" if remaining else "")
        + ".\n"
    )
    r = plan.reference
    L.append(
        f"Reference: {r.label()} (float64, smallest dt, stiffest contacts, longest window), seeds "
        f"{', '.join(map(str, plan.seeds))}. Every setting runs with each seed (another random fill).\n"
    )
    if ref is not None and ref.ok:
        q = ref.stats["q"]
        parts = [f"Q = {q.mean:.4g} ± {q.se or 0:.2g} m^2/s"]
        for m, unit, f in (("fc_height", "mm", 1e3), ("accel_height", "mm", 1e3)):
            s = ref.stats[m]
            if s.mean is not None:
                parts.append(f"{METRICS[m][2]} {s.mean * f:.2f} ± {(s.se or 0) * f:.2f} {unit}")
        s = ref.stats["porosity"]
        if s.mean is not None:
            parts.append(f"porosity {s.mean:.4f} ± {s.se or 0:.4f}")
        L.append(f"Reference results (mean ± standard error over {len(ref.ok)} seeds): " + "; ".join(parts) + ".\n")
    else:
        L.append("**The reference has no result yet: errors cannot be computed.**\n")
    loads = [r["load_avg_1min"] for r in records if r.get("load_avg_1min") is not None]
    rates = {}
    for p in points:
        for r in p.ok:
            k = f"{p.setting.precision} on {p.setting.device}"
            rates[k] = max(rates.get(k, 0.0), r["particle_steps"] / r["wall_s"])
    if time_basis == "best-rate":
        L.append(
            "Run time: particle-steps (initial grains x steps) / the best particle-steps per second any run of the "
            "same precision and device reached here ("
            + ", ".join(f"{k}: {v:.3g}/s" for k, v in sorted(rates.items()))
            + "): the machine was shared (1-min load average "
            + (f"{min(loads):.1f}-{max(loads):.1f}" if loads else "unknown")
            + f" on {os.cpu_count()} cores), so the measured wall times (median over seeds, listed too) are inflated"
            " by other work and vary up to 4x between seeds of one setting. Pareto front and recommendations use the"
            " best-rate time.\n"
        )
    elif loads:
        L.append(f"1-min load average during the runs: {min(loads):.1f}-{max(loads):.1f} on {os.cpu_count()} cores.\n")
    L.append(
        "Error rule: e = (mean - mean_ref) / mean_ref over the seeds; ± is the combined statistical noise "
        "sigma = sqrt(se^2 + se_ref^2) / |mean_ref| (se: seed spread / sqrt(n); one seed: the run's batch-means "
        f"stderr). `*` marks a discretisation error (|e| > {NOISE_K:g} sigma); the rest is within noise. Errors "
        "in %. Packing fraction error = -porosity error x porosity / (1 - porosity).\n"
    )
    if plotted:
        L.append(f"![error against wall time]({png.name})\n")
    tcol = "time s (best rate)" if time_basis == "best-rate" else "wall s"
    L.append(
        f"| setting | status | {tcol} | wall s (median) | particle-steps | dt s | max overlap / d | Q | "
        "force-chain S | free-fall S | porosity |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for p in sorted(points, key=lambda p: p.cost_s):
        tag = " (reference)" if p is ref else (" (Pareto)" if p in front else "")
        ov = [r["max_overlap_over_d"] for r in p.ok if r.get("max_overlap_over_d") is not None]
        cells = [
            f"{p.setting.label()}{tag}",
            p.status_text(),
            f"{p.cost_s:.3g}",
            f"{p.wall_s:.3g}",
            f"{p.particle_steps:.3g}" if p.particle_steps else "-",
            f"{p.dt_s:.3g}" if p.dt_s else "-",
            f"{max(ov):.3g}" if ov else "-",
            *(_fmt_err(p, m) for m in METRICS),
        ]
        L.append("| " + " | ".join(cells) + " |")
    L.append("")
    L.append("## Recommended settings\n")
    L.append(
        "The cheapest setting whose error meets the target: `meets` = |e| + 2 sigma <= target (resolved "
        "against the noise); `unresolved` = only the estimate |e| is below the target, the noise is not.\n"
    )
    L.append("| target | flow rate Q | all four metrics |")
    L.append("|---|---|---|")
    for row in recommend(points, ref):
        cells = []
        for tag in ("q", "all"):
            p, how = row[tag]
            if p is None:
                cells.append("none in the grid (use the reference)")
            else:
                e, s = p.errors["q"]
                cells.append(
                    f"{p.setting.label()} ({how}; {p.cost_s:.3g} s; Q error {_pct(e)} ± {100 * (s or 0):.1f} %)"
                )
        L.append(f"| {100 * row['target']:.0f} % | {cells[0]} | {cells[1]} |")
    L.append("")
    if mpts:
        L.append("## Analytical models (timed here)\n")
        L.append(
            "| method | inputs (d, D, friction angle, porosity) | Q m^2/s | time per call | error vs reference DEM "
            "| error vs experiment |"
        )
        L.append("|---|---|---|---|---|---|")
        for m in mpts:
            c = m.inputs
            L.append(
                f"| {m.name} | {c['d'] * 1e3:.3g} mm, {c['D'] * 1e3:.3g} mm, {c['phi']:.3g} deg, {c['eps']:.3g} | "
                f"{m.q:.4g} | {m.time_s * 1e6:.3g} µs | {_pct(m.err_ref)} | {_pct(m.err_exp)} |"
            )
        if experiment:
            L.append(
                f"\nExperiment: Q = {experiment['q_m2_s']:.4g} m^2/s (given with --experiment-q; the seed paper's "
                "Table 1 row 1, Mamtani, is 6.22e-3)."
            )
            if ref is not None and ref.ok:
                e = (ref.stats["q"].mean - experiment["q_m2_s"]) / experiment["q_m2_s"]
                L.append(f"The reference DEM is {_pct(e)} off the experiment ({ref.cost_s:.3g} s per run).")
        L.append("")
    bad = [r for r in records if r["status"] not in RESULT_STATUSES or r.get("q") is None]
    if bad:
        L.append("## Runs without a flow rate\n")
        L.append("| setting | seed | status | message |")
        L.append("|---|---|---|---|")
        for r in bad:
            msg = (
                r.get("error")
                or (f"clogged at t = {r['clog_time_s']:.3g} s" if r.get("clog_time_s") else "")
                or (r.get("note", "")[-200:])
            )
            msg = msg.replace("|", "/").replace("\n", " ")[:300]
            L.append(f"| {Setting(**r['setting']).label()} | {r['seed']} | {r['status']} | {msg} |")
        L.append("")
    md = report_dir / "report.md"
    md.write_text("\n".join(L) + "\n")
    return md


def plot(
    points, ref, front, mpts, path: Path, title: str, xlabel: str = "wall time per run [s]", base: Setting | None = None
) -> bool:
    """Log-log |error| vs wall time: DEM settings (colour = stiffness, marker = precision, hollow =
    within noise), the Pareto front, the analytical models at their call time. False without
    matplotlib or data."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    pts = [p for p in points if p is not ref and p.errors.get("q", (None,))[0] is not None]
    if not pts and not mpts:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    ax = axes[0]
    ks = sorted({p.setting.stiffness_scale for p in points}, reverse=True)
    colors = dict(zip(ks, plt.cm.viridis(np.linspace(0, 0.85, max(len(ks), 1))), strict=False))
    markers = {"float32": "o", "float64": "s"}
    floor = 1e-4
    for p in pts:
        e, s = p.errors["q"]
        y = max(abs(e), floor)
        c = colors[p.setting.stiffness_scale]
        hollow = p.verdict("q") == "noise"
        ax.errorbar(
            p.cost_s,
            y,
            yerr=[[min(s or 0, y - floor * 0.999)], [s or 0]],
            fmt=markers[p.setting.precision],
            color=c,
            mfc="none" if hollow else c,
            ms=7,
            capsize=2,
            lw=0.8,
        )
        tag = f"{p.setting.dt_fraction:g}"
        if base is not None and p.setting.window_s != base.window_s:
            tag += f", {p.setting.window_s:g} s window"
        if base is not None and p.setting.device != base.device:
            tag += f", {p.setting.device}"
        ax.annotate(tag, (p.cost_s, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
    if front:
        fx = [p.cost_s for p in front]
        fy = [max(abs(p.errors["q"][0]), floor) for p in front]
        ax.step(fx, fy, where="post", color="crimson", lw=1.2, label="Pareto front (DEM)")
    for m in mpts:
        e = m.err_exp if m.err_exp is not None else m.err_ref
        if e is None:
            continue
        mk = "*" if "Beverloo" not in m.name else "P"
        ax.plot(
            m.time_s,
            max(abs(e), floor),
            mk,
            ms=11,
            color="tab:orange" if m.err_exp is not None else "tab:red",
            label=f"{m.name}: vs {'experiment' if m.err_exp is not None else 'reference DEM'}",
        )
    if ref is not None and ref.ok:
        ax.axvline(ref.cost_s, color="0.5", ls=":", lw=1)
        ax.text(
            ref.cost_s,
            0.98,
            " reference run",
            rotation=90,
            va="top",
            fontsize=7,
            color="0.4",
            transform=ax.get_xaxis_transform(),
        )
    for t in TARGETS:
        ax.axhline(t, color="0.8", lw=0.8, zorder=0)
    for k, c in colors.items():
        ax.plot([], [], "o", color=c, label=f"DEM, stiffness x{k:g} (label: dt fraction)")
    ax.plot([], [], "o", mfc="none", color="0.3", label="hollow: within noise (|e| <= 2 sigma)")
    ax.plot([], [], "s", color="0.3", label="square: float64")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel + " (models: per call)")
    ax.set_ylabel("|relative error of Q|")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=6.5, loc="lower left")
    ax = axes[1]
    mk = {
        "fc_height": ("^", "force-chain arch height"),
        "accel_height": ("v", "free-fall height"),
        "porosity": ("D", "porosity"),
    }
    for m, (marker, lab) in mk.items():
        xs, ys = [], []
        for p in pts:
            e, _ = p.errors.get(m, (None, None))
            if e is not None:
                xs.append(p.cost_s)
                ys.append(max(abs(e), floor))
        ax.plot(xs, ys, marker, ls="none", label=lab, alpha=0.8)
    for t in TARGETS:
        ax.axhline(t, color="0.8", lw=0.8, zorder=0)
    if pts:
        ax.set_xscale("log")
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no DEM results yet", ha="center", transform=ax.transAxes)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("|relative error|")
    ax.set_title("other results against the reference", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# ------------------------------------------------------------------ the study loop
def run_study(
    scene: str | Path,
    grid: Grid,
    *,
    out_dir: Path,
    base_overrides: Sequence[str] = (),
    quick: bool = False,
    budget_s: float | None = None,
    report_dir: Path | None = None,
    experiment: dict[str, float] | None = None,
    show: bool = True,
    report_only: bool = False,
    retry_failed: bool = False,
    time_basis: str = "wall",
    command: str = "",
) -> tuple[int, Path]:
    """Run what is missing of the study, then write the report. Returns (runs remaining, report path)."""
    cfg = load_config(scene, list(base_overrides))
    plan = make_plan(cfg, grid, quick)
    fp = fingerprint(scene, base_overrides, cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = out_dir / "results.jsonl"
    records, ignored = read_results(results, fp)
    if ignored and show:
        print(f"{results}: {ignored} records of another scene configuration (or torn lines) ignored", file=sys.stderr)
    redo = ("failed", "refused") if retry_failed else ()
    done = {(r["key"], r["seed"]) for r in records if r["status"] not in ("interrupted", *redo)}
    todo = [(s, seed) for s in plan.settings[:1] for seed in plan.seeds]
    todo += [(s, seed) for seed in plan.seeds for s in plan.settings[1:]]
    todo = [(s, seed) for s, seed in todo if (s.key, seed) not in done]
    if not report_only and todo:
        _warm_up(scene, base_overrides, cfg, {(s.precision, s.device) for s, _ in todo}, out_dir)
        t0 = time.perf_counter()
        prog = _progress(show, len(todo))
        try:
            for i, (s, seed) in enumerate(list(todo)):
                if budget_s is not None and time.perf_counter() - t0 > budget_s:
                    break
                if prog is not None:
                    prog[0].update(prog[1], description=f"{s.label()}, seed {seed}")
                rec = run_one(scene, base_overrides, cfg, s, seed, out_dir / "runs" / s.key / f"seed{seed}")
                if rec["status"] == "interrupted":
                    raise KeyboardInterrupt
                rec["fingerprint"] = fp
                append_result(results, rec)
                records = [r for r in records if (r["key"], r["seed"]) != (s.key, seed)] + [rec]
                todo[i] = None  # type: ignore[call-overload]
                if prog is not None:
                    prog[0].advance(prog[1])
                elif show:
                    print(f"[{i + 1}/{len(todo)}] {s.label()}, seed {seed}: {rec['status']} ({rec['wall_s']:.1f} s)")
        finally:
            if prog is not None:
                prog[0].stop()
        todo = [t for t in todo if t is not None]
    remaining = 0 if report_only else len(todo)
    if report_only:
        remaining = sum(1 for s in plan.settings for seed in plan.seeds if (s.key, seed) not in done)
    rdir = report_dir or out_dir
    rdir.mkdir(parents=True, exist_ok=True)
    if rdir.resolve() != out_dir.resolve():
        (rdir / "results.jsonl").write_text("".join(json.dumps(r, default=_json_default) + "\n" for r in records))
    md = render_report(
        plan,
        records,
        scene=str(scene),
        report_dir=rdir,
        command=command,
        experiment=experiment,
        remaining=remaining,
        time_basis=time_basis,
    )
    return remaining, md


def _warm_up(scene, base_overrides, cfg: Config, combos: set[tuple[str, str]], out_dir: Path) -> None:
    """Build the kernels of each (precision, device) once, so no timed run pays the compile."""
    from warpdem.run import build_simulation

    for prec, dev in sorted(combos):
        try:
            c = load_config(
                scene,
                [
                    *base_overrides,
                    f'numerics.precision="{prec}"',
                    f'numerics.device="{dev}"',
                    f"output.dir={json.dumps(str(out_dir / 'warmup'))}",
                ],
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sim, _ = build_simulation(c)
                sim.advance(2, store=True)
        except Exception:  # the run itself records why this combination cannot run
            pass


def _progress(show: bool, total: int):
    if not show:
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    bar.start()
    return bar, bar.add_task("study", total=total)


# ------------------------------------------------------------------ CLI
def add_parser(sub) -> None:
    from warpdem.cli import nonnegative_float

    p = sub.add_parser(
        "study", help="studies over many runs (accuracy: error against run time)", description=__doc__.split("\n\n")[0]
    )
    ss = p.add_subparsers(dest="study", metavar="STUDY")
    a = ss.add_parser(
        "accuracy",
        help="error of Q, arch heights and porosity against wall time over a grid",
        description=__doc__.split("\n\n", 1)[1].split("\n\n")[0],
    )
    a.add_argument("scene", nargs="?", help="scene TOML (default: configs/hopper2d_seed.toml)")
    a.add_argument("--quick", action="store_true", help="a small grid (dt 0.1 0.05 0.02, stiffness 1 0.1, 2 seeds)")
    a.add_argument("--dt-fraction", type=float, nargs="+", help="numerics.dt_fraction values [0.2 0.1 0.05 0.02 0.01]")
    a.add_argument("--stiffness", type=float, nargs="+", help="factors on kn, kt of grains and walls [1 0.1 0.01]")
    a.add_argument("--precision", nargs="+", help="float32 float64 [both]")
    a.add_argument(
        "--window-s", type=float, nargs="+", help="measurement windows [s] (default: 0.5x 1x 2x the scene's)"
    )
    a.add_argument("--device", nargs="+", help="devices, the first is the base (default: the scene's)")
    a.add_argument("--seeds", type=int, nargs="+", help="scene.seed values (default: the scene's and the next 2)")
    a.add_argument("--design", choices=("star", "full"), help="star [default] | full (every combination)")
    a.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene value for every run (repeatable)",
    )
    a.add_argument("--out", help="study directory (results.jsonl, runs/) [runs/study_accuracy/<scene>]")
    a.add_argument("--report-dir", help="where report.md, accuracy.png and a copy of results.jsonl go [--out]")
    a.add_argument("--budget-s", type=nonnegative_float,
                   help="start no new run after this many seconds (rerun to continue)")
    a.add_argument("--report-only", action="store_true", help="re-render the report from results.jsonl, run nothing")
    a.add_argument("--experiment-q", type=float, help="measured Q [m^2/s] to compare the models with (seed: 6.22e-3)")
    a.add_argument(
        "--experiment-inputs",
        type=float,
        nargs=4,
        metavar=("D_M", "APERTURE_M", "PHI_DEG", "POROSITY"),
        help="the experiment's grain diameter, slot, friction angle, porosity (seed: 0.00227 0.025 25.3 0.35)",
    )
    a.add_argument("--retry-failed", action="store_true", help="run again the runs recorded as failed or refused")
    a.add_argument(
        "--time-basis",
        choices=("wall", "best-rate"),
        default="wall",
        help="run time compared: wall (median per run) | best-rate (particle-steps / best rate seen: shared machines)",
    )
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=main)
    p.set_defaults(func=lambda args: p.print_help() or 2)


def main(args: argparse.Namespace) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    scene = args.scene or default_config_path()
    grid = default_grid(args.quick)
    for name, attr in (
        ("dt_fraction", "dt_fraction"),
        ("stiffness_scale", "stiffness"),
        ("precision", "precision"),
        ("window_s", "window_s"),
        ("device", "device"),
        ("seeds", "seeds"),
        ("design", "design"),
    ):
        v = getattr(args, attr)
        if v is not None:
            setattr(grid, name, tuple(v) if isinstance(v, list) else v)
    experiment = None
    if args.experiment_q is not None:
        if args.experiment_inputs is None:
            print(
                "warpdem study accuracy: --experiment-q needs --experiment-inputs D_M APERTURE_M PHI_DEG POROSITY",
                file=sys.stderr,
            )
            return 2
        d, D, phi, eps = args.experiment_inputs
        experiment = {"q_m2_s": args.experiment_q, "d_m": d, "D_m": D, "friction_angle_deg": phi, "porosity": eps}
    out = Path(args.out) if args.out else Path("runs/study_accuracy") / Path(scene).stem
    argv = [a for a in sys.argv[1:] if a not in ("--report-only", "--quiet", "--retry-failed")]
    command = "warpdem " + " ".join(argv) if argv[:1] == ["study"] else "warpdem study accuracy ..."
    try:
        remaining, md = run_study(
            scene,
            grid,
            out_dir=out,
            base_overrides=args.overrides,
            quick=args.quick,
            budget_s=args.budget_s,
            report_dir=Path(args.report_dir) if args.report_dir else None,
            experiment=experiment,
            show=not args.quiet,
            report_only=args.report_only,
            retry_failed=args.retry_failed,
            time_basis=args.time_basis,
            command=command,
        )
    except (ConfigError, FileNotFoundError) as exc:
        print(f"warpdem study accuracy: {exc}", file=sys.stderr)
        return 2
    print(f"report: {md}" + (f"; {remaining} runs remain: rerun the same command to continue" if remaining else ""))
    return 3 if remaining else 0
