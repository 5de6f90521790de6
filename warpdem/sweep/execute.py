"""Running a sweep on Dask: one task per run, each writing its own run directory.

Layout of the sweep directory ``OUT``::

    OUT/sweep.json            the resolved sweep (every point's overrides), rewritten each time
    OUT/runs/<point>/         one ``warpdem run`` directory per point (results, series.csv, ...)
        sweep_point.json      the point (overrides and their digest), written before the run
        sweep_task.json       the task's record (status, error, worker, wall time), after the run
    OUT/runs/_superseded/     run directories of an earlier sweep whose overrides changed
    OUT/sweep.csv             the combined table (and sweep.parquet with pyarrow), see table.py

Resume: a point is *done* when its results file (``warpdem.run.RESULTS_NAME``) parses, its
status is one of drained, clogged or time_limit, and its ``sweep_point.json`` carries the same
override digest; done points are skipped, everything else (missing, failed, interrupted, cut
short by a dying worker) runs again. Results live on disk the moment a task finishes, so a
dying worker or an interrupted client loses only the runs in flight: Dask moves a dead
worker's task to another worker (up to ``distributed.scheduler.allowed-failures`` times), and
a rerun of the sweep picks up the rest.

Cluster: ``scheduler="tcp://HOST:PORT"`` uses that cluster unchanged (tasks run on
``device`` if given, else the worker's ``WARPDEM_SWEEP_DEVICE`` environment variable, else the
scene's ``numerics.device``). Otherwise an embedded cluster is started and closed again: with
GPUs (and ``device`` not ``cpu``), ``workers_per_gpu`` single-threaded workers per GPU, each
pinned to its GPU through ``WARPDEM_SWEEP_DEVICE=cuda:N``; without, a ``LocalCluster`` of
``workers`` single-threaded worker processes (default: one per CPU core available).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warpdem.sweep.spec import Point, Sweep, toml_literal

__all__ = [
    "FINISHED",
    "SweepSummary",
    "is_done",
    "read_result",
    "results_path",
    "run_point",
    "run_sweep",
    "start_cluster",
    "gpu_count",
]

#: run statuses that count as a finished result (anything else is run again)
FINISHED = ("drained", "clogged", "time_limit")
DEVICE_ENV = "WARPDEM_SWEEP_DEVICE"


@dataclass
class SweepSummary:
    """What one ``run_sweep`` call did. ``records``: the task records of the runs it started."""

    out_dir: Path
    total: int
    skipped: int = 0
    done: int = 0
    failed: int = 0
    interrupted: bool = False
    """Stopped before the end (Ctrl-C, SIGTERM in the CLI, or ``time_limit_s``): rerun to resume."""
    records: list[dict[str, Any]] = field(default_factory=list)
    tables: dict[str, Path] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def ran(self) -> int:
        return self.done + self.failed


# ------------------------------------------------------------------ files
def _write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (a temporary file renamed over the target)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


def read_json(path: Path) -> Any | None:
    """The parsed file, or None when it is missing or not valid JSON (e.g. cut short)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def results_path(run_dir: Path) -> Path:
    """The run's results file: ``warpdem.run.RESULTS_NAME`` (``result.json`` in older trees)."""
    from warpdem import run as run_module

    return Path(run_dir) / getattr(run_module, "RESULTS_NAME", "result.json")


def read_result(run_dir: Path) -> dict[str, Any] | None:
    """The run's parsed results file, or None when missing or invalid."""
    res = read_json(results_path(run_dir))
    return res if isinstance(res, dict) else None


def is_done(run_dir: Path, point: Point) -> bool:
    """True when ``run_dir`` holds a finished, valid result of exactly this point's overrides."""
    return _done(Path(run_dir), point.digest)


def _done(run_dir: Path, digest: str) -> bool:
    meta = read_json(run_dir / "sweep_point.json")
    if not isinstance(meta, dict) or meta.get("digest") != digest:
        return False
    res = read_result(run_dir)
    return res is not None and res.get("status") in FINISHED


