"""Live view (``spawn`` / ``connect``) without a viewer: rerun's spawn is monkeypatched and an
in-process rerun gRPC server (``serve_grpc``) stands in for the viewer, so the frames really travel
over gRPC; a missing rerun-sdk, viewer executable, display or listener is a one-line
:class:`ViewerError` (a ConfigError), never a traceback or a hang, and leaves no empty file."""

from __future__ import annotations

import os
import re
import socket
import stat
import sys
import warnings
from pathlib import Path

import pytest

from tests.recording.synth import packing_frame
from warpdem.config import ConfigError
from warpdem.writers import RerunOptions
from warpdem.writers import rerun_writer as rw
from warpdem.writers.rerun_writer import RerunWriter, ViewerError


@pytest.fixture(autouse=True)
def _scratch_xdg(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    d = tmp_path_factory.mktemp("xdg")  # rerun's analytics files stay out of $HOME
    monkeypatch.setenv("XDG_CONFIG_HOME", str(d))
    monkeypatch.setenv("XDG_DATA_HOME", str(d))
    monkeypatch.setattr(rw, "LISTEN_TIMEOUT_S", 0.5)  # failures below come in 0.5 s, not 5 s


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fake_viewer_on_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A ``rerun`` executable (never run: rerun.spawn is patched) alone on PATH, and a display."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    exe = bindir / "rerun"
    exe.write_text("#!/bin/sh\nexit 1\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", str(bindir))
    monkeypatch.setenv("DISPLAY", ":0")
    return exe


def _write_two(w: RerunWriter) -> None:
    w.open({"run_id": "live"}, 1e-3, 2)
    for k in range(2):
        w.write(packing_frame(60, seed=k, step=k, time=k * 1e-3))
    w.close()


def test_rerun_sdk_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    w = RerunWriter(RerunOptions(path=str(tmp_path / "x.rrd"), every_steps=1))
    with pytest.raises(ViewerError, match=r"^output\.rerun: the rerun-sdk package is not installed"):
        w.open({}, 1e-3, 2)
    assert isinstance(ViewerError("k", "p"), ConfigError)  # `warpdem run` prints it as one line
    assert not (tmp_path / "x.rrd").exists()


def test_options_validate_connect_and_port() -> None:
    assert RerunOptions(connect="rerun+http://10.0.0.2:9876/proxy").live
    assert not RerunOptions().live and RerunOptions(spawn=True).live
    for bad in ("http://host:9876/proxy", "rerun+http://:9876/proxy", "rerun+http://host/proxy", "x", 5):
        with pytest.raises(ValueError, match="connect must be a rerun gRPC URL"):
            RerunOptions(connect=bad)
    with pytest.raises(ValueError, match="spawn or connect, not both"):
        RerunOptions(spawn=True, connect="rerun+http://127.0.0.1:9876/proxy")
    with pytest.raises(ValueError, match="viewer_port"):
        RerunOptions(spawn=True, viewer_port=70000)


rr = pytest.importorskip("rerun")


def test_spawn_calls_rerun_and_streams_to_the_viewer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    exe = _fake_viewer_on_path(tmp_path, monkeypatch)
    port = _free_port()
    calls: list[dict] = []
    servers: list = []

    def fake_spawn(**kw):  # what rerun.spawn would do: a viewer listening on kw["port"]
        calls.append(kw)
        srv = rr.RecordingStream("stand-in viewer")
        servers.append(srv)
        srv.serve_grpc(grpc_port=kw["port"])

    monkeypatch.setattr(rr, "spawn", fake_spawn)
    path = tmp_path / "live.rrd"
    w = RerunWriter(RerunOptions(path=str(path), every_steps=1, spawn=True, viewer_port=port))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the flush at close reached the server: no warning
        _write_two(w)
    assert len(calls) == 1
    kw = calls[0]
    assert isinstance(kw.pop("recording"), rr.RecordingStream)
    assert kw == {"port": port, "connect": False, "hide_welcome_screen": True, "executable_path": str(exe)}
    assert w.viewer_url == f"rerun+http://127.0.0.1:{port}/proxy"
    # the file sink got the same stream (tee)
    ents = {ch.entity_path for ch in rr.chunk.RrdReader(os.fspath(path)).stream()}
    assert {"/world/particles", "/world/force_chains"} <= ents
    servers[0].disconnect()


def test_connect_streams_to_a_running_server_without_a_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    srv = rr.RecordingStream("stand-in viewer")
    url = srv.serve_grpc(grpc_port=_free_port())
    monkeypatch.setattr(rr, "spawn", lambda **kw: pytest.fail("connect must not spawn"))
    w = RerunWriter(RerunOptions(connect=url, every_steps=1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _write_two(w)
    assert w.viewer_url == url and w.path is None and not list(tmp_path.iterdir())  # no .rrd asked for
    srv.disconnect()


def test_no_viewer_executable_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setattr(rr, "spawn", lambda **kw: pytest.fail("nothing to spawn"))
    path = tmp_path / "x.rrd"
    w = RerunWriter(RerunOptions(path=str(path), spawn=True, every_steps=1))
    with pytest.raises(ViewerError) as e:
        w.open({}, 1e-3, 2)
    msg = str(e.value)
    assert msg.startswith("output.rerun.spawn: no `rerun` viewer executable on PATH") and "\n" not in msg
    assert not path.exists()  # the viewer is checked before the file is created
    w.close()  # safe after a failed open


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is Linux-only")
def test_no_display_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_viewer_on_path(tmp_path, monkeypatch)
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(rr, "spawn", lambda **kw: pytest.fail("a viewer cannot open a window here"))
    with pytest.raises(ViewerError, match="no display here"):
        RerunWriter(RerunOptions(spawn=True, path=str(tmp_path / "x.rrd"))).open({}, 1e-3, 2)


def test_spawn_failures_are_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_viewer_on_path(tmp_path, monkeypatch)

    def broken(**kw):  # rerun's own error: several lines of install help
        raise RuntimeError("Failed to find Rerun Viewer executable in PATH.\n\n    You can install ...")

    monkeypatch.setattr(rr, "spawn", broken)
    with pytest.raises(ViewerError) as e:
        RerunWriter(RerunOptions(spawn=True, path=str(tmp_path / "a.rrd"))).open({}, 1e-3, 2)
    assert "\n" not in str(e.value) and "Failed to find Rerun Viewer executable in PATH." in str(e.value)
    # spawned but never listening (the viewer died at once): an error after LISTEN_TIMEOUT_S
    monkeypatch.setattr(rr, "spawn", lambda **kw: None)
    w = RerunWriter(RerunOptions(spawn=True, viewer_port=_free_port(), path=str(tmp_path / "b.rrd")))
    with pytest.raises(ViewerError, match=r"did not listen on port \d+ within 0.5 s"):
        w.open({}, 1e-3, 2)


def test_connect_to_nothing_is_a_clear_error(tmp_path: Path) -> None:
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    w = RerunWriter(RerunOptions(connect=url, path=str(tmp_path / "x.rrd")), keys={"connect": "--connect"})
    with pytest.raises(ViewerError, match="^--connect: nothing accepts connections at " + re.escape(url)):
        w.open({}, 1e-3, 2)
    assert not (tmp_path / "x.rrd").exists()


# ------------------------------------------------------------------------------------------------
# the command lines: `warpdem replay --spawn/--connect` and `warpdem run` with output.rerun.spawn


def _recording(tmp_path: Path) -> Path:
    pytest.importorskip("mcap")
    from warpdem.writers import McapOptions, make_writers

    p = tmp_path / "run.mcap"
    ws = make_writers(mcap=McapOptions(path=str(p), every_steps=1))
    ws.open({"run_id": "r"}, 1e-3, 2)
    for k in range(3):
        ws.write(packing_frame(60, seed=k, step=k, time=k * 1e-3))
    ws.close()
    return p


def test_replay_spawn_and_connect(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    from warpdem.cli import main

    p = _recording(tmp_path)
    exe = _fake_viewer_on_path(tmp_path, monkeypatch)
    port = _free_port()
    calls: list[dict] = []
    servers: list = []

    def fake_spawn(**kw):
        calls.append(kw)
        servers.append(rr.RecordingStream("stand-in viewer"))
        servers[-1].serve_grpc(grpc_port=kw["port"])

    monkeypatch.setattr(rr, "spawn", fake_spawn)
    assert main(["replay", str(p), "--spawn", "--viewer-port", str(port), "--quiet"]) == 0
    assert [(c["port"], c["executable_path"], c["connect"]) for c in calls] == [(port, str(exe), False)]
    err = capsys.readouterr().err
    assert f"3 frame(s) sent to the rerun viewer at rerun+http://127.0.0.1:{port}/proxy" in err
    assert not (tmp_path / "recording.rrd").exists()  # --spawn alone writes no file
    # --connect to the (still running) stand-in, with a file as well
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    assert main(["replay", str(p), "--connect", url, "--rrd", str(tmp_path / "o.rrd"), "--quiet"]) == 0
    assert len(calls) == 1 and (tmp_path / "o.rrd").stat().st_size > 0
    servers[0].disconnect()


def test_replay_viewer_errors_are_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    from warpdem.cli import main

    p = _recording(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))

    def fails(args: list[str], message: str) -> None:
        assert main(["replay", str(p), *args, "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and message in err, err

    fails(["--spawn"], "warpdem replay: --spawn: no `rerun` viewer executable on PATH")
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    fails(["--connect", url], f"warpdem replay: --connect: nothing accepts connections at {url}")
    fails(["--connect", "localhost:9876"], "--connect/--viewer-port: connect must be a rerun gRPC URL")
    fails(["--spawn", "--connect", url], "give --spawn or --connect, not both")
    fails(["--rrd", str(tmp_path / "o.rrd"), "--spawn"], "no `rerun` viewer executable on PATH")
    assert not (tmp_path / "o.rrd").exists()


def test_live_run_with_spawn_and_no_viewer_stops_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    """`warpdem run` with output.rerun.spawn = true on a machine without a viewer: exit 2, one
    line naming the key, before the settling starts (the run directory keeps its config)."""
    pytest.importorskip("warp")
    from warpdem.cli import main

    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    out = tmp_path / "run"
    args = ["run", "configs/hopper2d_ci.toml", "--out", str(out), "--quiet", "--set", "output.rerun={spawn=true}"]
    assert main(args) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if "Warp CUDA warning" not in ln and ln.strip()]
    assert len(err) == 1 and "output.rerun.spawn: no `rerun` viewer executable on PATH" in err[0], err
    assert (out / "config.toml").exists() and not (out / "recording.rrd").exists()
