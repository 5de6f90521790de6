"""Cost of recording force chains for a 60 fps replay: a scene run with no recorder, MCAP only and
MCAP + rerun, interleaved and repeated (best of N), on one device.

The rate. A replay at ``--fps`` frames per second (60) shown at ``--speed`` seconds of simulated
time per second of replay (1: real time) needs one frame every ``speed / fps`` seconds of simulated
time: ``output.mcap.every_s = 1/60 s`` at real time, ``1/600 s`` for a 10x slow motion (``--speed
0.1``). Every frame holds all streams (particles, contacts, scalars), unthinned, over the whole run
(settling and discharge): what `warpdem replay` needs to redraw the force chains of every frame.

What is measured, per mode (best of ``--repeat`` runs, each a full ``warpdem.run.run``):
    wall_s            wall time of the run (build, fill, settle, discharge, outputs) [s]
    overhead_pct      (wall - wall of "none") / wall of "none" * 100: everything, but as noisy as the
                      walls (a shared CPU: +-10 %)
    recorder_pct      frames * (copy_ms + write_ms + rrd_write_ms) / wall of "none" * 100: the timed
                      recorder work alone (not the loop stopping at frame steps, which on CUDA splits
                      captured step blocks)
    frames            frames in the MCAP file
    mcap_MB, rrd_MB   file sizes [MB = 1e6 B]
    B_per_frame       MCAP file bytes / frames
    B_per_contact     MCAP file bytes / contacts recorded (all streams charged to the contacts:
                      an upper bound); raw_B_per_contact: the contact messages before compression
    copy_ms           device -> host copy of a recorded frame (Simulation.frame from the loop), mean [ms]
    write_ms          MCAP writer per frame (encode, compress, write) [ms]; rrd_write_ms: rerun's
    read_ms           reading the MCAP back (McapRun.frames, all streams) per frame [ms]

    python3 tools/bench_recording.py                              # the seed scene, 2 repeats
    python3 tools/bench_recording.py configs/hopper2d_ci.toml --repeat 3 --json out.json
    python3 tools/bench_recording.py --set run.discharge_max_s=0.5 --set particles.count=3000

Progress goes to stderr, the table to stdout. No GPU needed: ``--device`` as for ``warpdem run``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

MODES = ("none", "mcap", "mcap+rerun")


class _Timer:
    """Wraps a method of a class, adding the seconds spent in it (and the calls) while active;
    with ``caller``, only the calls made from a function of that name."""

    def __init__(self, cls: type, name: str, caller: str | None = None) -> None:
        self.cls, self.name, self.caller = cls, name, caller
        self.seconds = 0.0
        self.calls = 0

    def __enter__(self) -> _Timer:
        orig = self.orig = getattr(self.cls, self.name)

        def timed(obj: Any, *a: Any, **kw: Any) -> Any:
            if self.caller is not None and sys._getframe(1).f_code.co_name != self.caller:
                return orig(obj, *a, **kw)
            t0 = time.perf_counter()
            try:
                return orig(obj, *a, **kw)
            finally:
                self.seconds += time.perf_counter() - t0
                self.calls += 1

        setattr(self.cls, self.name, timed)
        return self

    def __exit__(self, *exc: object) -> None:
        setattr(self.cls, self.name, self.orig)


def _mcap_stats(path: Path) -> dict[str, Any]:
    """Frames, contacts, raw bytes per topic and the read time per frame of an MCAP recording."""
    from warpdem.writers.mcap_writer import McapRun

    t0 = time.perf_counter()
    run = McapRun(path)
    frames = contacts = 0
    for fr in run.frames():
        frames += 1
        contacts += 0 if fr.fn is None else int(fr.fn.size)
    read_s = time.perf_counter() - t0
    raw: dict[str, int] = {}
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        for _schema, channel, msg in make_reader(fh).iter_messages():
            raw[channel.topic] = raw.get(channel.topic, 0) + len(msg.data)
    size = path.stat().st_size
    return {
        "frames": frames,
        "contacts_total": contacts,
        "contacts_per_frame": contacts / frames if frames else None,
        "mcap_bytes": size,
        "raw_bytes_by_topic": raw,
        "B_per_frame": size / frames if frames else None,
        "B_per_contact": size / contacts if contacts else None,
        "raw_B_per_contact": raw.get("/warpdem/contacts", 0) / contacts if contacts else None,
        "read_ms": 1e3 * read_s / frames if frames else None,
    }


def _one_run(scene: str, overrides: list[str], mode: str, every_s: float, work: Path, device: str | None) -> dict:
    from warpdem.config import load_config
    from warpdem.engine.simulation import Simulation
    from warpdem.run import run
    from warpdem.writers.mcap_writer import McapWriter

    out = work / f"{mode.replace('+', '_')}_{time.monotonic_ns()}"
    ov = [*overrides, f"output.dir={json.dumps(str(out))}", "output.quiet=true", "output.progress=false"]
    if mode in ("mcap", "mcap+rerun"):
        ov.append(f"output.mcap={{every_s={every_s!r}}}")
    if mode == "mcap+rerun":
        ov.append(f"output.rerun={{every_s={every_s!r}}}")
    cfg = load_config(scene, ov)
    # the recorder's copies only: the run loop's _advance_to calls sim.frame for the writers
    timers = [_Timer(Simulation, "frame", caller="_advance_to"), _Timer(McapWriter, "_write")]
    if mode == "mcap+rerun":
        from warpdem.writers.rerun_writer import RerunWriter

        timers.append(_Timer(RerunWriter, "_write"))
    for t in timers:
        t.__enter__()
    t0 = time.perf_counter()
    try:
        res = run(cfg, device=device, quiet=True)
    finally:
        wall = time.perf_counter() - t0
        for t in reversed(timers):
            t.__exit__()
    row: dict[str, Any] = {
        "mode": mode,
        "wall_s": wall,
        "status": res.status,
        "device": res.device,
        "steps": res.steps,
        "particles": res.particles,
        "dt_s": res.dt_s,
    }
    frames_copied = timers[0].calls
    row["copy_ms"] = 1e3 * timers[0].seconds / frames_copied if frames_copied and mode != "none" else None
    if mode != "none":
        row["write_ms"] = 1e3 * timers[1].seconds / max(timers[1].calls, 1)
        row.update(_mcap_stats(out / "recording.mcap"))
    if mode == "mcap+rerun":
        row["rrd_write_ms"] = 1e3 * timers[2].seconds / max(timers[2].calls, 1)
        rrd = out / "recording.rrd"
        row["rrd_bytes"] = rrd.stat().st_size if rrd.exists() else None
    return row


def _best(rows: list[dict]) -> dict[str, dict]:
    best: dict[str, dict] = {}
    for r in rows:
        if r["mode"] not in best or r["wall_s"] < best[r["mode"]]["wall_s"]:
            best[r["mode"]] = r
    base = best.get("none")
    for r in best.values():
        r["overhead_pct"] = 100.0 * (r["wall_s"] / base["wall_s"] - 1.0) if base else None
        per_frame = sum(r.get(k) or 0.0 for k in ("copy_ms", "write_ms", "rrd_write_ms"))
        r["recorder_pct"] = (
            100.0 * 1e-3 * per_frame * r["frames"] / base["wall_s"] if base and r.get("frames") else None
        )
        r["samples_wall_s"] = sorted(x["wall_s"] for x in rows if x["mode"] == r["mode"])
    return best


def _table(best: dict[str, dict], title: str) -> None:
    from rich.console import Console
    from rich.table import Table

    def f(v: Any, spec: str) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    t = Table(title=title, title_justify="left")
    cols = ["mode", "wall s", "overhead %", "recorder %", "frames", "MCAP MB", "rrd MB", "B/frame", "B/contact",
            "raw B/contact", "copy ms/fr", "write ms/fr", "rrd ms/fr", "read ms/fr"]
    for c in cols:
        t.add_column(c, justify="right")
    for m in MODES:
        r = best.get(m)
        if r is None:
            continue
        t.add_row(
            m,
            f(r["wall_s"], ".2f"),
            f(r.get("overhead_pct"), "+.1f"),
            f(r.get("recorder_pct"), ".1f"),
            f(r.get("frames"), "d"),
            f(r["mcap_bytes"] / 1e6 if r.get("mcap_bytes") else None, ".2f"),
            f(r["rrd_bytes"] / 1e6 if r.get("rrd_bytes") else None, ".2f"),
            f(r.get("B_per_frame"), ",.0f"),
            f(r.get("B_per_contact"), ".1f"),
            f(r.get("raw_B_per_contact"), ".1f"),
            f(r.get("copy_ms"), ".2f"),
            f(r.get("write_ms"), ".2f"),
            f(r.get("rrd_write_ms"), ".2f"),
            f(r.get("read_ms"), ".2f"),
        )
    Console(width=200).print(t)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("scene", nargs="?", default=str(REPO / "configs" / "hopper2d_seed.toml"), help="scene TOML")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as for warpdem run (repeatable), e.g. run.discharge_max_s=0.5")
    ap.add_argument("--device", help="cpu | cuda:0 | auto (default: the scene's numerics.device)")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="what to compare")
    ap.add_argument("--repeat", type=int, default=2, help="runs per mode, interleaved; the best counts (2)")
    ap.add_argument("--fps", type=float, default=60.0, help="replay frame rate [1/s] (60)")
    ap.add_argument("--speed", type=float, default=1.0,
                    help="simulated seconds per second of replay (1: real time; 0.1: 10x slow motion)")
    ap.add_argument("--no-warmup", action="store_true", help="skip the short run that compiles the kernels first")
    ap.add_argument("--json", metavar="PATH", help="write the samples and the best rows as JSON")
    ap.add_argument("--work", metavar="DIR", help="run directories here (kept); default: a temporary folder")
    args = ap.parse_args(argv)
    if args.repeat < 1 or not (args.fps > 0 and args.speed > 0):
        ap.error("--repeat must be >= 1, --fps and --speed > 0")
    if any(m != "none" for m in args.modes):
        try:
            import mcap  # noqa: F401
        except ImportError:
            ap.error("the mcap package is not importable (stage it: tools/gpu/stage-recording-deps.sh)")
    if "mcap+rerun" in args.modes:
        try:
            import rerun  # noqa: F401
        except ImportError:
            print("bench_recording: rerun-sdk not importable: mode mcap+rerun skipped", file=sys.stderr)
            args.modes = [m for m in args.modes if m != "mcap+rerun"]
    os.environ.setdefault("XDG_CONFIG_HOME", str(Path(tempfile.gettempdir()) / "warpdem_xdg"))
    os.environ.setdefault("XDG_DATA_HOME", os.environ["XDG_CONFIG_HOME"])  # rerun's analytics files
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    every_s = args.speed / args.fps
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_recording_"))
    work.mkdir(parents=True, exist_ok=True)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    err = Console(stderr=True)
    from warpdem.config import ConfigError, load_config

    try:
        load_config(args.scene, args.overrides)
    except (ConfigError, FileNotFoundError) as e:
        print(f"bench_recording: {e}", file=sys.stderr)
        return 2
    rows: list[dict] = []
    n_runs = args.repeat * len(args.modes) + (0 if args.no_warmup else 1)
    try:
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=err, disable=not err.is_terminal) as prog:
            task = prog.add_task("runs", total=n_runs)
            if not args.no_warmup:
                short = [*args.overrides, "run.settle_max_s=0.002", "run.discharge_max_s=0.002",
                         "run.steady_skip_start_s=0.001"]
                t0 = time.perf_counter()
                _one_run(args.scene, short, args.modes[-1], every_s, work, args.device)
                err.print(f"warm-up (kernel compile, {args.modes[-1]}): {time.perf_counter() - t0:.1f} s")
                prog.advance(task)
            for k in range(args.repeat):
                order = args.modes[k % len(args.modes):] + args.modes[: k % len(args.modes)]  # rotate
                for mode in order:
                    r = _one_run(args.scene, args.overrides, mode, every_s, work, args.device)
                    r["repeat"] = k
                    rows.append(r)
                    extra = f", {r['frames']} frames, write {r['write_ms']:.2f} ms/frame" if "frames" in r else ""
                    err.print(f"[{len(rows)}/{args.repeat * len(args.modes)}] {mode}: {r['wall_s']:.2f} s wall, "
                              f"{r['steps']} steps, {r['status']}{extra}")
                    prog.advance(task)
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    best = _best(rows)
    any_row = rows[0]
    title = (f"recording cost: {Path(args.scene).name} {' '.join(args.overrides)} on {any_row['device']}, "
             f"{any_row['particles']} particles, {any_row['steps']} steps; one frame every {every_s:.6g} s of "
             f"simulated time ({args.fps:g} fps at {args.speed:g}x); best of {args.repeat}")
    _table(best, title)
    if args.json:
        doc = {
            "scene": args.scene,
            "overrides": args.overrides,
            "fps": args.fps,
            "speed": args.speed,
            "every_s": every_s,
            "repeat": args.repeat,
            "device": any_row["device"],
            "best": best,
            "samples": rows,
        }
        Path(args.json).write_text(json.dumps(doc, indent=1, default=str))
        err.print(f"JSON written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
