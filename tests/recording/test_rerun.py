"""rerun recorder: the .rrd file is written, reads back with rerun's chunk API, holds the expected
entities on the step/sim_time timelines (no wall-clock log_time), with positions equal to the
frame's (float32, rerun's storage type), and two runs in one process do not leak timelines."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

from tests.recording.synth import hopper_frame, packing_frame  # noqa: E402
from warpdem.measure.arch import find_arch  # noqa: E402
from warpdem.writers import RerunOptions, make_writers  # noqa: E402
from warpdem.writers.rerun_writer import RerunWriter  # noqa: E402


@pytest.fixture(autouse=True)
def _scratch_xdg(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    # rerun writes analytics files under XDG dirs on first use: keep them out of $HOME
    d = tmp_path_factory.mktemp("xdg")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(d))
    monkeypatch.setenv("XDG_DATA_HOME", str(d))


def _chunks(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for ch in rr.chunk.RrdReader(os.fspath(path)).stream():
        out.setdefault(ch.entity_path, []).append(ch)
    return out


def _record(
    path: Path, frames: list, opts: RerunOptions | None = None, meta: dict | None = None
) -> RerunWriter:
    ws = make_writers(rerun=opts or RerunOptions(path=str(path), every_steps=10))
    ws.open(meta or {}, 1e-4, frames[0].dim)
    for f in frames:
        ws.write(f)
    ws.close()
    return ws.writers[0]


def test_rrd_written_and_readable(tmp_path: Path) -> None:
    p = tmp_path / "run.rrd"
    frames = [packing_frame(300, seed=k, step=10 * k, time=k * 1e-3) for k in range(4)]
    walls = [{"p0": [0.0, 0.0], "p1": [0.01, 0.0]}]
    _record(
        p, frames, meta={"orifice": {"x0": 0.02, "y0": 0.0, "width": 0.01}, "walls": walls, "run_id": "r1"}
    )
    assert p.stat().st_size > 0
    chunks = _chunks(p)
    for ent in ("/world", "/world/particles", "/world/force_chains", "/world/orifice", "/world/walls"):
        assert ent in chunks, sorted(chunks)
    for name in frames[0].scalars:
        assert f"/scalars/{name}" in chunks
    # particles: per frame, on both timelines, positions equal to the frame's as float32
    rb = chunks["/world/particles"][0].to_record_batch()
    names = rb.schema.names
    assert "step" in names and "sim_time" in names and "log_time" not in names
    assert rb.column("step").to_pylist() == [0, 10, 20, 30]
    for row in range(4):
        xyz = rb.column("Points3D:positions")[row].values.flatten().to_numpy().reshape(-1, 3)
        want = np.zeros((300, 3), dtype=np.float32)
        want[:, :2] = frames[row].position
        assert np.array_equal(xyz, want)  # 2D runs live in the z = 0 plane
        radii = rb.column("Points3D:radii")[row].values.to_numpy()
        assert np.array_equal(radii, frames[row].radius.astype(np.float32))
    # force chains: one 2-point strip per contact, radius proportional to fn (below the clip)
    rb = chunks["/world/force_chains"][0].to_record_batch()
    radii = rb.column("LineStrips3D:radii")[0].values.to_numpy().astype(np.float64)
    fn = frames[0].fn
    assert radii.size == fn.size
    ok = radii < 0.99 * frames[0].radius.mean()  # clipped ones excluded
    ratio = radii[ok] / fn[ok]
    assert np.allclose(ratio, ratio[0], rtol=1e-6)  # float32 storage: relative error ~1e-7
    # scalars: all frames, values exact (float64)
    rb = chunks["/scalars/kinetic_energy_J"][0].to_record_batch()
    vals = [v[0] for v in rb.column("Scalars:scalars").to_pylist()]
    assert vals == [f.scalars["kinetic_energy_J"] for f in frames]


def test_two_recordings_in_one_process_do_not_leak(tmp_path: Path) -> None:
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    _record(a, [packing_frame(50, step=0), packing_frame(50, step=10, time=1e-3)])
    _record(b, [packing_frame(50, step=500, time=0.05)], RerunOptions(path=str(b), streams=("particles",)))
    cb = _chunks(b)
    assert "/world/force_chains" not in cb and not any(k.startswith("/scalars") for k in cb)
    steps = cb["/world/particles"][0].to_record_batch().column("step").to_pylist()
    assert steps == [500]


def test_thinning_and_arch_overlay(tmp_path: Path) -> None:
    p = tmp_path / "h.rrd"
    fr, orifice = hopper_frame()
    w = RerunWriter(RerunOptions(path=str(p), every_steps=1, contact_top_fraction=0.2))
    w.open({"orifice": orifice}, 1e-4, 2)
    w.write(fr)
    w.log_arch(fr, find_arch(fr, orifice))
    w.close()
    w.close()  # idempotent
    chunks = _chunks(p)
    strips = chunks["/world/force_chains"][0].to_record_batch().column("LineStrips3D:strips")[0]
    assert len(strips) == int(np.ceil(0.2 * fr.fn.size))
    assert "/world/arch" in chunks and "/scalars/arch_height_m" in chunks
