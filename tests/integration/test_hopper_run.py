"""End-to-end hopper run on the tiny CI scene (a few hundred discs, seconds on CPU)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from warpdem.config import load_config


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory):
    from warpdem.run import run

    out = tmp_path_factory.mktemp("run_ci")
    cfg = load_config("configs/hopper2d_ci.toml", [f'output.dir="{out}"', "run.discharge_max_s=0.7",
                                                   "output.quiet=true"])
    return run(cfg), out


def test_run_writes_its_directory(ci_run):
    res, out = ci_run
    for name in ("config.toml", "result.json", "series.csv", "crossings.csv", "flow.png"):
        assert (out / name).is_file(), name
    d = json.loads((out / "result.json").read_text())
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
    d = json.loads((out / "result.json").read_text())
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
    a = json.loads((out / "result.json").read_text())["arch"]
    for k in ("accel_height_m", "velocity_min_height_m", "force_chain_height_m"):
        v = a[k]
        assert (isinstance(v, float) and math.isfinite(v)) or (v is None and a[k[:-2] + "_reason"]), k
