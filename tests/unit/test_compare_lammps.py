"""tools/compare_lammps.py --scene hopper: LAMMPS and warpdem must be given the same silo, or the rate
ratio compares different work (issue 8). Three grains, one resting on the floor either side of the
slot and one above the slot: in both codes the floor must hold the first two and the third must fall
through the slot and leave below the drop zone. The test fails if the floor blocks are missing or on
the wrong side (the two resting grains fall too: 0 left) or if they close the slot (3 left). Speed is
not asserted here: the tool measures it."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from tests.unit.tools_module import load_tool

R = 0.5 * 2.27e-3  # the seed's disc radius [m]


def _state(tool) -> dict:
    m = tool.RHO * np.pi * R * R
    rest = R - m * 9.81 / tool.KN  # resting on the floor: the overlap that carries the weight
    return {
        "position": np.array([[-0.05, rest], [0.05, rest], [0.0, 0.01]]),
        "velocity": np.zeros((3, 2)),
        "spin": np.zeros(3),
        "radius": np.full(3, R),
        "dt_s": np.float64(3.2e-5),
        "skin_m": np.float64(0.6 * 2 * R),
        "lo": np.array([-0.1 - 2 * R, -0.075]),
        "hi": np.array([0.1 + 2 * R, 0.05]),
        "half_width_m": np.float64(0.1),
        "slot_center_m": np.float64(0.0),
        "slot_half_m": np.float64(0.0125),
        "precision": np.str_("float64"),
        "t_s": np.float64(0.0),
        "t_open_s": np.float64(0.0),
    }


# the grain over the slot falls 0.085 m to the drop zone's bottom in sqrt(2 * 0.085 / 9.81) = 0.13 s,
# 4,100 steps of 3.2e-5 s; 6,000 steps leave a margin of 1.5x
STEPS = 6000


@pytest.mark.skipif(shutil.which("lmp") is None and shutil.which("lmp_serial") is None, reason="needs LAMMPS (lmp)")
def test_lammps_silo_holds_the_floor_grains_and_drains_the_slot():
    tool = load_tool("compare_lammps")
    r = tool.run_lammps_hopper(_state(tool), STEPS)
    assert (r["n_start"], r["n_end"]) == (3, 2)
    # particle-steps: 3 grains until the faller is lost, 2 after; never more than 3 a step
    assert 2 * STEPS < r["particle_steps"] < 3 * STEPS


def test_warpdem_silo_holds_the_floor_grains_and_drains_the_slot():
    tool = load_tool("compare_lammps")
    r = tool.run_warpdem_hopper(_state(tool), STEPS, threads=1, books=False)
    assert (r["n_start"], r["n_end"]) == (3, 2)
    assert 2 * STEPS < r["particle_steps"] < 3 * STEPS
