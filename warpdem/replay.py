"""``warpdem replay``: look at a recorded run again, without the simulator (no Warp, no GPU).

    warpdem replay RUN.mcap                          # what the file holds
    warpdem replay RUN.mcap --rrd OUT.rrd [--spawn]  # convert to a rerun recording (--spawn: view it)
    warpdem replay RUN.mcap --spawn                  # view it in a new rerun viewer (no file)
    warpdem replay RUN.mcap --connect URL            # stream it to a running viewer/server
    warpdem replay RUN.mcap --png DIR [--zoom]       # force-chain figures like the seed's Fig. 4
    warpdem replay RUN.mcap --stats [--json]         # force-chain statistics and arch height per frame

``--frames A:B`` (frame numbers, end excluded), ``--every N``, ``--t-start/--t-end`` (seconds) select
frames for every action. The arch rule (:func:`warpdem.measure.arch.find_arch`) uses the orifice
and arch parameters stored in the recording; ``--orifice X0,Y0,D`` and ``--force-fraction`` override
them. A missing, corrupt or foreign file is one line on stderr and exit status 2; a file cut short
gives its readable frames and a warning. So does a viewer that cannot be had (no rerun-sdk, no
``rerun`` executable on PATH, no display, nothing listening at the ``--connect`` URL): one line,
status 2, checked before any frame is converted.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.frame import Frame
from warpdem.measure.arch import ArchParams, ArchResult, Orifice, find_arch
from warpdem.measure.forcechain import force_chain_stats
from warpdem.writers.base import chain_segments
from warpdem.writers.mcap_writer import McapRun, RecordingError, RecordingWarning
from warpdem.writers.rerun_writer import ViewerError

PROG = "warpdem replay"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``replay`` on the ``warpdem`` command line."""
    p = subparsers.add_parser(
        "replay",
        help="convert, render or analyse a recorded run (MCAP)",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("recording", metavar="RUN.mcap", help="recording written by the MCAP recorder")
    p.add_argument("--rrd", metavar="OUT.rrd", help="write a rerun recording")
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer on the converted frames")
    p.add_argument(
        "--connect",
        metavar="URL",
        help="stream the frames to a rerun viewer or server already listening (rerun+http://HOST:PORT/proxy)",
    )
    p.add_argument(
        "--viewer-port", type=int, default=9876, metavar="PORT", help="--spawn: port of the new viewer (9876)"
    )
    p.add_argument("--png", metavar="DIR", help="render force-chain figures into DIR")
    p.add_argument("--zoom", action="store_true", help="--png: show only the region around the orifice")
    p.add_argument("--dpi", type=int, default=150, help="--png: resolution (default 150)")
    p.add_argument("--stats", action="store_true", help="force-chain statistics and arch height per frame")
    p.add_argument("--json", action="store_true", help="--stats: machine-readable JSON on stdout")
    p.add_argument("--frames", metavar="A:B", help="frame numbers A to B-1 (0-based; A: or :B)")
    p.add_argument("--every", metavar="N", type=int, default=1, help="every N-th selected frame")
    p.add_argument("--t-start", type=float, metavar="S", help="first simulation time [s]")
    p.add_argument("--t-end", type=float, metavar="S", help="last simulation time [s]")
    p.add_argument(
        "--orifice", metavar="X0,Y0,D", help="centre x, y (2D: floor height; 3D: depth, floor z = 0), width [m]"
    )
    p.add_argument("--force-fraction", type=float, help="arch rule: fn threshold / mean fn near the orifice")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)
    return p


class _Fail(Exception):
    pass


def _orifice(args: argparse.Namespace, run: McapRun) -> Orifice | None:
    if args.orifice:
        try:
            x0, y0, d = (float(v) for v in args.orifice.split(","))
            return Orifice(x0, y0, d)
        except ValueError as e:
            raise _Fail(f"--orifice must be X0,Y0,D in metres ({e})") from None
    o = run.scene.get("orifice")
    if o is None:
        return None
    try:
        return Orifice.from_any(o)
    except (ValueError, TypeError, KeyError) as e:
        raise _Fail(f"recording's orifice description is unusable ({e})") from None


