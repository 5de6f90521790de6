"""tools/compare_lammps.py --scene hopper: LAMMPS and warpdem must be given the same silo, or the rate
ratio compares different work (issue 8). Three grains, one resting on the floor either side of the
slot and one above the slot: in both codes the floor must hold the first two and the third must fall
through the slot and leave below the drop zone. The test fails if the floor blocks are missing or on
the wrong side (the two resting grains fall too: 0 left) or if they close the slot (3 left). Speed is
not asserted here: the tool measures it."""

from __future__ import annotations

import hashlib
import json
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


@pytest.mark.parametrize(("precision", "picked"), [("float64", "scatter"), ("float32", "lanes")])
def test_warpdem_silo_holds_the_floor_grains_and_drains_the_slot(precision, picked):
    """Without --force-pass the pass is the one ``warpdem run`` picks for the config: the lane pass where it covers
    the scene (float32), the scatter pass where not (float64)."""
    tool = load_tool("compare_lammps")
    r = tool.run_warpdem_hopper({**_state(tool), "precision": np.str_(precision)}, STEPS, threads=1, books=False)
    assert (r["n_start"], r["n_end"]) == (3, 2)
    assert 2 * STEPS < r["particle_steps"] < 3 * STEPS
    assert r["force_pass"] == picked and r["label"].endswith(", " + picked)


def test_the_state_folder_is_made_before_the_state(tmp_path, monkeypatch):
    """A --state path in a folder not yet made: made before the minutes of filling and settling, so the state is
    saved (session 50 lost one to it)."""
    tool = load_tool("compare_lammps")
    monkeypatch.setattr(tool, "flowing_state", lambda config, overrides, flow_s: {**_state(tool), "t_s": 1.0})
    path = tmp_path / "not" / "yet" / "state.npz"
    st = tool.hopper_state(str(path), 1.0)
    assert path.is_file() and len(np.load(path)["radius"]) == len(st["radius"]) == 3


def test_round_summary_groups_by_label():
    """Each warpdem label's ratios over the rounds, in order, with their median, range and the count at 2x
    (LAMMPS, the base, is no row)."""
    tool = load_tool("compare_lammps")
    runs = []
    for k, (a, b) in enumerate([(2.0, 1.5), (2.5, 2.2), (1.8, 1.9)]):
        runs += [{"code": "LAMMPS", "label": "LAMMPS 1 rank", "ratio_over_lammps_1_rank": 1.0, "round": k + 1},
                 {"code": "warpdem", "label": "on", "ratio_over_lammps_1_rank": a, "round": k + 1},
                 {"code": "warpdem", "label": "off", "ratio_over_lammps_1_rank": b, "round": k + 1}]
    on, off = tool.round_summary(runs)
    assert (on["label"], on["ratios"], on["median"], on["min"], on["max"]) == ("on", [2.0, 2.5, 1.8], 2.0, 1.8, 2.5)
    assert on["at_or_above_target"] == 2 and off["at_or_above_target"] == 1 and off["median"] == 1.9


@pytest.mark.skipif(shutil.which("lmp") is None and shutil.which("lmp_serial") is None, reason="needs LAMMPS (lmp)")
def test_rounds_divide_by_their_own_lammps(tmp_path):
    """--rounds 2: each round times LAMMPS first, and each warpdem ratio is over that round's LAMMPS."""
    tool = load_tool("compare_lammps")
    state = tmp_path / "state.npz"
    with open(tool.SEED_CONFIG, "rb") as fh:  # (the tool's key for a state it may reuse: else it makes the seed's)
        sha = hashlib.sha256(fh.read()).hexdigest()
    np.savez(state, **_state(tool), config_sha256=np.str_(sha), flow_s=np.float64(1.0))
    out = tmp_path / "r.json"
    assert tool.main(["--scene", "hopper", "--state", str(state), "--steps", "200", "--rounds", "2",
                      "--books", "off", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["rounds"] == 2 and [r["round"] for r in d["runs"]] == [1, 1, 2, 2]
    for k in (1, 2):
        lam, wd = (r for r in d["runs"] if r["round"] == k)
        assert lam["code"] == "LAMMPS"
        assert wd["ratio_over_lammps_1_rank"] == wd["particle_steps_per_s"] / lam["particle_steps_per_s"]
    assert d["summary"][0]["ratios"] == [r["ratio_over_lammps_1_rank"] for r in d["runs"] if r["code"] == "warpdem"]


def test_the_json_folder_is_made_before_the_rounds(tmp_path, monkeypatch):
    """A --json path in a folder not yet made: made before the (long) rounds run, so their rows are not lost when
    the run ends (session 45 lost one to it)."""
    tool = load_tool("compare_lammps")
    out = tmp_path / "not" / "yet" / "rows.json"
    seen = []
    monkeypatch.setattr(tool, "main_hopper", lambda a: seen.append(out.parent.is_dir()) or 0)
    assert tool.main(["--scene", "hopper", "--json", str(out)]) == 0
    assert seen == [True]


@pytest.mark.parametrize(("precision", "picked"), [("float64", "scatter"), ("float32", "lanes")])
def test_the_bed_comparison_steps_the_pass_a_run_picks(precision, picked, monkeypatch):
    """The settled-bed comparison (``--n``) also takes the run's pass without --force-pass (until session 51 it took
    the Simulation's default, the scatter pass, which a float32 run on the CPU does not use); the label names it."""
    from warpdem.bench import lattice

    monkeypatch.delenv("WARPDEM_FORCE_PASS", raising=False)
    tool = load_tool("compare_lammps")
    pos, lo, hi = lattice(2, 200, tool.D / 2)
    r = tool.run_warpdem(pos, lo, hi, 2e-5, 4, 0.2 * tool.D, precision, threads=1)
    assert r["force_pass"] == picked and r["label"].endswith(" " + picked)
