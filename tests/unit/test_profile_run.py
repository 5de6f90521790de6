"""tools/profile_run.py: its host timers and the cProfile table count what the run did (timings
are not asserted)."""

from __future__ import annotations

import json

from tests.unit.tools_module import ROOT, load_tool


def test_profile_run_books_every_rebuild_and_prints_the_profile(tmp_path, capsys):
    """The CI scene on the CPU, cut short: each rebuild of the run is timed once, the steps launched
    are at least the steps taken, and ``--cprofile`` prints cProfile's table sorted by own time."""
    out = tmp_path / "prof.json"
    rc = load_tool("profile_run").main([
        str(ROOT / "configs" / "hopper2d_ci.toml"), "--device", "cpu", "--out", str(tmp_path / "run"),
        "--set", "run.settle_max_s=0.05", "--set", "run.discharge_max_s=0.15", "--set", "run.steady_skip_start_s=0.05",
        "--cprofile", "8", "--json", str(out),
    ])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "Ordered by: internal time" in printed and "tottime" in printed
    r = json.loads(out.read_text())
    assert r["steps"] > 0 and r["rebuilds"] >= 1
    assert r["host"]["_rebuild"]["calls"] == r["rebuilds"]
    assert r["host"]["_integrate"]["calls"] >= r["steps"]  # (one per step taken; a deferred block may add empty ones)
    assert r["empty_steps"] >= 0
