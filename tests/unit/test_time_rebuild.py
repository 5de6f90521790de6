"""tools/time_rebuild.py: a rebuild's host time split by kernel (the pair and wall searches' count and fill
passes apart), the parts inside the whole, and the argument check."""

from __future__ import annotations

import pytest

from tests.unit.tools_module import load_tool


@pytest.mark.parametrize("sort", ["count", "radix"])
def test_parts_are_inside_the_rebuild_and_the_searches_split(sort, monkeypatch):
    monkeypatch.setenv("WARPDEM_CELL_SORT", sort)
    tool = load_tool("time_rebuild")
    r = tool.time_rebuild(2, 300, repeat=3)
    calls = r["calls_per_rebuild"]
    # one count and one fill pass of each search a rebuild, each under its own name, and the cell sort's passes
    sorts = ("cell_keys_count", "cell_scatter", "cell_order") if sort == "count" else ("radix_sort", "cell_bounds")
    for name in ("pair_search#0", "pair_search#1", "wall_search#0", "wall_search#1") + sorts:
        assert calls[name] == 1.0, (name, calls)
    assert calls["scan"] == (3.0 if sort == "count" else 2.0)  # (the lists' scans, and the counting sort's)
    parts = r["parts_us"]
    assert parts["other"] >= 0.0  # the parts are timed inside the rebuild: they cannot add up to more
    assert sum(parts.values()) == pytest.approx(r["rebuild_us"], rel=1e-9)
    assert 0.0 < r["rebuild_min_us"] <= r["rebuild_us"]
    for name, fast in r["parts_min_us"].items():
        assert 0.0 < fast <= parts[name] * (1 + 1e-9), name


def test_repeat_must_be_positive(capsys):
    tool = load_tool("time_rebuild")
    with pytest.raises(SystemExit):
        tool.main(["--repeat", "0"])
    assert "--repeat must be >= 1, got 0" in capsys.readouterr().err


def test_the_threads_parts_are_named_and_inside_the_rebuild():
    """On two CPU threads the searches' blocks run in parallel calls and the gather and list_span in split
    launches: each is timed under its name (``(threads)``), once a rebuild, and the parts stay inside the whole (a
    nested launch timed twice would break the sum)."""
    tool = load_tool("time_rebuild")
    r = tool.time_rebuild(2, 6000, repeat=3, cpu_threads=2)
    calls, parts = r["calls_per_rebuild"], r["parts_us"]
    for name in ("pair_search#0 (threads)", "pair_search#1 (threads)", "wall_search#0 (threads)",
                 "wall_search#1 (threads)", "reorder (threads)", "list_span (threads)"):
        assert calls.get(name) == 1.0, (name, calls)
    assert "pair_search#0" not in calls and "reorder" not in calls  # (not also under the serial names)
    assert parts["other"] >= 0.0
    assert sum(parts.values()) == pytest.approx(r["rebuild_us"], rel=1e-9)
