"""tools/plot_bench.py: the best row per case over several bench files, the target argument's validation, and a
PNG drawn from a real bench row (Agg backend)."""

from __future__ import annotations

import json

import pytest

from tests.unit.tools_module import load_tool

pytest.importorskip("matplotlib")


def _row(n: int, rate: float, fp: str = "scatter", dim: int = 2) -> dict:
    return {"dim": dim, "n": n, "device": "cpu", "force_pass": fp, "particle_steps_per_s": rate,
            "bound_fraction": rate / 1e9}


def test_best_row_per_case_and_n(tmp_path):
    tool = load_tool("plot_bench")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"meta": {}, "results": [_row(1000, 5e6), _row(1000, 4e6, "full")]}))
    b.write_text(json.dumps({"meta": {}, "results": [_row(1000, 7e6), _row(2000, 6e6)]}))
    best = tool.load([str(a), str(b)])
    assert set(best) == {(2, "scatter", "cpu"), (2, "full", "cpu")}
    assert best[(2, "scatter", "cpu")][1000]["particle_steps_per_s"] == 7e6  # the faster of the two files
    assert best[(2, "scatter", "cpu")][2000]["particle_steps_per_s"] == 6e6
    assert best[(2, "full", "cpu")][1000]["particle_steps_per_s"] == 4e6
    out = tmp_path / "p.png"
    assert tool.main([str(a), str(b), "--out", str(out), "--target", "2=5e9"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("bad", ["4=1e9", "2=-1", "2", "x=1"])
def test_target_names_what_is_wrong(bad):
    tool = load_tool("plot_bench")
    with pytest.raises(SystemExit, match="DIM=RATE"):
        tool.parse_targets([bad])


def test_not_a_bench_file(tmp_path):
    tool = load_tool("plot_bench")
    p = tmp_path / "x.json"
    p.write_text("[1, 2]")
    with pytest.raises(SystemExit, match="no 'results' list"):
        tool.load([str(p)])


def test_flat_cost_names_the_points_under_it(tmp_path, capsys):
    """A point misses the flat-cost target where its rate is under 0.8 of its line's rate at the largest N: 0.5 of
    it misses, 0.85 does not, and a line of one point has nothing to miss."""
    tool = load_tool("plot_bench")
    a = tmp_path / "a.json"
    a.write_text(json.dumps({"meta": {}, "results": [_row(10**5, 2.5e9), _row(10**6, 4.25e9), _row(10**7, 5e9),
                                                      _row(10**6, 2e9, dim=3)]}))
    best = tool.load([str(a)])
    misses = tool.flat_misses(best)
    assert [(k, n) for k, n, _ in misses] == [((2, "scatter", "cpu"), 10**5)]
    assert misses[0][2] == pytest.approx(0.5)
    out = tmp_path / "p.png"
    assert tool.main([str(a), "--out", str(out), "--flat"]) == 0
    assert "N = 1e+05 runs at 0.500 of its largest N's rate" in capsys.readouterr().out


def test_fixed_cost_fit_recovers_a_line_and_the_target_s_allowance(capsys, tmp_path):
    """Rates made from t(N) = a + b N exactly give a and b back (to rounding), and the allowance a_max is the fixed
    cost at which the smallest N runs at exactly 0.8 of the largest N's rate: at a = a_max the ratio is 0.8."""
    tool = load_tool("plot_bench")
    a, b = 17.6e-6, 0.18e-9  # [s a step], [s a particle-step]: about the H100's 2D line (session 55)
    rows = [_row(n, n / (a + b * n)) for n in (10**5, 10**6, 10**7)]
    p = tmp_path / "a.json"
    p.write_text(json.dumps({"meta": {}, "results": rows}))
    best = tool.load([str(p)])
    fa, fb, fmax = tool.fixed_cost_fit(best[(2, "scatter", "cpu")])
    assert fa == pytest.approx(a, rel=1e-9) and fb == pytest.approx(b, rel=1e-9)
    rate = [n / (fmax + b * n) for n in (10**5, 10**7)]
    assert rate[0] / rate[1] == pytest.approx(tool.FLAT, rel=1e-12)
    assert tool.fixed_cost_fit({n: best[(2, "scatter", "cpu")][n] for n in (10**5, 10**7)}) is None  # two points
    assert tool.main([str(p), "--out", str(tmp_path / "p.png"), "--flat"]) == 0
    assert "fits t(N) = 17.6 us + 0.180 ns x N a step" in capsys.readouterr().out