def _params(args: argparse.Namespace, run: McapRun) -> ArchParams:
    p = run.scene.get("arch_params")
    d = dict(p) if isinstance(p, Mapping) else {}
    if args.force_fraction is not None:
        d["force_fraction"] = args.force_fraction
    try:
        return ArchParams.from_any(d)
    except ValueError as e:
        raise _Fail(str(e)) from None


def _progress(quiet: bool, total: int | None, what: str) -> Any:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    prog = Progress(
        TextColumn(f"[bold]{what}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=True,
    )
    return prog


def _selected(
    run: McapRun, args: argparse.Namespace, streams: tuple[str, ...] | None = None
) -> Iterator[tuple[int, Frame]]:
    try:
        yield from run.iter_indexed(args.frames, args.every, args.t_start, args.t_end, streams)
    except ValueError as e:
        raise _Fail(str(e)) from None


def _total(run: McapRun, args: argparse.Namespace) -> int | None:
    if run.index is None or args.t_start is not None or args.t_end is not None:
        return None
    from warpdem.writers.mcap_writer import _parse_slice

    try:
        a, b = _parse_slice(args.frames)
    except ValueError:
        return None
    n = len(range(*slice(a, b).indices(len(run.index))))
    return max(0, math.ceil(n / max(args.every, 1)))


# ------------------------------------------------------------------------------------------------
# --png


def render_png(
    frame: Frame,
    path: str | Path,
    *,
    orifice: Orifice | None = None,
    walls: Any = None,
    arch: ArchResult | None = None,
    zoom: bool = False,
    dpi: int = 150,
    slab_d: float = 3.0,
) -> None:
    """One force-chain figure in the style of the seed's Fig. 4: particles as thin circles,
    contacts as black lines whose width is proportional to fn (the frame's strongest at the widest
    line), the aperture in red, the arch (if given) in orange. 3D frames (vertical z, depth y) show
    the slab ``|y - y0| <= slab_d * d / 2`` through the orifice centre, projected on x-z."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import EllipseCollection, LineCollection
    from matplotlib.figure import Figure

    if frame.position is None or frame.radius is None:
        raise ValueError("rendering needs the particles stream (position, radius)")
    pos = np.asarray(frame.position, dtype=np.float64)
    rad = np.asarray(frame.radius, dtype=np.float64)
    keep_p = np.ones(pos.shape[0], dtype=bool)
    seg = chain_segments(frame) if frame.fn is not None else None
    fn = None if seg is None else np.asarray(frame.fn, dtype=np.float64)
    cols = [0, 1] if frame.dim == 2 else [0, 2]  # (horizontal x, vertical)
    if frame.dim == 3:
        y0 = orifice.y0 if orifice is not None else float(np.median(pos[:, 1]))
        half = 0.5 * slab_d * 2 * float(rad.mean()) if rad.size else 0.0
        keep_p = np.abs(pos[:, 1] - y0) <= half
        if seg is not None:
            ks = np.all(np.abs(seg[:, :, 1] - y0) <= half, axis=1)
            seg, fn = seg[ks], fn[ks]
    h0 = None if orifice is None else (orifice.y0 if frame.dim == 2 else orifice.z0)  # floor height
    xy = pos[keep_p][:, cols]
    r = rad[keep_p]
    if xy.shape[0]:
        lo = (xy - r[:, None]).min(axis=0)
        hi = (xy + r[:, None]).max(axis=0)
    else:
        lo, hi = np.zeros(2), np.ones(2)
    if r.size:
        lo, hi = lo - r.mean(), hi + r.mean()
    if zoom and orifice is not None:
        D = orifice.width
        lo = np.array([orifice.x0 - 2 * D, h0 - D])
        hi = np.array([orifice.x0 + 2 * D, h0 + 4 * D])
    span = np.maximum(hi - lo, 1e-12)
    width_in = 7.0
    height_in = float(np.clip(width_in * span[1] / span[0], 2.0, 14.0))
    fig = Figure(figsize=(width_in, height_in + 0.5))
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.96 * height_in / (height_in + 0.5)))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_axis_off()
    pts_per_m = 0.96 * width_in * 72.0 / span[0]
    if xy.shape[0]:
        ax.add_collection(
            EllipseCollection(
                2 * r,
                2 * r,
                np.zeros_like(r),
                units="xy",
                offsets=xy,
                offset_transform=ax.transData,
                facecolors="none",
                edgecolors="0.55",
                linewidths=0.3,
            )
        )
    fmax = 0.0
    if seg is not None and fn is not None and fn.size:
        fmax = float(fn.max())
        d_pts = 2 * float(r.mean()) * pts_per_m if r.size else 2.0
        lw_max = float(np.clip(0.6 * d_pts, 0.8, 8.0))
        if fmax > 0:
            vis = fn > 0
            ax.add_collection(
                LineCollection(
                    seg[vis][:, :, cols], linewidths=lw_max * fn[vis] / fmax, colors="k", capstyle="round"
                )
            )
    for w in walls or ():
        if isinstance(w, Mapping) and w.get("p0") is not None:
            p0, p1 = np.asarray(w["p0"], float), np.asarray(w["p1"], float)
            ax.plot([p0[0], p1[0]], [p0[1], p1[1]], color="0.3", lw=1.5, solid_capstyle="round")
    if orifice is not None:
        D = orifice.width
        ax.plot([orifice.x0 - D / 2, orifice.x0 + D / 2], [h0, h0], color="red", lw=2.5)
        for s in (-1, 1):
            ax.plot(
                [orifice.x0 + s * D / 2] * 2,
                [h0 - 0.15 * D, h0 + 0.15 * D],
                color="red",
                lw=1.5,
            )
    title = f"t = {frame.time:.4f} s   step {frame.step}   max fn = {fmax:.3g} N (line width ∝ fn)"
    if arch is not None:
        if arch.found and frame.id is not None:
            order = np.argsort(frame.id, kind="stable")
            k = order[np.searchsorted(frame.id[order], np.asarray(arch.particle_ids, dtype=np.int64))]
            ax.plot(pos[k, 0], pos[k, cols[1]], color="darkorange", lw=1.2, alpha=0.9)
            title += f"\narch S = {1e3 * arch.height_m:.1f} mm above the orifice"
        else:
            title += f"\nno arch: {arch.reason}"
    fig.suptitle(title, fontsize=8, y=0.995, va="top")
    fig.savefig(str(path), dpi=dpi)


def _do_png(run: McapRun, args: argparse.Namespace, orifice: Orifice | None, params: ArchParams) -> int:
    out = Path(args.png)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _Fail(f"cannot create {out}: {e.strerror}") from None
    if "particles" not in run.streams:
        raise _Fail("recording has no particles stream: nothing to draw")
    walls = run.scene.get("walls")
    n = 0
    with _progress(args.quiet, _total(run, args), "rendering") as prog:
        task = prog.add_task("png", total=_total(run, args))
        for k, fr in _selected(run, args, ("particles", "contacts")):
            arch = None
            if orifice is not None and fr.fn is not None:
                arch = find_arch(fr, orifice, params)
            render_png(
                fr,
                out / f"frame_{k:05d}.png",
                orifice=orifice,
                walls=walls,
                arch=arch,
                zoom=args.zoom,
                dpi=args.dpi,
                slab_d=params.slab_d,
            )
            n += 1
            prog.advance(task)
    print(f"{n} figure(s) written to {out}", file=sys.stderr)
    return n


# ------------------------------------------------------------------------------------------------
# --rrd / --spawn


def _do_rrd(run: McapRun, args: argparse.Namespace, orifice: Orifice | None, params: ArchParams) -> int:
    from warpdem.writers.options import RerunOptions
    from warpdem.writers.rerun_writer import RerunWriter

    if args.spawn and args.connect:
        raise _Fail("give --spawn or --connect, not both")
    try:
        opts = RerunOptions(
            streams=run.streams,
            path=args.rrd,
            spawn=bool(args.spawn),
            connect=args.connect,
            viewer_port=args.viewer_port,
        )
    except ValueError as e:
        raise _Fail(f"--connect/--viewer-port: {e}") from None
    keys = {"rerun": "--rrd/--spawn/--connect", "spawn": "--spawn", "connect": "--connect"}
    w = RerunWriter(opts, keys=keys)
    meta: dict[str, Any] = {"run_id": run.run_id or None, "walls": run.scene.get("walls")}
    if orifice is not None:
        meta["orifice"] = orifice.to_dict()
    w.open(meta, run.dt, run.dim)
    n = 0
    try:
        with _progress(args.quiet, _total(run, args), "converting") as prog:
            task = prog.add_task("rrd", total=_total(run, args))
            for _k, fr in _selected(run, args):
                w.write(fr)
                if orifice is not None and fr.fn is not None and fr.position is not None:
                    w.log_arch(fr, find_arch(fr, orifice, params))
                n += 1
                prog.advance(task)
    finally:
        w.close()
    if args.rrd:
        print(f"{n} frame(s) written to {args.rrd}", file=sys.stderr)
    if w.viewer_url:
        print(f"{n} frame(s) sent to the rerun viewer at {w.viewer_url}", file=sys.stderr)
    return n


# ------------------------------------------------------------------------------------------------
# --stats


def frame_stats(frame: Frame, orifice: Orifice | None, params: ArchParams) -> dict[str, Any]:
    """The statistics ``--stats`` reports for one frame (the same functions the run loop uses)."""
    out: dict[str, Any] = {"step": frame.step, "time_s": frame.time}
    out["force_chains"] = force_chain_stats(frame).to_dict()
    if orifice is not None and frame.position is not None:
        out["arch"] = find_arch(frame, orifice, params).to_dict()
    else:
        out["arch"] = None
    return out


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Summary over frames: arch height mean and (population) std over the frames with an arch,
    the fraction of frames with one, and the mean of the per-frame mean fn and coordination."""
    S = [r["arch"]["height_m"] for r in rows if r["arch"] and r["arch"]["found"]]
    measured = [r for r in rows if r["arch"] is not None]
    fnm = [r["force_chains"]["fn_mean_N"] for r in rows if r["force_chains"]["fn_mean_N"] is not None]
    z = [r["force_chains"]["coordination"] for r in rows if r["force_chains"]["coordination"] is not None]
    return {
        "frames": len(rows),
        "arch_frames": len(S),
        "arch_fraction": (len(S) / len(measured)) if measured else None,
        "arch_height_mean_m": float(np.mean(S)) if S else None,
        "arch_height_std_m": float(np.std(S)) if S else None,
        "fn_mean_N": float(np.mean(fnm)) if fnm else None,
        "coordination_mean": float(np.mean(z)) if z else None,
    }


def _fmt(v: Any, scale: float = 1.0, spec: str = ".3g") -> str:
    return "-" if v is None else format(v * scale, spec)


def _do_stats(run: McapRun, args: argparse.Namespace, orifice: Orifice | None, params: ArchParams) -> None:
    if "contacts" not in run.streams:
        raise _Fail("recording has no contacts stream: no force-chain statistics")
    rows: list[dict[str, Any]] = []
    with _progress(args.quiet or args.json, _total(run, args), "analysing") as prog:
        task = prog.add_task("stats", total=_total(run, args))
        for k, fr in _selected(run, args, ("particles", "contacts")):
            row = frame_stats(fr, orifice, params)
            row["frame"] = k
            rows.append(row)
            prog.advance(task)
    summary = summarize(rows)
    if args.json:
        doc = {
            "file": str(run.path),
            "orifice": orifice.to_dict() if orifice else None,
            "arch_params": params.to_dict(),
            "frames": rows,
            "summary": summary,
            "warnings": run.warnings,
        }
        json.dump(doc, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return
    from rich.console import Console
    from rich.table import Table

    console = Console()
    if not console.is_terminal:
        console = Console(width=150)
    t = Table(title=f"{run.path.name}: force chains and arch", title_justify="left")
    for c in (
        "frame",
        "step",
        "t [s]",
        "contacts",
        "<fn> [N]",
        "max fn [N]",
        "strong",
        "Z",
        "arch S [mm]",
        "apex x [mm]",
        "n",
    ):
        t.add_column(c, justify="right")
    t.add_column("note")
    for r in rows:
        fc, a = r["force_chains"], r["arch"]
        t.add_row(
            str(r["frame"]),
            str(r["step"]),
            f"{r['time_s']:.4f}",
            str(fc["contact_count"]),
            _fmt(fc["fn_mean_N"]),
            _fmt(fc["fn_max_N"]),
            _fmt(fc["strong_fraction"], spec=".2f"),
            _fmt(fc["coordination"], spec=".2f"),
            _fmt(a and a["height_m"], 1e3, ".2f"),
            _fmt(a and a["apex_x_m"], 1e3, ".2f"),
            str(len(a["particle_ids"])) if a and a["found"] else "-",
            "" if a is None else (a["reason"] if not a["found"] else ""),
        )
    console.print(t)
    s = summary
    note = (
        "" if orifice is not None else "  (no orifice in the recording: give --orifice X0,Y0,D for the arch)"
    )
    console.print(
        f"{s['frames']} frames; arch in {s['arch_frames']} "
        f"({_fmt(s['arch_fraction'], 100, '.0f')} %); S = {_fmt(s['arch_height_mean_m'], 1e3, '.2f')} "
        f"± {_fmt(s['arch_height_std_m'], 1e3, '.2f')} mm (mean ± std); <fn> = {_fmt(s['fn_mean_N'])} N; "
        f"Z = {_fmt(s['coordination_mean'], spec='.2f')}{note}"
    )


def _do_info(run: McapRun) -> None:
    n = len(run.index) if run.index is not None else None
    print(f"{run.path}: warpdem recording, {run.dim}D, dt = {run.dt:g} s, {run.size_bytes / 1e6:.1f} MB")
    print(
        f"  streams: {', '.join(run.streams)}; float dtype: {run.float_dtype}; "
        f"frames: {n if n is not None else '?'}"
    )
    if run.index:
        print(
            f"  time {run.index[0][1]:g} .. {run.index[-1][1]:g} s, "
            f"steps {run.index[0][0]} .. {run.index[-1][0]}"
        )
    if run.versions:
        print("  written by " + ", ".join(f"{k} {v}" for k, v in sorted(run.versions.items())))
    if "orifice" in run.scene:
        print(f"  orifice: {run.scene['orifice']}")


def main(args: argparse.Namespace) -> int:
    """Entry point of ``warpdem replay`` (returns the exit status)."""
    path = args.recording
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        try:
            if args.every < 1:
                raise _Fail(f"--every must be >= 1, got {args.every}")
            if args.dpi < 1:
                raise _Fail(f"--dpi must be >= 1, got {args.dpi}")
            run = McapRun(path)
            orifice = _orifice(args, run)
            params = _params(args, run)
            did = False
            if args.stats:
                _do_stats(run, args, orifice, params)
                did = True
            if args.png:
                _do_png(run, args, orifice, params)
                did = True
            if args.rrd or args.spawn or args.connect:
                _do_rrd(run, args, orifice, params)
                did = True
            if not did:
                _do_info(run)
        except RecordingError as e:
            print(f"{PROG}: {path}: {e}", file=sys.stderr)
            return 2
        except _Fail as e:
            print(f"{PROG}: {path}: {e}", file=sys.stderr)
            return 2
        except ViewerError as e:
            print(f"{PROG}: {e}", file=sys.stderr)
            return 2
        except OSError as e:
            print(f"{PROG}: {path}: {e.strerror or e}", file=sys.stderr)
            return 2
    for w in run.warnings:
        print(f"{PROG}: warning: {path}: {w}", file=sys.stderr)
    return 0
