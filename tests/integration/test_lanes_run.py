"""numerics.force_pass: "auto" runs the lane pass (change 102) on the CPU where it covers the scene, the scatter
pass elsewhere, and results.json says which ran. The CI hopper on one CPU thread is such a scene, with the energy
books and without: its lane run discharges as the scatter run does and its energy balance closes as well. The two
runs differ only in the order of the float32 force sums, so the grains' paths part by rounding that the flow
amplifies (a dense flow is chaotic); what must agree is the flow: the discharged count within the counting noise."""

from __future__ import annotations

import csv
import json

import pytest

from warpdem.config import ConfigError, load_config
from warpdem.run import build_simulation, run

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")

CI = "configs/hopper2d_ci.toml"


def _cfg(*sets: str):
    return load_config(CI, ['numerics.device="cpu"', "output.quiet=true", *sets])


@pytest.mark.parametrize(
    "sets, want",
    [
        (["output.energy_books=false"], "lanes"),
        ([], "lanes"),  # (with the energy books too: booked in integrate)
        # (moving walls with the books: the wall's share given back to them in the force pass, change 104)
        (["geometry.vibration_amplitude_m=1e-4", "geometry.vibration_frequency_Hz=50.0"], "lanes"),
        (["contact.rolling_friction=0.05"], "scatter"),
        (["output.energy_books=false", "numerics.cpu_threads=2"], "lanes"),
        (["output.energy_books=false", 'numerics.precision="float64"'], "scatter"),
        (["output.energy_books=false", 'numerics.force_pass="scatter"'], "scatter"),
        (['numerics.force_pass="pairs"'], "pairs"),
    ],
)
def test_auto_takes_the_lane_pass_where_it_covers_the_scene(sets, want, monkeypatch):
    monkeypatch.delenv("WARPDEM_FORCE_PASS", raising=False)
    sim, _ = build_simulation(_cfg(*sets), device="cpu")
    assert sim.force_pass == want


def test_auto_takes_the_lane_pass_in_3d(monkeypatch):
    """The 3D orifice silo (spheres, the linear law, walls at rest, the books on) on the CPU: the lane pass."""
    monkeypatch.delenv("WARPDEM_FORCE_PASS", raising=False)
    cfg = load_config("configs/hopper3d_orifice.toml", ['numerics.device="cpu"', "output.quiet=true", *ORIFICE3D])
    sim, _ = build_simulation(cfg, device="cpu")
    assert sim.dim == 3 and sim.force_pass == "lanes" and sim.list_lanes == 8


def test_auto_leaves_the_measurement_switch_its_choice(monkeypatch):
    monkeypatch.setenv("WARPDEM_FORCE_PASS", "pairs")  # (docs/switches.md: the switch picks the pass)
    sim, _ = build_simulation(_cfg("output.energy_books=false"), device="cpu")
    assert sim.force_pass == "pairs"


def test_force_pass_asked_for_where_it_does_not_apply_is_refused():
    from warpdem.engine import SceneError

    with pytest.raises(SceneError, match="force_pass 'lanes' does not cover: rolling resistance"):
        build_simulation(_cfg('numerics.force_pass="lanes"', "contact.rolling_friction=0.05"), device="cpu")
    with pytest.raises(ConfigError, match="numerics.force_pass") as e:
        _cfg('numerics.force_pass="fast"')
    assert "lanes" in str(e.value)


