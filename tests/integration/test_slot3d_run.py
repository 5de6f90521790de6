"""The 3D slot hopper (periodic depth) end to end on CPU: about 700 spheres, softer contacts
(kn = 1e3 N/m: overlaps stay ~1e-3 d under this bed's weight) for a larger time step; ~10 s."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.config import load_config


@pytest.fixture(scope="module")
def slot3d(tmp_path_factory):
    from warpdem.run import run

    out = tmp_path_factory.mktemp("slot3d")
    cfg = load_config(
        "configs/hopper3d_slot.toml",
        [
            f'output.dir="{out}"',
            "geometry.width_m=0.036",
            "geometry.fill_height_m=0.035",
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


def test_slot3d_runs_and_conserves_grains(slot3d):
    res, out = slot3d
    assert res.status in ("drained", "time_limit")
    b = res.books
    assert b["live"] + b["removed"] - b["injected"] == b["initial"] == res.particles
    ids = np.loadtxt(out / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0].astype(int)
    assert len(np.unique(ids)) == len(ids) == res.flow.events
    assert b["removed"] <= res.flow.events <= b["initial"]


def test_slot3d_rate_per_length_is_beverloo_like(slot3d):
    res, _ = slot3d
    fl = res.flow
    assert fl.has_rate and 0 < fl.q_err_m2_s < 0.15 * fl.q_m2_s
    assert fl.length_m == pytest.approx(res.config.geometry.depth_m)
    # Beverloo's slot law per unit length, with the porosity measured in the settled bed
    assert 0.4 < res.model["porosity"] < 0.5
    assert 0.5 < fl.q_m2_s / res.model["Q_beverloo_m2_s"] < 2.0
    d = res.to_dict()["flow_rate"]
    assert d["solid_rate_per_length_m2_s"] == fl.q_m2_s and d["solid_rate"] == fl.solid_rate_m3_s


def test_slot3d_arch_is_measured_in_the_vertical_z(slot3d):
    res, _ = slot3d
    a = res.arch
    D = res.config.geometry.aperture_m
    assert a["samples"] > 0 and a["found_fraction"] > 0
    assert 0 < a["height_mean_m"] < 4 * D
