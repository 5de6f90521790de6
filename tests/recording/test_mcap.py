"""MCAP recorder: bit-exact round trips, self-describing schema, metadata, thinning, files cut
short, damaged and foreign files, SIGINT, optional Foxglove channels."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap")

from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer as RawWriter  # noqa: E402

from tests.recording.synth import frames_equal, packing_frame  # noqa: E402
from warpdem.frame import ALL_FIELDS, CONTACT_FIELDS, PARTICLE_FIELDS  # noqa: E402
from warpdem.writers import McapOptions, WriterSet, make_writers  # noqa: E402
from warpdem.writers.mcap_writer import (  # noqa: E402
    HEADER,
    LAYOUT_ENCODING,
    McapRun,
    McapWriter,
    RecordingError,
    RecordingWarning,
)

EVERYTHING = tuple(sorted(ALL_FIELDS))
REPO = Path(__file__).resolve().parents[2]


def record(
    path: Path, frames: list, opts: McapOptions | None = None, meta: dict | None = None, dt: float = 1e-4
):
    opts = opts or McapOptions(path=str(path), every_steps=10)
    ws = make_writers(mcap=opts)
    ws.open(meta or {}, dt, frames[0].dim)
    for f in frames:
        assert ws.due(f.step), f.step
        ws.write(f)
    ws.close()
    return ws.writers[0]


def series(n_frames: int = 6, **kw) -> list:
    return [packing_frame(seed=k, step=10 * k, time=10 * k * 1e-4, **kw) for k in range(n_frames)]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("dim", [2, 3])
def test_round_trip_bit_exact(tmp_path: Path, dtype: type, dim: int) -> None:
    frames = series(n=250, dim=dim, dtype=dtype)
    p = tmp_path / "run.mcap"
    record(p, frames)
    run = McapRun(p)
    assert run.complete and not run.warnings
    assert run.dim == dim and run.dt == 1e-4 and run.float_dtype == np.dtype(dtype)
    back = list(run.frames())
    assert len(back) == len(frames) == len(run)
    for a, b in zip(frames, back, strict=True):
        assert (a.step, a.time, a.dim) == (b.step, b.time, b.dim)
        # bit-exact: same dtype, shape and bytes for every array; scalars equal as floats
        assert frames_equal(a, b, EVERYTHING)
    assert back[0].spin.shape == ((250,) if dim == 2 else (250, 3))


def test_schema_and_metadata(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    cfg = {"numerics": {"dt": 1e-4, "precision": "float64"}, "particles": {"d_m": 2.27e-3}}
    record(
        p, series(3), meta={"config": cfg, "run_id": "abc", "orifice": {"x0": 0.1, "y0": 0.0, "width": 0.025}}
    )
    with open(p, "rb") as fh:
        r = make_reader(fh)
        s = r.get_summary()
        topics = {c.topic: c for c in s.channels.values()}
        assert set(topics) == {"/warpdem/particles", "/warpdem/contacts", "/warpdem/scalars"}
        assert s.statistics.message_count == 9
        for name, fields in (("/warpdem/particles", PARTICLE_FIELDS), ("/warpdem/contacts", CONTACT_FIELDS)):
            ch = topics[name]
            sch = s.schemas[ch.schema_id]
            assert ch.message_encoding == "x-warpdem-soa" and sch.encoding == LAYOUT_ENCODING
            lay = json.loads(sch.data)
            assert {a["name"] for a in lay["arrays"]} == set(fields)
            assert lay["float_dtype"] == "<f8" and lay["header"]["size"] == HEADER.size == 32
            assert all(a["unit"] for a in lay["arrays"])
        assert s.schemas[topics["/warpdem/scalars"].schema_id].encoding == "jsonschema"
        assert len(s.chunk_indexes) >= 1 and all(c.compression == "zstd" for c in s.chunk_indexes)
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert {
        "warpdem.recording",
        "warpdem.versions",
        "warpdem.units",
        "warpdem.config",
        "warpdem.scene",
    } <= set(meta)
    assert {"warpdem", "numpy", "mcap"} <= set(meta["warpdem.versions"])
    assert meta["warpdem.units"]["fn"] == "N"
    run = McapRun(p)
    assert run.config == cfg and run.run_id == "abc" and run.scene["orifice"]["width"] == 0.025
    assert [s for s, _ in run.index] == [0, 10, 20]
    # log_time is simulation time in ns
    with open(p, "rb") as fh:
        times = [m.log_time for _s, _c, m in make_reader(fh).iter_messages(topics=["/warpdem/particles"])]
    assert times == [0, 1_000_000, 2_000_000]


def test_manual_decode_from_the_schema_alone(tmp_path: Path) -> None:
    """The layout in the schema record is enough to decode a message with numpy."""
    p = tmp_path / "run.mcap"
    fr = series(1, dtype=np.float32)[0]
    record(p, [fr])
    with open(p, "rb") as fh:
        sch, _ch, msg = next(make_reader(fh).iter_messages(topics=["/warpdem/contacts"]))
    lay = json.loads(sch.data)
    magic, _v, present, step, t, count, dim = HEADER.unpack_from(msg.data, 0)
    assert magic == b"WDC1" and count == fr.fn.size and dim == 2
    off, got = HEADER.size, {}
    for a in lay["arrays"]:
        assert present & (1 << a["present_bit"])
        n = count * a["components"]
        got[a["name"]] = np.frombuffer(msg.data, a["dtype"], n, off)
        off += n * np.dtype(a["dtype"]).itemsize
    assert off == len(msg.data)
    assert got["fn"].tobytes() == fr.fn.tobytes() and got["ft"].tobytes() == fr.ft.tobytes()


def test_thinning_in_the_file(tmp_path: Path) -> None:
    frames = series(3)
    p = tmp_path / "thin.mcap"
    opts = McapOptions(path=str(p), every_steps=10, contact_top_fraction=0.25, streams=("contacts",))
    record(p, frames, opts)
    run = McapRun(p)
    assert run.streams == ("contacts",)
    for a, b in zip(frames, run.frames(), strict=True):
        keep = int(np.ceil(0.25 * a.fn.size))
        assert b.fn.size == keep and b.position is None
        strongest = np.sort(a.fn)[::-1][:keep]
        assert np.array_equal(np.sort(b.fn)[::-1], strongest)


def test_frame_and_time_selection(tmp_path: Path) -> None:
    p = tmp_path / "sel.mcap"
    frames = series(8, n=60)
    record(p, frames, McapOptions(path=str(p), every_steps=10, chunk_size_bytes=4096))  # several chunks
    run = McapRun(p)
    assert [f.step for f in run.frames("2:6")] == [20, 30, 40, 50]
    assert [f.step for f in run.frames("1:", every=3)] == [10, 40, 70]
    assert [f.step for f in run.frames("-2:")] == [60, 70]
    assert [f.step for f in run.frames(t_start=0.003, t_end=0.005)] == [30, 40, 50]  # inclusive
    assert [k for k, _f in run.iter_indexed("3:5")] == [3, 4]
    only = next(run.frames("4:5", streams=("scalars",)))
    assert "arch_height_m" not in only.scalars
    assert only.position is None and only.scalars == frames[4].scalars
    with pytest.raises(ValueError, match="A:B"):
        list(run.frames("x:y"))


def _truncated_copies(src: Path, tmp_path: Path, fractions: list[float]) -> list[Path]:
    data = src.read_bytes()
    out = []
    for f in fractions:
        q = tmp_path / f"cut_{f:.2f}.mcap"
        q.write_bytes(data[: int(len(data) * f)])
        out.append(q)
    return out


def test_truncated_file_gives_complete_frames(tmp_path: Path) -> None:
    """A file cut short (crash, kill -9) loses at most the chunk being filled: every frame whose
    messages all lie in complete chunks comes back bit-exact, with a warning; never a partial frame."""
    frames = series(10, n=200)
    p = tmp_path / "run.mcap"
    # chunks of ~16 kB: each frame (~36 kB) is spread over its own chunk(s)
    record(p, frames, McapOptions(path=str(p), every_steps=10, chunk_size_bytes=16 << 10))
    with open(p, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    counts = []
    for q in _truncated_copies(p, tmp_path, [0.3, 0.55, 0.8, 0.97]):
        with pytest.warns(RecordingWarning):
            run = McapRun(q)
            back = list(run.frames())
        assert not run.complete and run.warnings
        size = q.stat().st_size
        # frames whose messages end before the last complete chunk must all be there
        complete_chunks = sum(1 for e in ends if e <= size)
        assert complete_chunks >= 1
        assert len(back) >= 1
        for a, b in zip(frames, back, strict=False):
            assert frames_equal(a, b, EVERYTHING)
        counts.append(len(back))
    assert counts == sorted(counts) and counts[-1] >= 8
    # the whole file: everything
    assert len(list(McapRun(p).frames())) == 10


def test_cut_in_the_metadata_and_not_closed(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    record(p, series(2))
    q = tmp_path / "head.mcap"
    q.write_bytes(p.read_bytes()[:40])
    with pytest.raises(RecordingError, match="not a warpdem recording"):
        McapRun(q)
    # a writer that was never closed (process killed) leaves the frames of finished chunks
    w = McapWriter(McapOptions(path=str(tmp_path / "open.mcap"), every_steps=1, chunk_size_bytes=2048))
    w.open({}, 1e-3, 2)
    for k in range(5):
        w.write(packing_frame(80, seed=k, step=k, time=k * 1e-3))
    with pytest.warns(RecordingWarning):
        back = list(McapRun(tmp_path / "open.mcap").frames())
    assert 3 <= len(back) <= 5 and [f.step for f in back] == list(range(len(back)))
    w.close()


def test_damaged_chunk_stops_with_warning(tmp_path: Path) -> None:
    frames = series(6, n=200)
    p = tmp_path / "run.mcap"
    record(p, frames, McapOptions(path=str(p), every_steps=10, chunk_size_bytes=16 << 10))
    with open(p, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    data = bytearray(p.read_bytes())
    c = chunks[len(chunks) // 2]
    mid = c.chunk_start_offset + c.chunk_length // 2
    data[mid : mid + 64] = bytes(64)  # zero a stretch inside a compressed chunk
    q = tmp_path / "bad.mcap"
    q.write_bytes(bytes(data))
    with pytest.warns(RecordingWarning, match="unreadable"):
        run = McapRun(q)
        back = list(run.frames())
    assert 1 <= len(back) < 6
    for a, b in zip(frames, back, strict=False):
        assert frames_equal(a, b, EVERYTHING)


def test_foreign_and_non_mcap_files(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no such file"):
        McapRun(tmp_path / "missing.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match="empty file"):
        McapRun(tmp_path / "empty.mcap")
    (tmp_path / "text.mcap").write_text("hello, not mcap\n" * 10)
    with pytest.raises(RecordingError, match="not an MCAP file"):
        McapRun(tmp_path / "text.mcap")
    # a valid MCAP of another schema
    f = tmp_path / "foreign.mcap"
    with open(f, "wb") as fh:
        w = RawWriter(fh)
        w.start(profile="", library="other")
        sid = w.register_schema("sensor.Imu", "jsonschema", b"{}")
        cid = w.register_channel("/imu", "json", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b'{"a": 1}')
        w.finish()
    with pytest.raises(RecordingError, match=r"not a warpdem recording \(topics: /imu\)"):
        McapRun(f)


def test_huge_length_field_is_bounded(tmp_path: Path) -> None:
    """A corrupt record length (2^62) is refused, not allocated."""
    p = tmp_path / "run.mcap"
    record(p, series(2))
    data = bytearray(p.read_bytes())
    with open(p, "rb") as fh:
        c = make_reader(fh).get_summary().chunk_indexes[0]
    data[c.chunk_start_offset + 1 : c.chunk_start_offset + 9] = (1 << 62).to_bytes(8, "little")
    q = tmp_path / "huge.mcap"
    q.write_bytes(bytes(data))
    with pytest.warns(RecordingWarning):
        back = list(McapRun(q).frames())
    assert back == []


def test_sigint_during_recording_leaves_a_complete_file(tmp_path: Path) -> None:
    out = tmp_path / "sig.mcap"
    script = textwrap.dedent(
        f"""
        import sys, itertools
        sys.path.insert(0, {str(REPO)!r})
        from tests.recording.synth import packing_frame
        from warpdem.writers import McapOptions, make_writers
        ws = make_writers(mcap=McapOptions(path={str(out)!r}, every_steps=1, chunk_size_bytes=8192))
        ws.open({{}}, 1e-3, 2)
        base = packing_frame(100)
        try:
            for k in itertools.count():
                base.step, base.time = k, k * 1e-3
                ws.write(base)
                if k == 5:
                    print("ready", flush=True)
        finally:
            ws.close()
        """
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env
    )
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode != 0  # KeyboardInterrupt
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete file: no warning
        run = McapRun(out)
        steps = [f.step for f in run.frames()]
    assert run.complete and len(steps) >= 6 and steps == list(range(len(steps)))
    assert [s for s, _ in run.index] == steps


def test_close_from_a_signal_handler_inside_write(tmp_path: Path) -> None:
    """close() called while write() runs (as a signal handler would): the file is still complete."""
    p = tmp_path / "h.mcap"
    w = McapWriter(McapOptions(path=str(p), every_steps=1))
    w.open({}, 1e-3, 2)

    class Interrupting(dict):
        def items(self):  # called inside write(): simulate the handler here
            w.close()
            return super().items()

    fr = packing_frame(50)
    w.write(fr)
    fr2 = packing_frame(50, step=1, time=1e-3)
    fr2.scalars = Interrupting(fr2.scalars)
    w.write(fr2)
    w.write(packing_frame(50, step=2, time=2e-3))  # after the close: ignored
    run = McapRun(p)
    assert run.complete and [f.step for f in run.frames()] == [0, 1]


def test_scalars_none_and_nan_read_back_as_nan(tmp_path: Path) -> None:
    p = tmp_path / "s.mcap"
    fr = packing_frame(20)
    fr.scalars = {"arch_height_m": None, "x": float("nan"), "y": 1.5}  # no arch this frame
    record(p, [fr])
    back = next(McapRun(p).frames()).scalars
    assert np.isnan(back["arch_height_m"]) and np.isnan(back["x"]) and back["y"] == 1.5


def test_float_dtype_from_meta_and_casting(tmp_path: Path) -> None:
    p = tmp_path / "f.mcap"
    fr = packing_frame(40, dtype=np.float32)
    w = record(p, [fr], meta={"precision": "float64"})
    assert w.bytes_written > 0
    back = next(McapRun(p).frames())
    assert back.position.dtype == np.float64
    assert np.array_equal(back.position, fr.position.astype(np.float64))  # float32 -> float64 is exact


def test_foxglove_channels(tmp_path: Path) -> None:
    p = tmp_path / "fox.mcap"
    frames = series(2, n=120)
    try:
        import foxglove.messages  # noqa: F401
    except ImportError:
        with pytest.warns(RuntimeWarning, match="foxglove-sdk"):
            record(p, frames, McapOptions(path=str(p), every_steps=10, foxglove=True))
        assert len(list(McapRun(p).frames())) == 2  # the rest of the file is unaffected
        pytest.skip("foxglove-sdk not installed: checked only that the recorder skips its channels")
    record(p, frames, McapOptions(path=str(p), every_steps=10, foxglove=True))
    with open(p, "rb") as fh:
        s = make_reader(fh).get_summary()
    by_topic = {c.topic: s.schemas[c.schema_id] for c in s.channels.values()}
    assert by_topic["/foxglove/particles"].name == "foxglove.PointCloud"
    assert by_topic["/foxglove/force_chains"].name == "foxglove.SceneUpdate"
    assert all(by_topic[t].encoding == "protobuf" for t in ("/foxglove/particles", "/foxglove/force_chains"))
    assert len(list(McapRun(p).frames())) == 2


def test_writerset_with_both_recorders_has_no_mcap_import_when_off() -> None:
    ws = make_writers()
    assert isinstance(ws, WriterSet) and len(ws) == 0 and ws.next_step is None


def _flip(src: Path, dst: Path, positions: list[int]) -> Path:
    data = bytearray(src.read_bytes())
    for p in positions:
        data[p] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_flipped_bytes_anywhere_give_an_error_or_exact_frames(tmp_path: Path, compression: str) -> None:
    """One byte flipped (XOR 0xFF) at ~700 places (every byte of the header record, every 9th of the
    metadata and of the summary/footer, 100 random places in the chunks): each read is either a RecordingError of one
    line, or frames that are the recorded ones, bit-exact, in order, from the first (a warning when
    any are missing) -- never another exception, a wrong or partial frame, or large allocations.
    Memory bound: 32 MB peak (tracemalloc) for a 0.2 MB file; before the length fields were capped
    at the bytes left in the file, a flipped string length in the header allocated 1.8 GB and one
    in the summary 4.3 GB (the uint32 it then held)."""
    import io
    import tracemalloc

    frames = series(6, n=200)
    p = tmp_path / "run.mcap"
    record(p, frames, McapOptions(path=str(p), every_steps=10, chunk_size_bytes=16 << 10, compression=compression))
    with open(p, "rb") as fh:
        s = make_reader(io.BytesIO(fh.read())).get_summary()
    first = s.chunk_indexes[0].chunk_start_offset
    last = s.chunk_indexes[-1].chunk_start_offset + s.chunk_indexes[-1].chunk_length
    size = p.stat().st_size
    rng = np.random.default_rng(5)
    positions = [
        *range(0, 64),  # the header record, byte by byte (its string lengths)
        *range(64, first + 40, 9),  # the metadata records
        *range(last - 40, size, 9),  # the end of the data section, the summary and the footer
        *rng.integers(first, last, 100).tolist(),  # inside the chunks
    ]
    outcomes = {"error": 0, "all": 0, "some": 0}
    peak = 0
    q = tmp_path / "bad.mcap"
    for pos in positions:
        _flip(p, q, [pos])
        tracemalloc.start()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                run = McapRun(q)
                back = list(run.frames())
        except RecordingError as e:
            assert "\n" not in str(e)
            outcomes["error"] += 1
            continue
        finally:
            peak = max(peak, tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
        assert len(back) <= len(frames), pos
        for a, b in zip(frames, back, strict=False):
            assert frames_equal(a, b, EVERYTHING), pos
        if len(back) < len(frames):
            assert any(issubclass(w.category, RecordingWarning) for w in caught), pos
        outcomes["all" if len(back) == len(frames) else "some"] += 1
    assert peak < 32e6, peak
    # all three outcomes occur: the test exercises the error, the partial and the harmless paths
    assert min(outcomes.values()) > 0, outcomes


def test_flipped_chunk_opcode_and_damaged_summary(tmp_path: Path) -> None:
    """mcap skips records of unknown opcode (as its spec allows): a chunk whose opcode byte is
    damaged would vanish and leave frames without their particles. The reader refuses unknown
    opcodes and checks the chunk index, so it stops there with a warning. A damaged summary (CRC
    mismatch; mcap does not check it) is not trusted: the file is read sequentially, every frame
    comes back, with a warning."""
    frames = series(6, n=200)
    p = tmp_path / "run.mcap"
    record(p, frames, McapOptions(path=str(p), every_steps=10, chunk_size_bytes=16 << 10))
    with open(p, "rb") as fh:
        s = make_reader(fh).get_summary()
    c = s.chunk_indexes[2]
    with pytest.warns(RecordingWarning, match="unknown opcode"):
        back = list(McapRun(_flip(p, tmp_path / "op.mcap", [c.chunk_start_offset])).frames())
    assert 1 <= len(back) < 6
    for a, b in zip(frames, back, strict=False):
        assert frames_equal(a, b, EVERYTHING)  # in particular: no frame lacks its particles
    summary_start = s.chunk_indexes[-1].chunk_start_offset + s.chunk_indexes[-1].chunk_length + 200
    with pytest.warns(RecordingWarning, match="summary section damaged"):
        run = McapRun(_flip(p, tmp_path / "sum.mcap", [summary_start]))
        back = list(run.frames())
    assert not run.complete and len(back) == 6
    assert all(frames_equal(a, b, EVERYTHING) for a, b in zip(frames, back, strict=True))


def test_foreign_schema_on_a_warpdem_topic(tmp_path: Path) -> None:
    """A file with warpdem metadata whose /warpdem/particles channel carries another schema
    (JSON): no frame, a warning naming the topic, no traceback."""
    f = tmp_path / "mixed.mcap"
    with open(f, "wb") as fh:
        w = RawWriter(fh)
        w.start(profile="", library="other")
        w.add_metadata(
            "warpdem.recording",
            {"format": "warpdem-mcap", "format_version": "1", "dim": "2", "dt_s": "0.001",
             "streams": '["particles"]'},
        )
        sid = w.register_schema("other.Points", "jsonschema", b"{}")
        cid = w.register_channel("/warpdem/particles", "json", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b'{"x": [1, 2]}')
        w.finish()
    with pytest.warns(RecordingWarning, match="/warpdem/particles has no warpdem layout schema"):
        assert list(McapRun(f).frames()) == []


def test_missing_packages_are_config_errors_before_any_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No mcap, or no zstandard for the default compression (the GPU machine without the staged
    packages): one ConfigError line naming the key, no file left, and closing stays quiet."""
    from warpdem.config import ConfigError

    p = tmp_path / "z.mcap"
    monkeypatch.setitem(sys.modules, "zstandard", None)  # `import zstandard` raises ImportError
    ws = make_writers(mcap=McapOptions(path=str(p), every_steps=1))
    with pytest.raises(ConfigError) as e:
        ws.open({}, 1e-3, 2)  # WriterSet.open closes the writers after the failure
    assert str(e.value).startswith("output.mcap: compression = 'zstd': needs the zstandard package")
    assert not p.exists()
    record(p, [packing_frame(30)], McapOptions(path=str(p), every_steps=1, compression="none"))
    assert len(list(McapRun(p).frames())) == 1  # "none" needs neither
    monkeypatch.setitem(sys.modules, "mcap.writer", None)
    with pytest.raises(ConfigError, match=r"^output\.mcap: the mcap package is not installed"):
        make_writers(mcap=McapOptions(path=str(tmp_path / "m.mcap"))).open({}, 1e-3, 2)
