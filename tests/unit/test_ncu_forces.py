"""tools/ncu_forces.py: the steps a kernel profiler picks out are ordinary launches of the bench packing."""

from __future__ import annotations

from tests.unit.tools_module import load_tool


def test_profiled_steps_are_uncaptured_launches_of_the_bench_packing(device):
    """Graphs off: every step launches integrate and the force pass itself (ncu -k picks them by name) and no
    graph is captured; the packing is the bench's (hexagonal discs: 3 half-list pairs a disc)."""
    r = load_tool("ncu_forces").run(2, 600, device, warm=4, steps=3)
    assert r["graph_captures"] == 0
    assert r["launched"]["integrate"] >= 7 and r["launched"]["forces"] >= 7, r["launched"]
    assert 2.8 <= r["pairs"] / r["n"] <= 3.0, r  # (a finite hexagonal block: the edges have fewer)
