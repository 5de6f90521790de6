"""A real (short) CI hopper run recorded to MCAP: the frames read back equal what the
simulator handed the writer, bit for bit, and the arch measured on replay equals the live one."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mcap")

from warpdem.config import load_config  # noqa: E402
from warpdem.frame import ALL_FIELDS, CONTACT_FIELDS, PARTICLE_FIELDS  # noqa: E402


def test_ci_run_round_trip_and_live_arch_equals_replay(tmp_path):
    from warpdem.measure.arch import find_arch
    from warpdem.run import build_simulation
    from warpdem.writers import make_writers
    from warpdem.writers.mcap_writer import McapRun
    from warpdem.writers.options import McapOptions

    cfg = load_config("configs/hopper2d_ci.toml", [f'output.dir="{tmp_path}"', "output.quiet=true"])
    sim, geom = build_simulation(cfg)
    orifice = {"x0": float(geom.orifice.center[0]), "y0": float(geom.orifice.height_m),
               "width": float(geom.orifice.width_m)}
    path = tmp_path / "ci.mcap"
    ws = make_writers(mcap=McapOptions(every_steps=800, path=str(path)))
    ws.open({"run_dir": str(tmp_path), "orifice": orifice, "precision": sim.precision}, sim.dt, sim.dim)
    live = []
    try:
        for _ in range(16):
            target = ws.next_step
            if target > sim.step_count:
                sim.advance(target - sim.step_count, store=True)
            if sim.step_count >= 4000:
                sim.set_wall_active("gate", False)  # let the bed settle a little, then open
            assert ws.due(sim.step_count)
            fr = sim.frame(ws.fields(sim.step_count))
            ws.write(fr)
            live.append(fr)
    finally:
        ws.close()
    run = McapRun(path)
    back = list(run.frames())
    assert [f.step for f in back] == [f.step for f in live]
    for a, b in zip(live, back, strict=True):
        for name in PARTICLE_FIELDS + CONTACT_FIELDS:
            x, y = getattr(a, name), getattr(b, name)
            assert x is not None and y is not None, name
            # binary channels store the arrays as handed over: equality is exact
            assert x.dtype == y.dtype and np.array_equal(x, y), name
        assert a.scalars == b.scalars
        la, lb = find_arch(a, orifice), find_arch(b, orifice)
        assert la.to_dict() == lb.to_dict()
    assert "scalars" in ALL_FIELDS
    # the discharge is under way: contacts and an arch exist in at least one frame
    assert any(len(f.fn) > 0 for f in live)
    assert any(find_arch(f, orifice).found for f in live)
