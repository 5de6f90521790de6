"""The CUDA code of the engine's CUDA feature sets compiles, checked on a machine without a GPU
(``tools/cuda_build_check.py``: NVRTC from Warp's wheel, sm_90, nothing run). The step's kernels carry the native
CUDA snippets (128-bit reductions, the warp books and hand-over, change 97's displacement bound); session 43
found one that NVRTC refused only once a GPU ran it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.unit.tools_module import ROOT, load_tool


@pytest.mark.parametrize("disp_bound", [False, True])
def test_the_step_kernels_compile_for_sm90(disp_bound):
    tool = load_tool("cuda_build_check")
    rows = tool.check([2, 3], 90, disp_bound, ("integrate", "forces", "forces_store"))
    assert len(rows) == 6
    assert all(r["ok"] for r in rows), [r["error"] for r in rows if not r["ok"]]


def test_the_lane_pass_kernels_compile_for_sm90():
    """The lane pass as a CUDA Simulation builds it (8 lanes, rows sorted by count, unpacked): its lane ops' CUDA
    branch (loops, not clang's vector types; tests/verification/test_lanes_loop.py runs those loops on the CPU) and
    its partner sums by atomics compile for sm_90, in 2D and 3D."""
    tool = load_tool("cuda_build_check")
    f = tool.lane_features(2, False)
    assert (f.list_lanes, f.packed, f.lane_pack, f.wall_rows) == (8, 0, False, False) and f.list_sort > 0
    rows = tool.check([2, 3], 90, False, (), lanes=True)
    assert sorted((r["kernel"], r["dim"]) for r in rows) == sorted(
        (k, d) for k in tool.LANE_KERNELS for d in (2, 3))
    assert all(r["ok"] for r in rows), [r["error"] for r in rows if not r["ok"]]


def test_a_snippet_that_does_not_compile_fails():
    """The check can fail: change 97's first snippet, with an identifier NVRTC lacks, is caught (run in a fresh
    interpreter, so that no other test builds a kernel from the patched snippet)."""
    code = """
import sys
sys.path.insert(0, {root!r})
from warpdem.engine import kernels
kernels._DISP_NOTE = kernels._DISP_NOTE.replace("0x7f800000u", "__builtin_huge_valf()")
kernels.disp_note = kernels.wp.func_native(kernels._DISP_NOTE)(kernels.disp_note.func)
from tests.unit.tools_module import load_tool
rows = load_tool("cuda_build_check").check([2], 90, True, ("integrate",))
print("RESULT", rows[0]["ok"], rows[0]["error"][:60])
"""
    out = subprocess.run([sys.executable, "-c", code.format(root=str(ROOT))], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert "RESULT False" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]
    assert "__builtin_huge_valf" in out.stdout + out.stderr  # (NVRTC's own message)
