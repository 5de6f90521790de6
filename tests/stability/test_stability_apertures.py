"""Issue 6, heavy stability cases: extreme apertures on the CI hopper (300 discs of 4 mm).

* D = 2.5 d (below 3 d): the slot clogs; the run ends with status "clogged" and the clog time.
* D = 40 d (a 0.16 m slot in a 0.2 m silo): the silo empties fast, and no grain tunnels through
  the floor or the side walls: above the floor every centre stays inside the walls, and a grain
  first seen below the floor is within the slot (widened by a radius for grains rolling over the
  slot's sharp edge, and by the distance a grain moves between two checks).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpdem.config import load_config

D_GRAIN = 4e-3  # CI scene diameter [m]


def test_aperture_below_3d_clogs_with_status_and_time(tmp_path):
    from warpdem.run import run

    cfg = load_config(
        "configs/hopper2d_ci.toml",
        [
            f'output.dir="{tmp_path}"',
            f"geometry.aperture_m={2.5 * D_GRAIN}",
            "run.discharge_max_s=1.5",
            "run.clog_timeout_s=0.3",
            "output.quiet=true",
        ],
    )
    res = run(cfg)
    assert res.status == "clogged", res.note
    fl = res.flow
    assert fl.clog_time_s is not None and res.t_open_s <= fl.clog_time_s < res.t_end_s
    # the clog is declared clog_timeout_s after the last grain out (or after the opening)
    last = max([res.t_open_s, *_crossing_times(tmp_path)])
    assert res.t_end_s - last == pytest.approx(cfg.run.clog_timeout_s, abs=cfg.output.series_every_s + 1e-9)
    assert res.books["live"] > 0.9 * res.books["initial"]  # nearly everything is still in the silo


def _crossing_times(run_dir) -> list[float]:
    data = np.loadtxt(run_dir / "crossings.csv", delimiter=",", skiprows=1, ndmin=2)
    return data[:, 1].tolist() if data.size else []


def test_aperture_40d_flows_fast_and_nothing_tunnels(tmp_path):
    from warpdem.run import build_simulation

    width, aperture = 0.2, 40 * D_GRAIN
    cfg = load_config(
        "configs/hopper2d_ci.toml",
        [
            f'output.dir="{tmp_path}"',
            f"geometry.width_m={width}",
            f"geometry.aperture_m={aperture}",
            "output.quiet=true",
        ],
    )
    sim, geom = build_simulation(cfg)
    r = float(sim.radii().max())
    half_w, half_d = 0.5 * width, 0.5 * aperture
    sim.run_until(0.15, store=True)  # settle on the gate (the loose fill drops ~1 d)
    sim.set_wall_active("gate", False)
    below: set[int] = set()
    chunk = 40
    v_max_step = 0.0
    t_open = sim.time
    while sim.time < t_open + 0.4:
        sim.advance(chunk, store=True)
        ids, x = sim.ids(), sim.positions()
        v = np.linalg.norm(sim.velocities(), axis=1)
        v_max_step = max(v_max_step, float(v.max()) * chunk * sim.dt if v.size else 0.0)
        above = x[:, 1] >= 0.0
        # side walls: centre inside, less the radius, up to the contact overlap (< 0.1 d here)
        assert np.all(np.abs(x[above, 0]) <= half_w - r + 0.1 * 2 * r), "a grain is through a side wall"
        new = [(i, xi) for i, xi, a in zip(ids.tolist(), x[:, 0], above, strict=True) if not a and i not in below]
        for i, xi in new:
            # first seen below the floor: it came through the slot (+ r over the edge, + the way
            # it moved since the last check)
            assert abs(xi) <= half_d + r + 1.5 * v_max_step, f"grain {i} below the floor at x = {xi:.4g} m"
            below.add(i)
    n0 = sim.scene.count
    pid, times = sim.crossings()
    # flows fast: Beverloo's slot law puts ~1.8e3 grains/s through 40 d; 80 % of the 300 grains
    # (the rest rest on the 2 cm floor shoulders) are through within 0.4 s of opening
    assert pid.size >= 0.8 * n0
    assert set(pid.tolist()) <= below  # every counted grain was seen below the floor
    assert math.isfinite(float(times.max()))
    assert set(np.concatenate(sim.removed_ids).tolist() if sim.removed_ids else []) <= below | set(pid.tolist())