@pytest.mark.parametrize("books", ["false", "true"])
def test_lane_run_discharges_as_the_scatter_run(tmp_path, books):
    res = {}
    for fp in ("lanes", "scatter"):
        out = tmp_path / fp
        run(_cfg(f'output.dir="{out}"', "run.discharge_max_s=0.3", f"output.energy_books={books}",
                 f'numerics.force_pass="{fp}"'))
        res[fp] = json.loads((out / "results.json").read_text())
        assert res[fp]["perf"]["force_pass"] == fp
    a, b = res["lanes"]["flow"], res["scatter"]["flow"]
    assert a["events"] > 50 and b["events"] > 50
    # the discharged count: the two runs' difference within 4 of its Poisson-like noise sqrt(events) (the grains
    # leave one by one; a run's count over a window is noisy by about its square root)
    assert abs(a["events"] - b["events"]) <= 4 * (0.5 * (a["events"] + b["events"])) ** 0.5
    if books == "true":  # the balance: each run's own energy error against what it dissipated (docs/results.md)
        ea, eb = res["lanes"]["energy"], res["scatter"]["energy"]
        assert ea["dissipated_J"] > 0
        assert abs(ea["residual_relative"]) <= max(2 * abs(eb["residual_relative"]), 1e-3)


ORIFICE3D = ["geometry.width_m=0.03", "geometry.depth_m=0.03", "geometry.fill_height_m=0.014", "contact.kn_N_m=1e3",
             "contact.kt_N_m=1e3", "numerics.dt_fraction=0.1", "run.settle_max_s=0.2", "run.settle_ke_ratio=1e-3",
             "run.discharge_max_s=0.3", "run.steady_skip_start_s=0.05", "run.clog_timeout_s=0.2"]


def test_lane_run_discharges_as_the_scatter_run_in_3d(tmp_path):
    """The 3D orifice silo (test_orifice3d_run's small one: a few hundred spheres over a 5 d hole) on the lane pass
    and on the scatter pass: the discharged count within the counting noise, and each run's energy balance
    closing as well as the other's (as the 2D runs above)."""
    res = {}
    for fp in ("lanes", "scatter"):
        out = tmp_path / fp
        run(load_config("configs/hopper3d_orifice.toml", [
            'numerics.device="cpu"', "output.quiet=true", f'output.dir="{out}"', f'numerics.force_pass="{fp}"',
            *ORIFICE3D]))
        res[fp] = json.loads((out / "results.json").read_text())
        assert res[fp]["perf"]["force_pass"] == fp
    a, b = res["lanes"]["flow"], res["scatter"]["flow"]
    assert a["events"] > 30 and b["events"] > 30
    assert abs(a["events"] - b["events"]) <= 4 * (0.5 * (a["events"] + b["events"])) ** 0.5
    ea, eb = res["lanes"]["energy"], res["scatter"]["energy"]
    assert ea["dissipated_J"] > 0
    assert abs(ea["residual_relative"]) <= max(2 * abs(eb["residual_relative"]), 1e-3)


@pytest.mark.parametrize("switch", ["WARPDEM_LANE_PACK", "WARPDEM_WALL_ROWS"])
def test_a_reinjecting_lane_run_is_the_same_with_integrate_packing(tmp_path, monkeypatch, switch):
    """Changes 108 and 109 through a run's own schedule: the CI hopper on two threads with run.reinject (grains put
    back at the top as they leave: Simulation.add_particles between advances, then a rebuild), output steps and the
    gate opening; the run with integrate writing the lane records and the one with the packing pass before every
    lane pass (WARPDEM_LANE_PACK=0), and the run with the walls-only pass over its row list and the one over every
    row (WARPDEM_WALL_ROWS=0), give the same crossings and the same series, to the bit."""
    out = {}
    for lp in ("0", "1"):
        monkeypatch.setenv(switch, lp)
        out[lp] = tmp_path / lp
        run(_cfg(f'output.dir="{out[lp]}"', "run.reinject=true", "run.discharge_max_s=0.6", "numerics.cpu_threads=2"))
    res = json.loads((out["1"] / "results.json").read_text())
    assert res["perf"]["force_pass"] == "lanes" and res["perf"]["cpu_threads"] == 2
    with open(out["1"] / "series.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[-1]["injected"]) > 20  # (grains were put back, so add_particles ran mid-run)
    for name in ("crossings.csv", "series.csv"):
        assert (out["0"] / name).read_bytes() == (out["1"] / name).read_bytes(), name
    assert res["flow"]["events"] > 30
