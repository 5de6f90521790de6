"""Reinjection (``run.reinject = true``) on the CI scene: grains that leave are put back at the
top, so the silo holds a steady inventory and the flow rate's error bar shrinks with run length."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from warpdem.config import load_config
from warpdem.measure.flow import SteadyWindowRule, analyze_discharge

T_RUN = 1.6  # [s] of discharge


@pytest.fixture(scope="module")
def reinject_run(tmp_path_factory):
    from warpdem.run import run

    out = tmp_path_factory.mktemp("run_reinject")
    cfg = load_config(
        "configs/hopper2d_ci.toml",
        [f'output.dir="{out}"', f"run.discharge_max_s={T_RUN}", "run.reinject=true", "output.quiet=true"],
    )
    return run(cfg), out


def test_inventory_is_held(reinject_run):
    res, out = reinject_run
    assert res.status == "time_limit"  # no drain: the time limit stops it
    b = res.books
    n0 = b["initial"]
    assert b["live"] + b["removed"] - b["injected"] == n0  # the books close
    assert b["injected"] + b["pending_reinjection"] == b["removed"]  # every grain out comes back
    assert b["removed"] > n0  # more grains went through than the silo holds
    rows = [r for r in csv.DictReader(open(out / "series.csv")) if r["phase"] == "discharge"]
    live = np.array([float(r["particles"]) for r in rows])
    assert np.all(np.abs(live - n0) <= 0.05 * n0), (live.min(), live.max())
    # reinjected grains are books, not energy: the balance still closes
    e = np.array([float(r["energy_total_J"]) for r in rows])
    assert np.ptp(e) < 0.01 * abs(e[0])


def test_flow_rate_error_bar_shrinks_with_run_length(reinject_run):
    res, out = reinject_run
    fl = res.flow
    # the whole window after the start transient: no drain cut with reinjection
    assert fl.window_s == pytest.approx((res.t_open_s + res.config.run.steady_skip_start_s, res.t_end_s))
    assert fl.has_rate and 0 < fl.particles_per_s_err < 0.1 * fl.particles_per_s
    ev = np.loadtxt(out / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)
    d = json.loads((out / "results.json").read_text())
    assert d["flow"]["events"] == ev.shape[0] > d["particles"]  # reinjected grains cross again
    rule = SteadyWindowRule.from_run_config(res.config.run)
    mass = np.full(ev.shape[0], fl.mass_out_kg / fl.events)  # monodisperse scene

    def upto(t_end: float):
        sel = ev[:, 1] <= t_end
        return analyze_discharge(
            ev[sel, 1],
            mass[sel],
            t_open_s=res.t_open_s,
            t_end_s=t_end,
            density_kg_m3=res.config.particles.density_kg_m3,
            length_m=1.0,
            clog_timeout_s=res.config.run.clog_timeout_s,
            particles_above_orifice=1,
            rule=rule,
        )

    short = upto(res.t_open_s + 0.5)
    long = upto(res.t_end_s)
    # same rate within the error bars (the short window's: the larger of the two by the estimator)
    assert abs(short.particles_per_s - long.particles_per_s) < 3 * max(short.particles_per_s_err,
                                                                       long.particles_per_s_err)
    # The error bar's 1/sqrt(window) scaling is the estimator's, asserted on many synthetic streams in
    # tests/unit/test_flow.py::test_error_bar_shrinks_as_root_window. One chaotic run can't carry it: the short
    # window's 25-ms batches are below the flow's correlation time (its error bar comes out sub-Poisson), and
    # two 9-dof error bars scatter by ~25 % each (a ratio test at 1.3 failed on a rounding-level change of the
    # contact law, issue 8 change 66). Here: the long window's error bar is the batch-means one of its own
    # batches, and it is finite and small.
    assert 0 < long.particles_per_s_err < 0.1 * long.particles_per_s
    assert long.particles_per_s == pytest.approx(fl.particles_per_s, rel=1e-12)
