"""``warpdem sweep SWEEP.toml [--out DIR]``: run a parameter sweep on Dask (resumable).

Every point runs as an independent Dask task writing a normal ``warpdem run`` directory under
``DIR/runs/``; rerunning the same command skips finished points and reruns failed ones. The
combined table goes to ``DIR/sweep.csv`` (and ``.parquet``); ``--report`` renders the plots and
``DIR/report.md`` from it (as ``warpdem sweep-report DIR`` does).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def add_parser(sub) -> None:
    from warpdem.cli import int_at_least, positive_float

    p = sub.add_parser("sweep", help="run a parameter sweep of a scene on Dask", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", help="sweep TOML (see warpdem/sweep/spec.py and docs/sweeps.md)")
    p.add_argument("--out", help="sweep directory (default: runs/sweeps/<sweep name>)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="use this running Dask cluster, unchanged")
    p.add_argument(
        "--workers", type=int_at_least(1),
        help="embedded CPU cluster: worker processes (default: one per CPU core available)",
    )
    p.add_argument(
        "--workers-per-gpu",
        type=int_at_least(1),
        default=1,
        metavar="K",
        help="embedded GPU cluster: workers sharing each GPU (small scenes leave a GPU mostly idle) [1]",
    )
    p.add_argument("--device", help="cpu | cuda:N | auto: the device of every run (default: per worker / scene)")
    p.add_argument(
        "--time-limit-s",
        type=positive_float,
        metavar="S",
        help="stop cleanly after S seconds (finished runs kept, table written; rerun to resume)",
    )
    p.add_argument("--dry-run", action="store_true", help="validate and list the runs (done or to do); run nothing")
    p.add_argument("--report", action="store_true", help="render the plots and report.md after the sweep")
    p.add_argument("--quiet", action="store_true", help="no progress display or summary")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from warpdem.config import ConfigError
    from warpdem.sweep.execute import is_done, run_sweep
    from warpdem.sweep.spec import load_sweep

    try:
        sweep = load_sweep(args.sweep)
    except ConfigError as exc:
        print(f"warpdem sweep: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / "sweeps" / sweep.name
    if args.dry_run:
        width = max(len(k) for k in sweep.parameters) if sweep.parameters else 0
        print(f"{sweep.name}: {sweep.point_count} point(s) x {len(sweep.seeds)} seed(s) of {sweep.base}")
        for p in sweep.points:
            state = "done" if is_done(out / "runs" / p.name, p) else "to do"
            vals = "  ".join(f"{k:>{width}} = {v!r}" for k, v in p.params.items())
            print(f"  {p.name}  {state:5}  {vals}")
        return 0

    def on_term(signum, frame):  # SIGTERM (e.g. from timeout) stops like Ctrl-C: the table is written
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        summary = run_sweep(
            sweep,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            workers_per_gpu=args.workers_per_gpu,
            device=args.device,
            quiet=args.quiet,
            time_limit_s=args.time_limit_s,
        )
    except (ValueError, OSError) as exc:
        print(f"warpdem sweep: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(
            f"{sweep.name}: {summary.total} run(s): {summary.skipped} already done, {summary.done} finished now, "
            f"{summary.failed} failed ({summary.wall_s:.1f} s)"
            + ("; STOPPED before the end: rerun the same command to resume" if summary.interrupted else "")
        )
        for kind, path in summary.tables.items():
            print(f"  table ({kind}): {path}")
        for rec in summary.records:
            if rec.get("status") not in ("drained", "clogged", "time_limit"):
                print(f"  {rec['point']}: {rec.get('status')}: {rec.get('error')}")
    if args.report:
        from warpdem.sweep.report import render_report

        paths = render_report(out)
        if not args.quiet:
            print(f"  report: {paths['markdown']}")
    if summary.interrupted:
        return 130
    return 1 if summary.failed else 0