def _prepare(run_dir: Path, point: Point, superseded: Path) -> None:
    """Move aside a run directory that belongs to other overrides (nothing is deleted)."""
    meta = read_json(run_dir / "sweep_point.json")
    if run_dir.exists() and isinstance(meta, dict) and meta.get("digest") not in (None, point.digest):
        superseded.mkdir(parents=True, exist_ok=True)
        shutil.move(str(run_dir), str(superseded / f"{run_dir.name}-{meta['digest']}-{int(time.time())}"))


# ------------------------------------------------------------------ the task
def run_point(task: dict[str, Any]) -> dict[str, Any]:
    """Run one point (a Dask task; also callable directly). Never raises for a failed run: the
    record says ``status = "failed"`` with the error, and the run directory keeps what it wrote.

    ``task``: base (scene path), point (Point.to_dict()), run_dir, device (or None).

    Idempotent: when the run directory already holds a finished result of these overrides
    (Dask recomputes a finished task whose small result lived on a worker that died), the
    stored record is returned and nothing runs again."""
    run_dir = Path(task["run_dir"])
    if _done(run_dir, task["point"]["digest"]):
        rec = read_json(run_dir / "sweep_task.json")
        if not isinstance(rec, dict):  # the worker died between the results and its record:
            # write the record now (by this process), so every finished run directory has one
            rec = {
                "point": task["point"]["name"],
                "host": socket.gethostname(),
                "pid": os.getpid(),
                "status": read_result(run_dir)["status"],
                "error": None,
                "note": "record rebuilt from the results file: the worker that ran it died before writing it",
            }
            _write_json(run_dir / "sweep_task.json", rec)
        return rec | {"reused": True}
    import warp as wp

    from warpdem.config import load_config
    from warpdem.run import run

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    t0 = time.perf_counter()
    point = task["point"]
    run_dir.mkdir(parents=True, exist_ok=True)
    results_path(run_dir).unlink(missing_ok=True)  # a stale (failed) result must not outlive this try
    (run_dir / "sweep_task.json").unlink(missing_ok=True)
    _write_json(run_dir / "sweep_point.json", point)
    device = task.get("device") or os.environ.get(DEVICE_ENV) or None
    rec: dict[str, Any] = {
        "point": point["name"],
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "device_requested": device,
        "status": "failed",
        "error": None,
    }
    try:
        from distributed import get_worker

        rec["worker"] = get_worker().name
    except (ImportError, ValueError):
        rec["worker"] = None
    try:
        # the cluster's workers are single-threaded processes, one per core: a point's run takes one
        # CPU thread (its own overrides may say otherwise), or the base's numerics.cpu_threads = 0 (one
        # thread per core, as the seed config sets) would put a spinning team on every worker's cores
        cfg = load_config(
            task["base"], ["numerics.cpu_threads=1", *point["overrides"], f"output.dir={toml_literal(str(run_dir))}"]
        )
        res = run(cfg, device=device, quiet=True)
        rec["status"] = res.status
        rec["device"] = res.device
        rec["wall_s"] = res.wall_s
    except Exception as exc:  # the run dir keeps run()'s own failed results file, if it got that far
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
    rec["task_wall_s"] = time.perf_counter() - t0
    _write_json(run_dir / "sweep_task.json", rec)
    return rec


# ------------------------------------------------------------------ the cluster
def gpu_count() -> int:
    """CUDA devices Warp sees here (0 without a driver)."""
    import warp as wp

    wp.config.quiet = True
    wp.init()
    return wp.get_cuda_device_count() if wp.is_cuda_available() else 0


