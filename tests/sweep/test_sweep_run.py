"""The CI sweep (4 short runs of the 300-disc scene) on a Dask LocalCluster of 2 CPU workers:
the table against every run's results file, a worker killed mid-sweep, an interrupted sweep
resumed, and the report rendered from the table. About a minute on 2 CPU cores."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

from warpdem.sweep import load_sweep  # noqa: E402
from warpdem.sweep.execute import FINISHED, is_done, read_result, results_path, run_point, run_sweep  # noqa: E402
from warpdem.sweep.table import RESULT_COLUMNS, columns_for, read_table  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CI_SWEEP = ROOT / "configs" / "sweeps" / "ci_sweep.toml"


def _get(d, path):
    for part in path.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


@pytest.fixture(scope="module")
def killed_sweep(tmp_path_factory):
    """The CI sweep on an existing cluster of 2 workers (used unchanged, through its scheduler
    address); once the first run has finished, the worker process holding another run is
    killed with SIGKILL (the Nanny starts a new one). Returns what happened."""
    sweep = load_sweep(CI_SWEEP)
    out = tmp_path_factory.mktemp("sweep") / "ci"
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=50
    )
    client = distributed.Client(cluster)
    state: dict = {"killed": None}

    def on_update(counts):
        if state["killed"] is not None or counts["done"] < 1:
            return
        pids = client.run(os.getpid)
        for addr, keys in client.processing().items():
            ours = [k for k in keys if str(k).startswith("warpdem-sweep-")]
            if ours:  # a worker holding one of our runs that has not finished
                finished = {
                    p.name: results_path(out / "runs" / p.name).stat().st_mtime_ns
                    for p in sweep.points
                    if is_done(out / "runs" / p.name, p)
                }
                os.kill(pids[addr], signal.SIGKILL)
                state["killed"] = {"pid": pids[addr], "keys": ours, "finished_before": finished}
                return

    try:
        # the sweep's own client to the running cluster (warpdem sweep --scheduler tcp://...)
        summary = run_sweep(
            sweep, out, scheduler=cluster.scheduler_address, quiet=True, on_update=on_update, poll_s=0.1
        )
    finally:
        client.close()
        cluster.close()
    return sweep, out, summary, state["killed"]


def test_killed_worker_loses_no_finished_result(killed_sweep):
    sweep, out, summary, killed = killed_sweep
    assert killed is not None, f"no run was in flight after the first finished: nothing was killed {summary}"
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)  # the worker process is gone
    # results finished before the kill are untouched (same file, same mtime: not rerun) ...
    assert killed["finished_before"]
    for name, mtime in killed["finished_before"].items():
        assert results_path(out / "runs" / name).stat().st_mtime_ns == mtime, name
    # ... the runs the dead worker held were run again by another process, and the sweep completed
    names = [p.name for p in sweep.points if any(p.name in k for k in killed["keys"])]
    assert names
    for name in names:
        task = json.loads((out / "runs" / name / "sweep_task.json").read_text())
        assert task["status"] in FINISHED
        if name not in killed["finished_before"]:
            # (a run the scheduler still listed on the worker may have finished there just
            # before the kill: its record then names the dead worker, and it was not rerun)
            assert task["pid"] != killed["pid"], name
    assert summary.failed == 0 and summary.done == 4 and summary.skipped == 0
    assert all(is_done(out / "runs" / p.name, p) for p in sweep.points)


def test_table_is_complete_and_equals_each_result(killed_sweep):
    sweep, out, summary, _ = killed_sweep
    rows = read_table(out / "sweep.csv")
    assert [r["point"] for r in rows] == [p.name for p in sweep.points]
    assert list(rows[0]) == columns_for(sweep)
    for row, p in zip(rows, sweep.points, strict=True):
        res = read_result(out / "runs" / p.name)
        assert row["status"] in FINISHED
        for c in RESULT_COLUMNS:  # CSV floats are written with repr: equal bit for bit
            assert row[c] == _get(res, c), (p.name, c)
        for k, v in p.params.items():
            assert row[k] == v
        assert row["scene.seed"] == p.seed
        assert row["D_over_d"] == res["model"]["D_m"] / res["model"]["d_m"]
        assert row["flow.q_m2_s"] > 0 and row["flow.q_err_m2_s"] > 0
    assert {r["device"] for r in rows} == {"cpu"}
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(out / "sweep.parquet").to_pylist()
    for a, b in zip(table, rows, strict=True):
        for c in ("flow.q_m2_s", "arch.force_chain_height_m", "model.Q_eq5_m2_s", "wall_s", "status"):
            assert a[c] == b[c], c


def test_report_renders_from_the_table(killed_sweep):
    from warpdem.sweep.report import aggregate, render_report

    sweep, out, _, _ = killed_sweep
    paths = render_report(out)
    for k in ("flow", "heights", "errors"):
        data = paths[k].read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, k
    md = paths["markdown"].read_text()
    groups = aggregate(read_table(out / "sweep.csv"))
    assert len(groups) == 4  # one seed per (D/d, mu): every group is one run
    rows = read_table(out / "sweep.csv")
    for g in groups:
        (r,) = [r for r in rows if r["D_over_d"] == g["D_over_d"] and r["material.friction"] == g["mu"]]
        assert g["q"] == r["flow.q_m2_s"] and g["q_se"] == r["flow.q_err_m2_s"]  # n = 1: the run's own error
        assert f"| {g['D_over_d']:g} | {g['mu']:g} |" in md
        assert f"{1e3 * r['flow.q_m2_s']:.3g} ± {1e3 * r['flow.q_err_m2_s']:.2g}" in md


def test_resume_checks(killed_sweep, tmp_path):
    """is_done, the resume gate: a valid finished result of the same overrides only."""
    sweep, out, _, _ = killed_sweep
    p = sweep.points[0]
    d = tmp_path / p.name
    shutil.copytree(out / "runs" / p.name, d)
    assert is_done(d, p)
    assert not is_done(d, sweep.points[1])  # other overrides
    res = results_path(d)
    good = res.read_text()
    res.write_text(good[: len(good) // 2])  # cut short by a dying worker
    assert not is_done(d, p)
    res.write_text(json.dumps(json.loads(good) | {"status": "failed"}))
    assert not is_done(d, p)
    res.unlink()
    assert not is_done(d, p)


def test_interrupted_sweep_resumes_without_rerunning_finished_points(tmp_path):
    sweep = load_sweep(CI_SWEEP)
    out = tmp_path / "ci"

    def stop_after_first(counts):
        if counts["done"] >= 1:
            raise KeyboardInterrupt

    first = run_sweep(sweep, out, workers=2, device="cpu", quiet=True, on_update=stop_after_first, poll_s=0.1)
    assert first.interrupted and 1 <= first.done < 4
    done = {
        p.name: results_path(out / "runs" / p.name).stat().st_mtime_ns
        for p in sweep.points
        if is_done(out / "runs" / p.name, p)
    }
    assert len(done) >= first.done
    rows = read_table(out / "sweep.csv")  # the table of an interrupted sweep lists every point
    assert len(rows) == 4 and sum(r["status"] in FINISHED for r in rows) == len(done)

    second = run_sweep(sweep, out, workers=2, device="cpu", quiet=True)
    assert not second.interrupted and second.failed == 0
    assert second.skipped == len(done) and second.done == 4 - len(done)
    for name, mtime in done.items():  # finished points were not rerun
        assert results_path(out / "runs" / name).stat().st_mtime_ns == mtime
    assert all(r["status"] in FINISHED for r in read_table(out / "sweep.csv"))


def test_a_failing_run_is_recorded_not_raised(tmp_path):
    sweep = load_sweep(CI_SWEEP)
    p = sweep.points[0].to_dict()
    rec = run_point(
        {"base": str(tmp_path / "missing.toml"), "point": p, "run_dir": str(tmp_path / "r"), "device": "cpu"}
    )
    assert rec["status"] == "failed" and "cannot read" in rec["error"]
    on_disk = json.loads((tmp_path / "r" / "sweep_task.json").read_text())
    assert on_disk["status"] == "failed" and on_disk["error"] == rec["error"]


def test_time_limit_stops_cleanly_and_writes_the_table(tmp_path):
    sweep = load_sweep(CI_SWEEP)
    s = run_sweep(sweep, tmp_path / "ci", workers=2, device="cpu", quiet=True, time_limit_s=0.0)
    assert s.interrupted and s.done + s.failed < 4  # stopped at the first poll, before all finished
    rows = read_table(tmp_path / "ci" / "sweep.csv")
    assert [r["point"] for r in rows] == [p.name for p in sweep.points]
    assert all(r["status"] in (*FINISHED, "missing") for r in rows)


def test_gpu_cluster_pins_workers_to_gpus(monkeypatch):
    """The embedded GPU cluster: K workers per GPU, each told its device (no GPU needed: the
    GPU count is faked, the workers only report their environment)."""
    from warpdem.sweep import execute

    monkeypatch.setattr(execute, "gpu_count", lambda: 2)
    cluster, desc = execute.start_cluster(workers_per_gpu=1)
    try:
        with distributed.Client(cluster) as client:
            client.wait_for_workers(2, timeout=60)
            env = client.run(lambda: os.environ.get(execute.DEVICE_ENV))
            assert sorted(env.values()) == ["cuda:0", "cuda:1"]
            assert set(client.nthreads().values()) == {1}
    finally:
        cluster.close()
    assert "1 per GPU" in desc
    cluster, desc = execute.start_cluster(workers=1, device="cpu")  # --device cpu: CPU workers
    try:
        assert len(cluster.workers) == 1 and "CPU" in desc
    finally:
        cluster.close()


def test_a_recomputed_finished_task_does_not_run_again(killed_sweep, tmp_path):
    """Dask recomputes a finished task whose result lived on a dead worker: run_point then
    returns the stored record and leaves the results file alone."""
    sweep, out, _, _ = killed_sweep
    p = sweep.points[1]
    d = tmp_path / p.name
    shutil.copytree(out / "runs" / p.name, d)
    before = results_path(d).stat().st_mtime_ns
    rec = run_point({"base": str(sweep.base), "point": p.to_dict(), "run_dir": str(d), "device": "cpu"})
    assert rec["reused"] is True and rec["status"] in FINISHED
    assert results_path(d).stat().st_mtime_ns == before
    (d / "sweep_task.json").unlink()  # died between the results file and the record
    rec = run_point({"base": str(sweep.base), "point": p.to_dict(), "run_dir": str(d), "device": "cpu"})
    assert rec["reused"] is True and rec["status"] == read_result(d)["status"]
    assert results_path(d).stat().st_mtime_ns == before
    # ... and the record is written again, so the directory is complete (the killed-worker race)
    assert json.loads((d / "sweep_task.json").read_text())["status"] == rec["status"]


def test_a_point_runs_on_one_cpu_thread_unless_it_says_otherwise(tmp_path, monkeypatch):
    """The cluster's workers are one process per core: a point built on the seed config (which asks
    for one thread per core) runs on one CPU thread; a point that sets numerics.cpu_threads keeps it."""
    import warpdem.run as run_module

    seen = []

    class Done:
        status, device, wall_s = "finished", "cpu", 0.0

    def fake_run(cfg, device=None, quiet=False):
        seen.append(cfg.numerics.cpu_threads)
        return Done()

    monkeypatch.setattr(run_module, "run", fake_run)
    seed = ROOT / "configs" / "hopper2d_seed.toml"
    p = dict(load_sweep(CI_SWEEP).points[0].to_dict(), overrides=["scene.seed=7"])
    run_point({"base": str(seed), "point": p, "run_dir": str(tmp_path / "a"), "device": "cpu"})
    p2 = dict(p, overrides=[*p["overrides"], "numerics.cpu_threads=2"])
    run_point({"base": str(seed), "point": p2, "run_dir": str(tmp_path / "b"), "device": "cpu"})
    assert seen == [1, 2], [json.loads((tmp_path / d / "sweep_task.json").read_text()).get("error") for d in "ab"]
