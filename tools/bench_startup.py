"""Time to first step of a scene (issue 8: compile time, cold kernel cache and warm start).

Each case runs in a fresh Python process (``python3 -c``): ``import warpdem``, load and validate
the scene, build the hopper simulation (fill included), run ONE step and synchronise. The time
is measured from before the interpreter starts (``subprocess`` wall clock) to the end of that
step, so interpreter start-up and imports count. ``cold``: an empty Warp kernel cache
(``WARP_CACHE_PATH`` = a new temporary folder), every kernel compiled; ``warm``: the same
folder again, kernels loaded from it. Best of ``--repeat`` for warm (cold is one run per
repeat, each with a new cache).

``--profile FILE``: one more warm run of the first scene under cProfile, the 40 costliest calls
(cumulative) written to FILE, to see where a warm start goes; ``interpreter_s`` in the JSON is a
bare ``python3 -c pass`` (the part of the wall that no import or build explains).

    python3 tools/bench_startup.py [--scene configs/hopper2d_ci.toml ...] [--device cpu] [--repeat 3] [--json FILE]
                                   [--profile FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

def child_code() -> str:
    return (
        "import sys, time, json\n"
        "t0 = time.perf_counter()\n"
        "import warp as wp\n"
        "wp.config.quiet = True\n"
        "from warpdem.config import load_config\n"
        "from warpdem.run import build_simulation\n"
        "t1 = time.perf_counter()\n"
        "cfg = load_config(sys.argv[1])\n"
        "out = build_simulation(cfg, device=sys.argv[2])\n"
        "sim = out[0] if isinstance(out, tuple) else out\n"
        "t2 = time.perf_counter()\n"
        "sim.advance(1)\n"
        "wp.synchronize()\n"
        "t3 = time.perf_counter()\n"
        "print(json.dumps({'import_s': t1 - t0, 'build_s': t2 - t1, 'first_step_s': t3 - t2}))\n"
    )


def one(scene: str, device: str, cache: str, profile: str | None = None) -> dict:
    env = dict(os.environ, WARP_CACHE_PATH=cache, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-c", child_code(), scene, device]
    if profile:  # the child's code from a file, under cProfile (its stats to profile + ".prof")
        code = Path(cache) / "child.py"
        code.write_text(child_code())
        cmd = [sys.executable, "-m", "cProfile", "-o", profile + ".prof", str(code), scene, device]
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"bench_startup: {scene} on {device} failed:\n{p.stderr[-2000:]}")
    parts = json.loads(p.stdout.strip().splitlines()[-1])
    return {"wall_to_first_step_s": wall, **parts}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["configs/hopper2d_ci.toml"])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--profile", help="write the 40 costliest calls of one more warm start (cProfile) here")
    a = ap.parse_args(argv)
    rows = []
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    interpreter_s = time.perf_counter() - t
    for scene in a.scene:
        for rep in range(a.repeat):
            with tempfile.TemporaryDirectory(prefix="warpdem_cache_") as cache:
                cold = one(scene, a.device, cache)
                warm = one(scene, a.device, cache)
                if a.profile and rep == a.repeat - 1 and scene == a.scene[0]:
                    one(scene, a.device, cache, a.profile)
                    import pstats

                    with open(a.profile, "w") as fh:
                        pstats.Stats(a.profile + ".prof", stream=fh).sort_stats("cumulative").print_stats(40)
                    print(f"wrote {a.profile}")
            rows.append({"scene": scene, "device": a.device, "repeat": rep, "cold": cold, "warm": warm})
    print(f"{'scene':32s} {'device':7s} {'case':5s} {'to first step s':>16s} {'imports s':>10s} "
          f"{'build s':>8s} {'1st step s':>10s}")
    summary = []
    for scene in a.scene:
        mine = [r for r in rows if r["scene"] == scene]
        for case in ("cold", "warm"):
            best = min((r[case] for r in mine), key=lambda c: c["wall_to_first_step_s"])
            summary.append({"scene": scene, "device": a.device, "case": case, **best})
            print(f"{scene:32s} {a.device:7s} {case:5s} {best['wall_to_first_step_s']:16.2f} {best['import_s']:10.2f} "
                  f"{best['build_s']:8.2f} {best['first_step_s']:10.2f}")
    print(f"(a bare interpreter start: {interpreter_s:.2f} s)")
    if a.json:
        Path(a.json).write_text(json.dumps({"best": summary, "runs": rows, "interpreter_s": interpreter_s}, indent=2))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