def cpu_count() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def start_cluster(*, workers: int | None = None, workers_per_gpu: int = 1, device: str | None = None):
    """(cluster, description) of an embedded cluster sized to this machine (see module doc)."""
    from distributed import LocalCluster, Nanny, Scheduler, SpecCluster

    gpus = 0 if (device or "").startswith("cpu") else gpu_count()
    if gpus and device and device.startswith("cuda:"):
        gpus_used = [int(device.split(":")[1])]
    else:
        gpus_used = list(range(gpus))
    if gpus_used:
        if workers_per_gpu < 1:
            raise ValueError(f"workers_per_gpu = {workers_per_gpu}: must be >= 1")
        spec = {
            f"gpu{g}-{k}": {
                "cls": Nanny,
                "options": {"nthreads": 1, "env": {DEVICE_ENV: f"cuda:{g}"}, "memory_limit": 0},
            }
            for g in gpus_used
            for k in range(workers_per_gpu)
        }
        cluster = SpecCluster(
            scheduler={"cls": Scheduler, "options": {"dashboard_address": ":0"}}, workers=spec, silence_logs=40
        )
        return cluster, f"{len(spec)} GPU worker(s): {workers_per_gpu} per GPU on cuda:{gpus_used}; {_link(cluster)}"
    n = workers or cpu_count()
    if n < 1:
        raise ValueError(f"workers = {n}: must be >= 1")
    cluster = LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40, memory_limit=0
    )
    return cluster, f"{n} CPU worker(s), one thread each; {_link(cluster)}"


def _link(cluster) -> str:
    try:
        return f"dashboard {cluster.dashboard_link}"
    except Exception:  # no HTTP server
        return "no dashboard"


# ------------------------------------------------------------------ the sweep
def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    client=None,
    workers: int | None = None,
    workers_per_gpu: int = 1,
    device: str | None = None,
    quiet: bool = False,
    on_update: Callable[[dict[str, int]], None] | None = None,
    poll_s: float = 0.25,
    time_limit_s: float | None = None,
) -> SweepSummary:
    """Run every point of ``sweep`` that is not done yet into ``out_dir``; write the combined
    table. ``client``: an existing ``distributed.Client`` (else ``scheduler`` or an embedded
    cluster). ``on_update(counts)`` is called at each poll with done/failed/running/total counts
    (a KeyboardInterrupt raised there, as from Ctrl-C, stops the sweep cleanly). ``time_limit_s``:
    stop the same way once the sweep has run this long (wall clock, cluster start included); the
    runs in flight are lost, everything finished is kept, and a rerun resumes."""
    from warpdem.sweep.table import write_table

    t0 = time.perf_counter()
    out = Path(out_dir)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    _write_json(out / "sweep.json", sweep.to_dict())
    summary = SweepSummary(out_dir=out, total=len(sweep.points))
    todo = []
    for p in sweep.points:
        if is_done(runs / p.name, p):
            summary.skipped += 1
        else:
            _prepare(runs / p.name, p, runs / "_superseded")
            todo.append(p)
    if todo:
        _execute(
            sweep,
            todo,
            runs,
            summary,
            cluster={"scheduler": scheduler, "workers": workers, "workers_per_gpu": workers_per_gpu},
            client=client,
            device=device,
            quiet=quiet,
            on_update=on_update,
            poll_s=poll_s,
            deadline=t0 + time_limit_s if time_limit_s is not None else None,
        )
    summary.tables = write_table(sweep, out)
    summary.wall_s = time.perf_counter() - t0
    return summary


