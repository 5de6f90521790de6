"""tools/launch_floor.py, the floor the flat-cost target is read against (issue 8): its kernel must really chain
the loads it is timed for (the stores equal the map applied k times, on every device), its maps must stay in range,
and its fits must recover known lines, or the floor it prints is not the floor of the work it names."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.unit.tools_module import load_tool


def test_chain_stores_the_walk_and_the_budget_reads_the_fits(device, tmp_path):
    """Two N, both maps, k = 0, 1, 3: ``measure`` checks each chain's stores against numpy's walk (it raises
    otherwise), the rows and fits cover every case, and the budget is read at ``--at``."""
    lf = load_tool("launch_floor")
    out = tmp_path / "f.json"
    assert lf.main(["--device", device, "--n", "500", "3000", "--k", "0", "1", "3", "--reps", "3", "--graphs", "1",
                    "--at", "3000", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert {(r["n"], r["map"], r["k"]) for r in res["rows"]} == {
        (n, m, k) for n in (500, 3000) for m in lf.MAPS for k in (0, 1, 3)}
    assert all(r["us"] > 0 for r in res["rows"])
    assert {(f["n"], f["map"]) for f in res["fits"]} == {(n, m) for n in (500, 3000) for m in lf.MAPS}
    b = res["budget"]
    assert b["n"] == 3000 and b["allowed_us"] == 4.6
    k0 = min(r["us"] for r in res["rows"] if r["n"] == 3000 and r["k"] == 0)
    assert b["empty_kernel_us"] == pytest.approx(k0) and b["kernels_in_allowed"] == pytest.approx(4.6 / k0)
    assert res["graphs"] == device.startswith("cuda")


def test_a_wrong_walk_is_caught(monkeypatch):
    """The check is live: with numpy's walk taken one step too far, ``measure`` refuses the rows."""
    lf = load_tool("launch_floor")
    real = lf.follow
    monkeypatch.setattr(lf, "follow", lambda m, k: real(m, k + 1))
    import warp as wp

    with pytest.raises(RuntimeError, match="did not store the map's walk"):
        lf.measure(wp.get_device("cpu"), [800], ["random"], [1], 1, 1)


@pytest.mark.parametrize("kind", ["near", "random"])
def test_maps_stay_in_range_and_near_is_near(kind):
    lf = load_tool("launch_floor")
    m = lf.make_map(kind, 5000)
    assert m.dtype == np.int32 and m.shape == (5000,) and m.min() >= 0 and m.max() < 5000
    d = np.abs(m - np.arange(5000))
    if kind == "near":
        assert d.max() <= lf.NEAR
    else:  # a uniform map: the mean distance is about n / 3
        assert d.mean() > 5000 / 4
    with pytest.raises(ValueError, match="allowed near, random"):
        lf.make_map("far", 10)


def test_line_fit_recovers_a_line():
    lf = load_tool("launch_floor")
    x = np.array([0, 1, 2, 4, 8, 16])
    assert lf.line_fit(x, 2.5 + 0.75 * x) == pytest.approx((2.5, 0.75), rel=1e-12)


def test_the_chain_compiles_for_sm90(tmp_path):
    """The kernel the GPU session times builds for the H100's architecture (NVRTC, no driver needed), so a GPU
    call is not lost on a compile error."""
    import warp as wp

    lf = load_tool("launch_floor")
    wp.compile_aot_module(lf.chain.module, arch=90, module_dir=str(tmp_path))
    assert any(p.name.endswith(".sm90.cubin") for p in tmp_path.iterdir())
