"""End-to-end hopper run on the tiny CI scene (a few hundred discs, seconds on CPU)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from warpdem.config import load_config

#: a complete run directory
RUN_DIR_FILES = (
    "config.toml",
    "results.json",
    "series.csv",
    "crossings.csv",
    "flow.png",
    "profile.png",
    "forcechains.png",
)
SCHEMA = Path(__file__).resolve().parents[2] / "docs" / "result.schema.json"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory):
    from warpdem.run import run

    out = tmp_path_factory.mktemp("run_ci")
    cfg = load_config("configs/hopper2d_ci.toml", [f'output.dir="{out}"', "run.discharge_max_s=0.7",
                                                   "output.quiet=true"])
    return run(cfg), out


def test_run_writes_its_directory(ci_run):
    res, out = ci_run
    for name in RUN_DIR_FILES:
        assert (out / name).is_file(), name
    assert not (out / "result.json").exists()  # one name only: results.json
    d = json.loads((out / "results.json").read_text())
    assert d["status"] == res.status
    # the resolved config written to the run directory loads back to the same scene
    again = load_config(out / "config.toml")
    assert again.particles == res.config.particles and again.geometry == res.config.geometry


def test_grains_are_conserved_and_counted(ci_run):
    res, out = ci_run
    ids = np.loadtxt(out / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0].astype(int)
    # every grain crosses the orifice plane at most once downwards before it is removed
    # below the floor (the drop zone has no walls, nothing comes back up)
    assert len(np.unique(ids)) == len(ids)
    d = json.loads((out / "results.json").read_text())
    assert d["flow"]["events"] == len(ids) <= d["particles"]


def test_flow_rate_has_an_error_bar_and_a_physical_size(ci_run):
    res, _ = ci_run
    fl = res.flow
    assert res.status in ("time_limit", "drained")
    assert fl.has_rate and fl.q_m2_s > 0 and 0 < fl.q_err_m2_s < 0.5 * fl.q_m2_s
    # Beverloo's law with C ~ 1 holds for D/d >= ~5 within tens of percent in 2D DEM;
    # a factor-2 band catches unit/normalisation errors (per-thickness, solid vs bulk)
    q_bev = res.model["Q_beverloo_m2_s"]
    assert 0.5 < fl.q_m2_s / q_bev < 2.0
    assert math.isfinite(res.model["porosity"]) and 0.1 < res.model["porosity"] < 0.3  # 2D disc packings: 0.15-0.25


def test_result_has_the_three_arch_heights(ci_run):
    _, out = ci_run
    a = json.loads((out / "results.json").read_text())["arch"]
    for k in ("accel_height_m", "velocity_min_height_m", "force_chain_height_m"):
        v = a[k]
        assert (isinstance(v, float) and math.isfinite(v)) or (v is None and a[k[:-2] + "_reason"]), k


def test_results_json_validates_against_the_schema(ci_run):
    jsonschema = pytest.importorskip("jsonschema")
    _, out = ci_run
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    d = json.loads((out / "results.json").read_text())
    errors = [f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in
              jsonschema.Draft202012Validator(schema).iter_errors(d)]
    assert not errors, errors
    # the schema is not vacuous: dropping a required key or a wrong status is refused
    bad = dict(d, status="finished")
    assert not jsonschema.Draft202012Validator(schema).is_valid(bad)
    bad = json.loads(json.dumps(d))
    del bad["flow_rate"]["stderr"]["solid_rate"]
    assert not jsonschema.Draft202012Validator(schema).is_valid(bad)


def test_every_required_key_is_listed_in_the_docs():
    schema = json.loads(SCHEMA.read_text())
    doc = (SCHEMA.parent / "results.md").read_text()

    def paths(node, prefix=""):
        for k in node.get("required", []):
            p = f"{prefix}{k}"
            yield p
            yield from paths(node["properties"].get(k, {}), p + ".")

    missing = [p for p in paths(schema) if f"`{p}`" not in doc]
    assert not missing, missing


def test_results_books_and_balances_are_exact(ci_run):
    res, out = ci_run
    d = json.loads((out / "results.json").read_text())
    b = d["books"]
    ids = np.loadtxt(out / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0]
    assert b["out"] == ids.size == d["flow"]["events"]
    assert b["in"] == b["live"] + b["removed"] and b["unaccounted"] == 0
    assert b["lost"] == 0  # no grain leaves through a wall
    assert b["in_silo"] + b["below_orifice"] == b["live"]
    # energy: the engine's books close up to the integrator's error; over ~4e4 steps with the
    # second-order dashpot the drift stays well under 1 % of the energy dissipated (measured 7e-4)
    e = d["energy"]
    assert e["residual_J"] == pytest.approx(e["total_final_J"] - e["total_initial_J"], rel=1e-12)
    assert e["dissipated_J"] > 0 and abs(e["residual_relative"]) < 0.01
    # the comparison block is recomputed exactly from the values beside it
    q, m, c = d["flow_rate"]["solid_rate"], d["model"], d["comparison"]
    assert m["Q_eq5"] == m["Q_eq5_m2_s"]  # 2D: per unit thickness
    assert c["dem_vs_beverloo"] == pytest.approx((q - m["Q_beverloo"]) / m["Q_beverloo"], rel=1e-12)
    assert c["dem_vs_eq5"] == pytest.approx((q - m["Q_eq5"]) / m["Q_eq5"], rel=1e-12)
    fc = d["arch"]["force_chain_height_m"]
    if fc is not None:
        assert c["force_chain_height_vs_S0"] == pytest.approx((fc - m["S0_m"]) / m["S0_m"], rel=1e-12)
    assert d["perf"]["particle_steps_per_s"] == pytest.approx(d["particles"] * d["steps"] / d["perf"]["wall_s"])
    # the deepest overlap is the deepest of series.csv's rows (the same diagnostics steps), inside the guard's bound
    with open(out / "series.csv") as fh:
        rows = list(csv.DictReader(fh))
    deepest = max(float(r["max_overlap_over_d"]) for r in rows)
    ct = d["overlap"]
    assert ct["max_over_d"] == pytest.approx(deepest, rel=1e-6) and 0.0 < deepest < ct["error_over_d"]
    assert ct["warn_over_d"] == 0.05 and ct["error_over_d"] == 0.4


def test_plots_are_valid_pngs(ci_run):
    res, out = ci_run
    for name in ("flow.png", "profile.png", "forcechains.png"):
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")  # IHDR
        assert w >= 300 and h >= 300, (name, w, h)
        assert res.plots[name] == "written"


def test_plots_are_skipped_without_matplotlib(ci_run, tmp_path, monkeypatch):
    import dataclasses
    import sys

    from warpdem.run import write_plots

    res, _ = ci_run
    again = dataclasses.replace(res, out_dir=tmp_path, plots={}, note="")
    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    plots = write_plots(again, np.array([0.1, 0.2]), None, None)
    assert set(plots) == {"flow.png", "profile.png", "forcechains.png"}
    assert all(v.startswith("skipped") for v in plots.values()), plots
    assert "plots skipped" in again.note
    assert not list(tmp_path.glob("*.png"))