def _execute(sweep, todo, runs, summary, *, cluster, client, device, quiet, on_update, poll_s, deadline) -> None:
    """Submit ``todo`` (repeat-major), poll until every future is done, fill ``summary``."""
    from distributed import Client

    scheduler = cluster["scheduler"]

    own_client = own_cluster = prog = None
    futures = {}
    try:
        if client is None and scheduler:
            client = own_client = Client(scheduler)
            desc = f"scheduler {scheduler}"
        elif client is None:
            own_cluster, desc = start_cluster(
                workers=cluster["workers"], workers_per_gpu=cluster["workers_per_gpu"], device=device
            )
            client = own_client = Client(own_cluster)
        else:
            desc = f"client {client.scheduler.address}"
        prog = _SweepProgress(not quiet, len(todo), summary.skipped, desc)
        # repeat-major order: the first seed of every point first, so a cut-short sweep spans the plane
        order = sorted(todo, key=lambda p: (p.repeat, p.index))
        for p in order:
            task = {
                "base": str(sweep.base),
                "point": p.to_dict(),
                "run_dir": str(runs / p.name),
                "device": device if device not in (None, "auto") else None,
            }
            key = f"warpdem-sweep-{sweep.name}-{p.name}-{p.digest}"
            futures[client.submit(run_point, task, key=key, pure=False, priority=-p.repeat)] = p
        pending = dict(futures)
        while pending:
            for f in [f for f in pending if f.done()]:
                p = pending.pop(f)
                rec = _record(f, p, runs / p.name)
                del futures[f]
                f.release()  # its result lives on disk: nothing for Dask to keep or recompute
                summary.records.append(rec)
                if rec["status"] in FINISHED:
                    summary.done += 1
                else:
                    summary.failed += 1
            counts = {
                "total": len(todo),
                "done": summary.done,
                "failed": summary.failed,
                "running": _running(client, {f.key for f in pending}),
                "skipped": summary.skipped,
            }
            prog.update(counts)
            if on_update is not None:
                on_update(counts)
            if pending and deadline is not None and time.perf_counter() > deadline:
                raise KeyboardInterrupt("time limit")
            if pending:
                time.sleep(poll_s)
    except KeyboardInterrupt:
        summary.interrupted = True
        for f in futures:
            f.cancel()
    finally:
        if prog is not None:
            prog.stop()
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()


def _record(fut, p: Point, run_dir: Path) -> dict[str, Any]:
    """The task's record; a task lost with its workers (KilledWorker) counts as failed, and its
    record is written to the run directory here, since no worker did."""
    if fut.status == "finished":
        return fut.result()
    try:
        exc = fut.exception()
    except Exception as e:  # cancelled
        exc = e
    rec = {"point": p.name, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json(run_dir / "sweep_task.json", rec)
    return rec


def _running(client, keys: set[str]) -> int:
    """Tasks of ours being processed, at most one per worker thread."""
    try:
        proc = client.processing()
        threads = client.nthreads()
    except Exception:  # scheduler gone: the loop ends on the futures' errors
        return 0
    return sum(min(threads.get(w, 1), len(set(ks) & keys)) for w, ks in proc.items())


class _SweepProgress:
    """A rich progress bar over the whole sweep: done / running / failed, elapsed and ETA (on a
    terminal; otherwise a line every ``log_every_s``)."""

    log_every_s = 30.0

    def __init__(self, show: bool, total: int, skipped: int, desc: str) -> None:
        self.bar = None
        if not show:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        console = Console(stderr=True)
        console.print(f"sweep: {total} run(s) to do, {skipped} already done; {desc}")
        self.t0 = time.perf_counter()
        self.total = total
        self.last_log = -math.inf
        self.live = console.is_terminal
        if not self.live:  # a log file: one line every log_every_s instead of a live bar
            self.bar = console
            return
        self.bar = Progress(
            TextColumn("sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=console,
        )
        self.bar.start()
        self.task = self.bar.add_task("sweep", total=total, info="")

    def update(self, c: dict[str, int]) -> None:
        if self.bar is None:
            return
        if not self.live:
            now = time.perf_counter() - self.t0
            finished = c["done"] + c["failed"]
            if now - self.last_log >= self.log_every_s or finished == self.total:
                self.last_log = now
                eta = f"{now / finished * (self.total - finished):.0f} s" if finished else "-"
                self.bar.print(
                    f"sweep: {finished}/{self.total}  done {c['done']}  running {c['running']}  failed {c['failed']}"
                    f"  elapsed {now:.0f} s  ETA {eta}"
                )
            return
        info = f"done {c['done']}  running {c['running']}  failed {c['failed']}"
        self.bar.update(self.task, completed=c["done"] + c["failed"], info=info)

    def stop(self) -> None:
        if self.bar is not None and self.live:
            self.bar.stop()
