"""The combined sweep table: one row per run, read back from the run directories.

Columns (``COLUMNS``; empty where a run has no value): ``point`` (run directory name),
``index``, ``repeat``, ``scene.seed``, one column per swept or linked parameter (its key path),
``D_over_d`` (the model's D / d), then values copied from ``result.json`` under their dotted
paths there (``flow.q_m2_s`` is ``result["flow"]["q_m2_s"]``): status; DEM flow rate (solid
area rate per unit slot length in 2D [m^2/s]) with its batch-means standard error, the mass and
particle rates; the three arch heights above the orifice with standard errors (force-chain
arch, free-fall/acceleration height, velocity-minimum height) [m]; the arch model (closure, S0,
Q Eq. 5 and Eq. 6) and Beverloo at the measured porosity; wall time [s] and device; then the
task's wall time (worker start-up included), worker, error text and run directory.

``sweep.csv`` writes floats with ``repr`` (they read back bit for bit); ``sweep.parquet`` is
written too when pyarrow is importable.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from warpdem.sweep.execute import FINISHED, read_json, read_result
from warpdem.sweep.spec import Sweep

__all__ = ["RESULT_COLUMNS", "collect_rows", "columns_for", "write_table", "read_table"]

#: result.json values in the table, by their dotted path in result.json
RESULT_COLUMNS = (
    "status",
    "flow.q_m2_s",
    "flow.q_err_m2_s",
    "flow.mass_rate_kg_s",
    "flow.mass_rate_err_kg_s",
    "flow.particles_per_s",
    "flow.particles_per_s_err",
    "flow.window_events",
    "flow.clog_time_s",
    "arch.force_chain_height_m",
    "arch.force_chain_height_stderr_m",
    "arch.accel_height_m",
    "arch.accel_height_stderr_m",
    "arch.velocity_min_height_m",
    "arch.velocity_min_height_stderr_m",
    "arch.found_fraction",
    "model.status",
    "model.closure",
    "model.porosity",
    "model.d_m",
    "model.D_m",
    "model.friction_angle_deg",
    "model.M",
    "model.S0_m",
    "model.Q_eq5_m2_s",
    "model.Q_eq6_m2_s",
    "model.Q_beverloo_m2_s",
    "wall_s",
    "device",
    "particles",
    "steps",
    "dt_s",
    "t_open_s",
    "t_end_s",
)
TASK_COLUMNS = ("task_wall_s", "worker", "error", "run_dir")


def columns_for(sweep: Sweep) -> list[str]:
    """The table's columns for this sweep, in order."""
    params = [p for p in sweep.parameters if p != "scene.seed"]
    return ["point", "index", "repeat", "scene.seed", *params, "D_over_d", *RESULT_COLUMNS, *TASK_COLUMNS]


def _get(d: Any, path: str) -> Any:
    for part in path.split("."):
        if not isinstance(d, dict):
            return None
        d = d.get(part)
    return d


def collect_rows(sweep: Sweep, out_dir: str | Path) -> list[dict[str, Any]]:
    """One row per run of the sweep, from ``out_dir/runs`` (runs not done get their status:
    failed / interrupted / missing, and the error text where there is one)."""
    runs = Path(out_dir) / "runs"
    rows = []
    for p in sweep.points:
        d = runs / p.name
        row: dict[str, Any] = {"point": p.name, "index": p.index, "repeat": p.repeat, "scene.seed": p.seed}
        row.update(p.params)
        res = read_result(d)
        meta = read_json(d / "sweep_point.json")
        task = read_json(d / "sweep_task.json") or {}
        current = isinstance(meta, dict) and meta.get("digest") == p.digest
        if res is not None and current:
            row.update({c: _get(res, c) for c in RESULT_COLUMNS})
            dm, Dm = row["model.d_m"], row["model.D_m"]
            row["D_over_d"] = Dm / dm if isinstance(dm, float) and isinstance(Dm, float) and dm > 0 else None
            if res.get("status") not in FINISHED:
                row["error"] = task.get("error") or res.get("note")
        else:
            row["status"] = task.get("status", "failed") if task and current else "missing"
            row["error"] = task.get("error") if current else None
        row["task_wall_s"] = task.get("task_wall_s")
        row["worker"] = task.get("worker")
        row["run_dir"] = str(Path("runs") / p.name)
        rows.append(row)
    return rows


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, list | dict):
        return json.dumps(v)
    return v


def write_table(sweep: Sweep, out_dir: str | Path) -> dict[str, Path]:
    """Write ``sweep.csv`` (and ``sweep.parquet`` if pyarrow imports); returns the paths."""
    out = Path(out_dir)
    rows = collect_rows(sweep, out)
    cols = columns_for(sweep)
    paths = {"csv": out / "sweep.csv"}
    tmp = out / ".sweep.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows({k: _cell(r.get(k)) for k in cols} for r in rows)
    tmp.replace(paths["csv"])
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return paths
    data = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        try:
            data[c] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError):  # mixed types in a column: as text
            data[c] = pa.array([None if v is None else json.dumps(v) if not isinstance(v, str) else v for v in vals])
    paths["parquet"] = out / "sweep.parquet"
    pq.write_table(pa.table(data), paths["parquet"])
    return paths


def _parse(text: str) -> Any:
    if text == "":
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a ``sweep.csv`` (or a directory holding one), numbers parsed, empty cells None."""
    path = Path(path)
    if path.is_dir():
        path = path / "sweep.csv"
    with open(path, newline="") as fh:
        return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def finite(v: Any) -> bool:
    """True for a real number that is not NaN or infinite."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
