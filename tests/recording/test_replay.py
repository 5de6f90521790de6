"""``warpdem replay``: --stats equals the live measurement exactly, --png and --rrd write files,
bad files give one line on stderr and exit status 2, and replay never imports Warp."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap")

from tests.recording.synth import hopper_frame, packing_frame  # noqa: E402
from warpdem.cli import main  # noqa: E402
from warpdem.measure.arch import ArchParams, Orifice, find_arch  # noqa: E402
from warpdem.measure.forcechain import force_chain_stats  # noqa: E402
from warpdem.replay import frame_stats  # noqa: E402
from warpdem.writers import McapOptions, make_writers  # noqa: E402
from warpdem.writers.mcap_writer import McapRun  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _scratch_xdg(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    d = tmp_path_factory.mktemp("xdg")  # rerun's analytics files stay out of $HOME
    monkeypatch.setenv("XDG_CONFIG_HOME", str(d))
    monkeypatch.setenv("XDG_DATA_HOME", str(d))


def _hopper_run(
    path: Path, n: int = 4, dtype: type = np.float64, params: ArchParams | None = None, chunk: int = 1 << 20
) -> tuple:
    """Record n hopper frames the way the run loop would, measuring the arch live on each frame."""
    frames, live = [], []
    orifice = None
    ws = make_writers(mcap=McapOptions(path=str(path), every_steps=100, chunk_size_bytes=chunk))
    for k in range(n):
        fr, orifice = hopper_frame(
            seed=k, step=100 * k, time=100 * k * 1e-5, dome=0.004 + 0.002 * k, dtype=dtype
        )
        frames.append(fr)
    meta = {"orifice": orifice, "arch_params": (params or ArchParams()).to_dict(), "run_id": "t"}
    ws.open(meta, 1e-5, 2)
    for fr in frames:
        assert ws.due(fr.step)
        live.append((find_arch(fr, orifice, params), force_chain_stats(fr)))  # the live measurement
        fr.scalars["arch_height_m"] = live[-1][0].height_m  # what a loop would publish
        ws.write(fr)
    ws.close()
    return frames, live, orifice


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_stats_equal_the_live_measurement(tmp_path: Path, capsys: pytest.CaptureFixture, dtype: type) -> None:
    p = tmp_path / "run.mcap"
    params = ArchParams(force_fraction=0.15)
    _frames, live, orifice = _hopper_run(p, dtype=dtype, params=params)
    # in process: the replayed frames give identical results (==, not approx)
    run = McapRun(p)
    replayed = [
        (find_arch(f, run.scene["orifice"], run.scene["arch_params"]), force_chain_stats(f)) for f in run
    ]
    assert replayed == live
    assert all(a.found for a, _ in live)
    # the CLI: JSON floats round-trip exactly (repr), so compare with == as well
    assert main(["replay", str(p), "--stats", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["arch_params"]["force_fraction"] == 0.15
    for row, (arch, stats) in zip(doc["frames"], live, strict=True):
        assert row["arch"]["height_m"] == arch.height_m
        assert tuple(row["arch"]["particle_ids"]) == arch.particle_ids
        assert row["force_chains"] == stats.to_dict()
    s = doc["summary"]
    heights = [a.height_m for a, _ in live]
    assert s["arch_fraction"] == 1.0 and s["arch_height_mean_m"] == float(np.mean(heights))
    assert s["arch_height_std_m"] == float(np.std(heights))
    # the table form
    assert main(["replay", str(p), "--stats", "--frames", "1:3"]) == 0
    out = capsys.readouterr().out
    assert "arch in 2 (100 %)" in out and "force chains and arch" in out


def test_frame_stats_without_orifice() -> None:
    fr = packing_frame(100)
    row = frame_stats(fr, None, ArchParams())
    assert row["arch"] is None and row["force_chains"]["contact_count"] == fr.fn.size


def test_png_frames(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    p = tmp_path / "run.mcap"
    _hopper_run(p, n=4)
    out = tmp_path / "png"
    assert main(["replay", str(p), "--png", str(out), "--frames", "1:4", "--every", "2", "--dpi", "60"]) == 0
    files = sorted(f.name for f in out.iterdir())
    assert files == ["frame_00001.png", "frame_00003.png"]
    data = (out / files[0]).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert (
        main(["replay", str(p), "--png", str(tmp_path / "z"), "--frames", "0", "--zoom", "--dpi", "60"]) == 0
    )
    assert (tmp_path / "z" / "frame_00000.png").exists()


def test_rrd_conversion(tmp_path: Path) -> None:
    rr = pytest.importorskip("rerun")
    p = tmp_path / "run.mcap"
    _hopper_run(p, n=3)
    out = tmp_path / "out.rrd"
    assert main(["replay", str(p), "--rrd", str(out)]) == 0
    ents = {ch.entity_path for ch in rr.chunk.RrdReader(os.fspath(out)).stream()}
    assert {"/world/particles", "/world/force_chains", "/world/orifice", "/world/arch"} <= ents
    assert "/scalars/arch_height_m" in ents and "/scalars/kinetic_energy_J" in ents


def test_info_and_error_paths(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    p = tmp_path / "run.mcap"
    _hopper_run(p, n=3, chunk=16 << 10)  # small chunks: a cut file keeps some
    assert main(["replay", str(p)]) == 0
    assert "warpdem recording, 2D" in capsys.readouterr().out

    def fails(args: list[str], message: str) -> None:
        assert main(["replay", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and args[0] in err and message in err, err

    fails([str(tmp_path / "nope.mcap"), "--stats"], "no such file")
    (tmp_path / "junk.mcap").write_bytes(b"\x00" * 100)
    fails([str(tmp_path / "junk.mcap"), "--stats"], "not an MCAP file")
    fails([str(p), "--stats", "--frames", "a:b"], "A:B")
    fails([str(p), "--stats", "--orifice", "1,2"], "--orifice must be X0,Y0,D")
    fails([str(p), "--stats", "--every", "0"], "--every must be >= 1")
    fails([str(p), "--png", str(tmp_path / "png"), "--dpi", "0"], "--dpi must be >= 1")
    only_scalars = tmp_path / "scalars.mcap"
    ws = make_writers(mcap=McapOptions(path=str(only_scalars), streams=("scalars",), every_steps=1))
    ws.open({}, 1e-3, 2)
    ws.write(packing_frame(10))
    ws.close()
    fails([str(only_scalars), "--png", str(tmp_path / "x")], "no particles stream")
    fails([str(only_scalars), "--stats"], "no contacts stream")
    # a foreign MCAP
    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="x")
        w.finish()
    fails([str(foreign), "--stats"], "not a warpdem recording")
    # cut short: the readable frames and one warning line per problem, exit 0
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: int(p.stat().st_size * 0.7)])
    assert main(["replay", str(cut), "--stats", "--json"]) == 0
    cap = capsys.readouterr()
    assert len(json.loads(cap.out)["frames"]) >= 1
    assert "warning" in cap.err and "cut.mcap" in cap.err


def test_replay_runs_without_warp(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    _hopper_run(p, n=1)
    code = (
        "import sys; from warpdem.cli import main\n"
        f"rc = main(['replay', {str(p)!r}, '--stats', '--json'])\n"
        "assert rc == 0 and 'warp' not in sys.modules, sorted(m for m in sys.modules if 'warp' in m)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["summary"]["arch_frames"] == 1


def test_orifice_override(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    p = tmp_path / "run.mcap"
    _frames, live, o = _hopper_run(p, n=1)
    shifted = Orifice(o["x0"] + 0.5, o["y0"], o["width"])
    assert (
        main(
            ["replay", str(p), "--stats", "--json", "--orifice", f"{shifted.x0},{shifted.y0},{shifted.width}"]
        )
        == 0
    )
    row = json.loads(capsys.readouterr().out)["frames"][0]
    assert row["arch"]["found"] is False and row["arch"]["reason"] == "no particles near the orifice"
