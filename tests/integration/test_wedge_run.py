"""The wedge hopper end to end on CPU, beside a flat-bottomed silo of the same width, aperture,
grains and fill height (about 900 and 1,200 discs of the seed scene; ~15 s together)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpdem.config import load_config

SMALL = [
    "geometry.width_m=0.08",
    "geometry.fill_height_m=0.07",
    "run.settle_max_s=0.3",
    "run.settle_ke_ratio=1e-3",
    "run.steady_skip_start_s=0.1",
    "run.clog_timeout_s=0.2",
    "numerics.device=\"cpu\"",
    "output.quiet=true",
]


def _run(tmp_path_factory, scene: str, t_max: float):
    from warpdem.run import run

    out = tmp_path_factory.mktemp(scene)
    cfg = load_config(f"configs/{scene}.toml", SMALL + [f'output.dir="{out}"', f"run.discharge_max_s={t_max}"])
    return run(cfg), out


@pytest.fixture(scope="module")
def wedge(tmp_path_factory):
    return _run(tmp_path_factory, "wedge2d", 0.6)


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    return _run(tmp_path_factory, "hopper2d_seed", 0.42)


def _check_books(res, out):
    b = res.books
    assert b["live"] + b["removed"] - b["injected"] == b["initial"] == res.particles
    ids = np.loadtxt(out / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0].astype(int)
    assert len(np.unique(ids)) == len(ids) == res.flow.events  # each grain crosses once
    # a grain leaves the domain only through the drop zone, after crossing the slot
    assert b["removed"] <= res.flow.events <= b["initial"]


def test_wedge_runs_and_conserves_grains(wedge):
    res, out = wedge
    assert res.status in ("drained", "time_limit")
    _check_books(res, out)
    for name in ("config.toml", "results.json", "series.csv", "crossings.csv", "flow.png"):
        assert (out / name).is_file(), name
    fl = res.flow
    assert fl.has_rate and 0 < fl.q_err_m2_s < 0.1 * fl.q_m2_s
    # the bed porosity is measured inside the wedge, not over the empty corners beside it
    assert 0.1 < res.model["porosity"] < 0.25


def test_wedge_discharges_faster_than_the_flat_silo(wedge, flat):
    """Converging walls (half-angle 30 deg from the vertical) remove the stagnant shoulders and
    steepen the flow towards the slot: the discharge rate exceeds the flat silo's (2D DEM and
    experiments: tens of per cent at this angle, e.g. Beverloo-type hopper corrections that grow
    as the half-angle falls). Both within a factor 2 of Beverloo's slot law."""
    (w, _), (f, out_f) = wedge, flat
    _check_books(f, out_f)
    assert f.flow.has_rate and w.flow.has_rate
    diff = w.flow.q_m2_s - f.flow.q_m2_s
    err = math.hypot(w.flow.q_err_m2_s, f.flow.q_err_m2_s)
    assert diff > 3 * err, (w.flow.q_m2_s, f.flow.q_m2_s, err)
    for r in (w, f):
        assert 0.5 < r.flow.q_m2_s / r.model["Q_beverloo_m2_s"] < 2.0
