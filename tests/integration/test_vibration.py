"""A vibrated silo from the config (geometry.vibration_amplitude_m / vibration_frequency_Hz):
every wall of the container, gate included, carries the same vertical Motion, the engine books
the work the moving walls do, and the balance still closes."""

from __future__ import annotations

import math

import numpy as np

from warpdem.config import load_config
from warpdem.run import build_simulation

CI = "configs/hopper2d_ci.toml"


def test_vibrated_container_moves_every_wall_and_books_its_work():
    amp, freq = 2.0e-4, 50.0
    over = [f"geometry.vibration_amplitude_m={amp}", f"geometry.vibration_frequency_Hz={freq}"]
    cfg = load_config(CI, overrides=over)
    sim, geom = build_simulation(cfg, device="cpu")
    assert {w.name for w in geom.walls} >= {"gate", "floor_left", "floor_right", "side_left", "side_right"}
    for w in geom.walls:
        assert w.motion is not None and w.motion.amplitude_m == (0.0, amp) and w.motion.frequency_hz == freq
    sim.advance(0, store=True)
    e0 = sim.diagnostics()
    steps = int(math.ceil(0.5 / freq / sim.dt))  # half a period: the floor moves up through the bed
    sim.advance(steps, store=True)
    d = sim.diagnostics()
    assert abs(d["wall_work_J"]) > 0.0
    # the books close with the walls' work in them (tolerance: the leapfrog's O(dt^2) energy error
    # over a short settling stretch, 1 % of the energy moved, as in the feature books tests)
    moved = abs(d["wall_work_J"]) + d["damping_dissipated_J"] + d["friction_dissipated_J"]
    assert abs(d["energy_total_J"] - e0["energy_total_J"]) <= 1e-2 * moved + 1e-12


def test_fixed_container_has_no_motion():
    cfg = load_config(CI)
    _, geom = build_simulation(cfg, device="cpu")
    assert all(w.motion is None for w in geom.walls)
    assert np.isfinite(cfg.geometry.vibration_amplitude_m) and cfg.geometry.vibration_amplitude_m == 0.0
