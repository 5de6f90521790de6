"""tools/profile_step.py: its host timers count what the step loop does (timings are not asserted)."""

from __future__ import annotations

from tests.unit.tools_module import load_tool


def test_host_timers_count_the_rebuilds_and_the_flag_reads(device):
    """On a packing at rest every rebuild is a forced one: steps / K of them, each timed once; the
    flag is read once per step (sync 1) or once per block (sync 8) plus once per rebuild's stop."""
    prof = load_tool("profile_step")
    one = prof.profile(2, 400, device, 120, 20, 60, "float32", sync_every=1)
    assert one["host"]["rebuild"]["calls"] == 120 // 20
    assert one["host"]["read_status"]["calls"] == 120  # stepping one by one reads after every step
    blocks = prof.profile(2, 400, device, 120, 20, 60, "float32", sync_every=8)
    h = blocks["host"]
    # deferred: queue_blocks; adopted: a speculative rebuild (CUDA, speculate_rebuild), queued behind its block
    late = h["rebuild_deferred"]["calls"] + h["adopt_rebuild"]["calls"]
    assert h["rebuild"]["calls"] + late == 120 // 20
    assert h["rebuild_finish"]["calls"] == late
    # blocks of 8 (7 before each output step) stopped at each of the 6 rebuilds: far fewer reads than steps
    # (with queue_blocks a block's read is _take; a block queued behind one read with it makes fewer reads)
    reads = blocks["host"]["read_status"]["calls"] + blocks["host"]["take"]["calls"]
    assert 6 <= reads < 120 // 2, reads
    for r in (one, blocks):
        assert all(h["ms"] >= 0.0 for h in r["host"].values())
