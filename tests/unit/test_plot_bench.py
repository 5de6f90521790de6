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
