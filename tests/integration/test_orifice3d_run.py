"""The 3D silo with a circular orifice (floor = HoledPlane) end to end on CPU: a few hundred
spheres in a 3 cm box over a 5 d hole, softer contacts (kn = 1e3 N/m) for a larger time step, as
in test_slot3d_run; ~0.3 s of discharge."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.config import load_config


@pytest.fixture(scope="module")
def orifice3d(tmp_path_factory):
    from warpdem.run import run

    out = tmp_path_factory.mktemp("orifice3d")
    cfg = load_config(
        "configs/hopper3d_orifice.toml",
        [
            f'output.dir="{out}"',
            "geometry.width_m=0.03",
            "geometry.depth_m=0.03",
            "geometry.fill_height_m=0.014",
            "contact.kn_N_m=1e3",
            "contact.kt_N_m=1e3",
            "numerics.dt_fraction=0.1",
            "run.settle_max_s=0.2",
            "run.settle_ke_ratio=1e-3",
            "run.discharge_max_s=0.3",
            "run.steady_skip_start_s=0.05",
            "run.clog_timeout_s=0.2",
            'numerics.device="cpu"',
            "output.quiet=true",
        ],
    )
    return run(cfg), out


def test_orifice3d_runs_and_conserves_grains(orifice3d):
    res, out = orifice3d
    assert 200 <= res.particles <= 800
    assert res.status in ("drained", "time_limit", "clogged")
    b = res.books
    assert b["live"] + b["removed"] - b["injected"] == b["initial"] == res.particles
    ids = np.loadtxt(out / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0].astype(int)
    assert len(np.unique(ids)) == len(ids) == res.flow.events
    assert b["removed"] <= res.flow.events <= b["initial"]
    assert res.flow.events > 0, "nothing crossed the circular orifice"


def test_orifice3d_reports_a_rate_or_a_clog(orifice3d):
    res, _ = orifice3d
    fl = res.flow
    if fl.status == "clogged":
        assert fl.clog_time_s is not None
    else:
        assert fl.has_rate and fl.mass_rate_kg_s > 0 and fl.solid_rate_m3_s > 0
        assert fl.length_m is None  # a circle: rates are not per length
        d = res.to_dict()["flow_rate"]
        assert d["solid_rate"] == fl.solid_rate_m3_s > 0
