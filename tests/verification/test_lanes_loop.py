"""The lane pass's CUDA code, checked on the CPU (change 102's ops, session 50).

Each lane op is native code with two branches: clang's vector types (the CPU) and a loop over the eight lanes
(CUDA, and any other compiler). The GPU sessions that would run the loops have not come, so here the CPU is made
to take the loops (``WARPDEM_LANES_LOOP=1``, read when :mod:`warpdem.engine.lanes` is imported, hence a process of
its own) and two checks run in it: every op against numpy's float32 to the bit (tests/unit/test_lanes_ops.py) and
every contact's terms of the lane pass against the scatter pass's (the per-contact comparison of
tests/verification/test_lanes.py, float32 rounding). What this cannot check is CUDA's compiler: that the same loops
compile for sm_90 is tools/cuda_build_check.py's job.
"""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_cuda_lane_loops_pass_the_lane_tests_on_the_cpu():
    # (ROOT ahead of the caller's path, which may hold warp itself: the GPU machine's /tmp/site)
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "WARPDEM_LANES_LOOP": "1", "PYTHONPATH": path}
    code = "import warpdem.engine.lanes as L; assert L._LOOP == '1' and '#if 1' in L._GATHER8; print('loops')"
    probe = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True)
    assert probe.returncode == 0 and probe.stdout.strip() == "loops", probe.stderr  # (the switch took: no vectors)
    cmd = [
        sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "cpu",
        "tests/unit/test_lanes_ops.py",
        "tests/verification/test_lanes.py::test_lane_pass_gives_each_contact_the_scatter_pass_terms",
    ]
    r = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=900)
    tail = "\n".join(r.stdout.splitlines()[-15:])
    assert r.returncode == 0, tail
    last = r.stdout.strip().splitlines()[-1]
    assert " passed" in last and "failed" not in last and "skipped" not in last, last
    assert int(last.split(" passed")[0].split()[-1]) >= 12, last  # 2 op tests + 10 scenes x books (none skipped)
