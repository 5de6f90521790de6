"""MCAP recorder (:class:`McapWriter`) and reader (:class:`McapRun`) of warpdem frames.

The file is a plain MCAP 1 file (https://mcap.dev): chunked, zstd/lz4/uncompressed. Per output
step the writer appends up to three messages, all with ``log_time = publish_time = round(time * 1e9)``
(simulation time in ns) and in this order:

``/warpdem/particles``  schema ``warpdem.ParticleFrame``, message encoding ``x-warpdem-soa``
``/warpdem/contacts``   schema ``warpdem.ContactFrame``, message encoding ``x-warpdem-soa``
``/warpdem/scalars``    schema ``warpdem.Scalars`` (``jsonschema``), message encoding ``json``

An ``x-warpdem-soa`` message is a 32-byte little-endian header (struct ``<4sHHqdIB3x``: magic
``WDP1``/``WDC1``, layout version, bitmask of the arrays present, step, time [s] as float64, count,
dim) followed by the present arrays, each C-contiguous, little-endian, no padding, in the order the
schema lists them. The schema record (encoding ``x-warpdem-layout+json``) holds that layout as JSON
(array names, dtypes, components, units), so a file describes itself; the float dtype is the run's
(float32 or float64) and values round-trip bit-exactly. See ``docs/recording.md``.

Run metadata are MCAP metadata records written right after the header (so they survive a file cut
short): ``warpdem.recording`` (format, dim, dt, streams, options), ``warpdem.versions``,
``warpdem.units``, ``warpdem.config`` (resolved config as JSON), ``warpdem.scene`` (orifice, walls,
domain, arch parameters when the loop passes them). ``warpdem.index`` (steps and times of all
frames) is written at close.

A file cut short (crash, kill) has no summary; :class:`McapRun` then reads it sequentially with a
tolerant loop over :class:`mcap.stream_reader.StreamReader` records and returns every frame of the
complete chunks, with a warning. Damage anywhere (flipped bytes) gives a :class:`RecordingError` or
the frames before it with a warning: the summary CRC, chunk CRCs, the chunk index, unknown opcodes
(which mcap would skip silently) and the frame sequence numbers are checked, and every read is
capped at the bytes left in the file, so memory stays below the file size. ``mcap`` is imported
only inside this module's functions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import struct
import sys
import threading
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.frame import Frame

from .base import ScheduledWriter, thin_frame
from .options import McapOptions

FORMAT = "warpdem-mcap"
FORMAT_VERSION = 1
LAYOUT_VERSION = 1

TOPIC_PARTICLES = "/warpdem/particles"
TOPIC_CONTACTS = "/warpdem/contacts"
TOPIC_SCALARS = "/warpdem/scalars"
TOPIC_FOX_PARTICLES = "/foxglove/particles"
TOPIC_FOX_CHAINS = "/foxglove/force_chains"
STREAM_TOPICS = {"particles": TOPIC_PARTICLES, "contacts": TOPIC_CONTACTS, "scalars": TOPIC_SCALARS}

SOA_ENCODING = "x-warpdem-soa"
LAYOUT_ENCODING = "x-warpdem-layout+json"
HEADER = struct.Struct("<4sHHqdIB3x")  # 32 bytes
MAGIC = {"particles": b"WDP1", "contacts": b"WDC1"}

#: (name, dtype ("float": the run's float dtype), components ("dim", "spin" or a number), unit)
ARRAYS: dict[str, tuple[tuple[str, str, str | int, str], ...]] = {
    "particles": (
        ("id", "<i8", 1, "1"),
        ("position", "float", "dim", "m"),
        ("velocity", "float", "dim", "m/s"),
        ("radius", "float", 1, "m"),
        ("spin", "float", "spin", "rad/s"),
    ),
    # 8-byte arrays first: every array then starts at an offset that is a multiple of its item size
    "contacts": (
        ("point", "float", "dim", "m"),
        ("normal", "float", "dim", "1"),
        ("fn", "float", 1, "N"),
        ("ft", "float", "dim", "N"),
        ("i", "<i4", 1, "1"),
        ("j", "<i4", 1, "1"),
    ),
}
SCHEMA_NAMES = {"particles": "warpdem.ParticleFrame", "contacts": "warpdem.ContactFrame"}

UNITS = {
    "time": "s",
    "id": "1",
    "position": "m",
    "velocity": "m/s",
    "radius": "m",
    "spin": "rad/s",
    "i": "1 (particle id)",
    "j": "1 (particle id, or -1 - wall_index for a wall)",
    "point": "m",
    "normal": "1 (unit vector from j towards i)",
    "fn": "N",
    "ft": "N",
    "scalars": "as in each name's suffix (e.g. _J, _N, _per_s)",
}

SCALARS_JSONSCHEMA = {
    "title": "warpdem.Scalars",
    "type": "object",
    "properties": {
        "step": {"type": "integer"},
        "time_s": {"type": "number"},
        "scalars": {"type": "object", "additionalProperties": {"type": ["number", "null"]}},
    },
    "required": ["step", "time_s", "scalars"],
}

#: readers refuse records larger than this or than the file, and chunks claiming more than this
#: uncompressed (corrupt length fields): memory stays bounded by the file size (and this cap)
RECORD_SIZE_LIMIT = 1 << 30
UNCOMPRESSED_LIMIT = 2 << 30
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: the footer record (opcode 0x02, length 20, summary_start, summary_offset_start, summary_crc)
FOOTER = struct.Struct("<BQQQI")


class RecordingError(Exception):
    """A recording that cannot be read (missing, not MCAP, not warpdem, corrupt). One-line message."""


class RecordingWarning(UserWarning):
    """A recording read only in part (cut short or damaged after some complete frames)."""


def _components(spec: str | int, dim: int) -> int:
    if spec == "dim":
        return dim
    if spec == "spin":
        return 1 if dim == 2 else 3
    return int(spec)


def layout(stream: str, float_dtype: np.dtype, dim: int) -> dict[str, Any]:
    """The self-describing layout stored in the schema record of ``stream`` (particles/contacts)."""
    fd = np.dtype(float_dtype).newbyteorder("<").str
    arrays = []
    for bit, (name, dt, comp, unit) in enumerate(ARRAYS[stream]):
        arrays.append(
            {
                "name": name,
                "dtype": fd if dt == "float" else dt,
                "components": _components(comp, dim),
                "unit": unit,
                "present_bit": bit,
            }
        )
    return {
        "format": SOA_ENCODING,
        "layout_version": LAYOUT_VERSION,
        "byte_order": "little",
        "header": {
            "struct": HEADER.format,
            "size": HEADER.size,
            "fields": ["magic", "layout_version", "present_mask", "step", "time_s", "count", "dim"],
            "magic": MAGIC[stream].decode(),
        },
        "float_dtype": fd,
        "dim": dim,
        "arrays": arrays,
        "rule": "after the header come the arrays whose present_bit is set in present_mask, in this "
        "order, each count*components items, C order, no padding; shape (count,) when components is 1, "
        "else (count, components)",
    }


# ------------------------------------------------------------------------------------------------
# encoding / decoding of one SoA message


def encode_soa(stream: str, frame: Frame, float_dtype: np.dtype) -> bytes | None:
    """Bytes of one ``x-warpdem-soa`` message for ``stream``, or ``None`` when no array is present."""
    dim = frame.dim
    parts: list[Any] = []
    present = 0
    count: int | None = None
    fd = np.dtype(float_dtype).newbyteorder("<")
    for bit, (name, dt, comp, _unit) in enumerate(ARRAYS[stream]):
        a = getattr(frame, name)
        if a is None:
            continue
        c = _components(comp, dim)
        arr = np.ascontiguousarray(a, dtype=fd if dt == "float" else np.dtype(dt))
        n = arr.shape[0] if arr.ndim >= 1 else -1
        want = (n,) if c == 1 else (n, c)
        if c == 1 and arr.shape == (n, 1):
            arr = arr.reshape(n)
        if arr.shape != want:
            raise ValueError(f"Frame.{name} has shape {np.shape(a)}, expected {want} for a {dim}D frame")
        if count is None:
            count = n
        elif n != count:
            raise ValueError(f"Frame.{name} has {n} rows but the other {stream} arrays have {count}")
        parts.append(arr.data)
        present |= 1 << bit
    if count is None:
        return None
    header = HEADER.pack(
        MAGIC[stream], LAYOUT_VERSION, present, int(frame.step), float(frame.time), count, dim
    )
    return b"".join([header, *parts])


def decode_soa(lay: Mapping[str, Any], data: bytes) -> tuple[int, float, int, dict[str, np.ndarray]]:
    """Inverse of :func:`encode_soa` using the schema's layout: ``(step, time, dim, arrays)``."""
    if len(data) < HEADER.size:
        raise RecordingError(f"message of {len(data)} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, present, step, time, count, dim = HEADER.unpack_from(data, 0)
    if magic.decode(errors="replace") != lay["header"]["magic"] or version != lay["layout_version"]:
        raise RecordingError(f"message header {magic!r} v{version} does not match its schema")
    out: dict[str, np.ndarray] = {}
    off = HEADER.size
    for a in lay["arrays"]:
        if not present & (1 << a["present_bit"]):
            continue
        dt = np.dtype(a["dtype"])
        c = int(a["components"])
        nitems = count * c
        nbytes = nitems * dt.itemsize
        if off + nbytes > len(data):
            raise RecordingError(f"message too short for array {a['name']!r} ({count} rows)")
        arr = np.frombuffer(data, dtype=dt, count=nitems, offset=off)
        off += nbytes
        arr = arr.reshape((count,) if c == 1 else (count, c)).astype(dt.newbyteorder("="), copy=True)
        out[a["name"]] = arr
    if off != len(data):
        raise RecordingError(f"message has {len(data) - off} trailing bytes")
    return int(step), float(time), int(dim), out


# ------------------------------------------------------------------------------------------------
# JSON helpers


def _jsonable(o: Any) -> Any:
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        d = {f.name: getattr(o, f.name) for f in dataclasses.fields(o)}
        d["__type__"] = type(o).__name__
        return d
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    if isinstance(o, set | frozenset):
        return sorted(o)
    return str(o)


def to_json(o: Any) -> str:
    return json.dumps(o, default=_jsonable, sort_keys=True)


def _finite_or_none(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _versions() -> dict[str, str]:
    from importlib import metadata

    from warpdem import __version__

    out = {"warpdem": __version__, "numpy": np.__version__, "python": sys.version.split()[0]}
    for dist, key in (("warp-lang", "warp"), ("mcap", "mcap"), ("foxglove-sdk", "foxglove-sdk")):
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


# ------------------------------------------------------------------------------------------------
# writer


class McapWriter(ScheduledWriter):
    """Records frames into an MCAP file (see the module docstring for the layout)."""

    def __init__(self, options: McapOptions | None = None) -> None:
        super().__init__(options or McapOptions())
        self.options: McapOptions
        self.path: Path | None = None
        self._fh: Any = None
        self._w: Any = None
        self._channels: dict[str, int] = {}
        self._float: np.dtype | None = None
        self._steps: list[int] = []
        self._times: list[float] = []
        self._seq = 0
        self._fox: Any = None
        self.bytes_written = 0

    # -- open ---------------------------------------------------------------------------------
    def _open(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:
        from warpdem.config import ConfigError

        opts = self.options
        try:
            from mcap.writer import CompressionType
            from mcap.writer import Writer as _McapWriter
        except ImportError:
            raise ConfigError("the mcap package is not installed (pip install mcap)", source="output.mcap") from None
        need = {"zstd": ("zstandard", "zstandard"), "lz4": ("lz4.frame", "lz4")}.get(opts.compression)
        if need is not None:  # checked before the file exists: mcap would fail later, less clearly
            try:
                __import__(need[0])
            except ImportError:
                raise ConfigError(
                    f"needs the {need[1]} package (pip install {need[1]}), or choose another compression",
                    source="output.mcap",
                    key="compression",
                    value=opts.compression,
                    allowed=", ".join(f'"{c}"' for c in ("zstd", "lz4", "none")),
                ) from None
        if opts.path is not None:
            path = Path(opts.path)
        else:
            path = Path(meta.get("run_dir") or ".") / "recording.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        prec = meta.get("precision")
        if prec is not None:
            self._float = np.dtype(str(prec))
            if self._float not in (np.dtype(np.float32), np.dtype(np.float64)):
                raise ValueError(f"precision must be float32 or float64, got {prec!r}")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        # buffered, flushed after every frame: each finished chunk reaches the OS at once, so a
        # killed process loses only the chunk being filled (held in mcap's chunk builder)
        self._fh = open(path, "wb")  # noqa: SIM115 - closed in _close
        try:
            self._w = _McapWriter(
                self._fh, chunk_size=opts.chunk_size_bytes, compression=comp[opts.compression]
            )
            self._w.start(profile="", library=f"warpdem {_versions()['warpdem']}")
            self._write_metadata(meta, dt, dim)
            if opts.foxglove:
                self._fox = _FoxgloveChannels.create(self._w)
        except BaseException:
            self._fh.close()
            self._fh = None  # _close (from the caller's cleanup) must not flush it again
            self._w = None
            raise

    def _write_metadata(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:
        opts = self.options
        rec = {
            "format": FORMAT,
            "format_version": str(FORMAT_VERSION),
            "dim": str(dim),
            "dt_s": repr(float(dt)),
            "streams": json.dumps(list(opts.streams)),
            "options": to_json(opts.to_dict()),
            "run_id": str(meta.get("run_id", "")),
            "log_time": "simulation time in ns, round(time_s * 1e9)",
        }
        if self._float is not None:
            rec["float_dtype"] = self._float.name
        self._w.add_metadata("warpdem.recording", rec)
        self._w.add_metadata("warpdem.versions", _versions())
        self._w.add_metadata("warpdem.units", dict(UNITS))
        if meta.get("config") is not None:
            self._w.add_metadata("warpdem.config", {"json": to_json(meta["config"])})
        scene = {
            k: to_json(meta[k])
            for k in ("orifice", "arch_params", "walls", "domain")
            if meta.get(k) is not None
        }
        if scene:
            self._w.add_metadata("warpdem.scene", scene)

    def _channel(self, stream: str) -> int:
        ch = self._channels.get(stream)
        if ch is not None:
            return ch
        if stream == "scalars":
            sid = self._w.register_schema(
                "warpdem.Scalars", "jsonschema", json.dumps(SCALARS_JSONSCHEMA).encode()
            )
            ch = self._w.register_channel(TOPIC_SCALARS, "json", sid)
        else:
            assert self._float is not None
            lay = layout(stream, self._float, self.dim)
            sid = self._w.register_schema(SCHEMA_NAMES[stream], LAYOUT_ENCODING, json.dumps(lay).encode())
            ch = self._w.register_channel(
                STREAM_TOPICS[stream], SOA_ENCODING, sid, metadata={"float_dtype": self._float.name}
            )
        self._channels[stream] = ch
        return ch

    def _pick_float(self, frame: Frame) -> np.dtype:
        if self._float is None:
            kinds = [
                getattr(frame, n).dtype
                for n in ("position", "velocity", "radius", "spin", "point", "normal", "fn", "ft")
                if getattr(frame, n) is not None and np.asarray(getattr(frame, n)).dtype.kind == "f"
            ]
            self._float = (
                np.dtype(np.float64)
                if any(k == np.float64 for k in kinds) or not kinds
                else (np.dtype(np.float32))
            )
        return self._float

    # -- write --------------------------------------------------------------------------------
    def _write(self, frame: Frame) -> None:
        with _signals_held():  # a frame is written whole or not at all
            self._write_frame(frame)

    def _write_frame(self, frame: Frame) -> None:
        if frame.dim != self.dim:
            raise ValueError(f"frame is {frame.dim}D, the recording {self.dim}D")
        fr = thin_frame(frame, self.options)
        fd = self._pick_float(fr)
        t_ns = max(0, int(round(float(frame.time) * 1e9)))
        seq = self._seq & 0xFFFFFFFF
        wrote = False
        for stream in ("particles", "contacts"):
            if stream not in self.options.streams:
                continue
            data = encode_soa(stream, fr, fd)
            if data is None:
                continue
            self._w.add_message(
                self._channel(stream), log_time=t_ns, publish_time=t_ns, data=data, sequence=seq
            )
            self.bytes_written += len(data)
            wrote = True
        if "scalars" in self.options.streams:
            payload = {
                "step": int(frame.step),
                "time_s": float(frame.time),
                "scalars": {str(k): _finite_or_none(v) for k, v in frame.scalars.items()},
            }
            data = json.dumps(payload).encode()
            self._w.add_message(
                self._channel("scalars"), log_time=t_ns, publish_time=t_ns, data=data, sequence=seq
            )
            self.bytes_written += len(data)
            wrote = True
        if self._fox is not None:
            self._fox.write(fr, t_ns)
        self._fh.flush()
        if wrote:
            self._steps.append(int(frame.step))
            self._times.append(float(frame.time))
            self._seq += 1

    # -- close --------------------------------------------------------------------------------
    def _close(self) -> None:
        try:
            if self._w is not None:
                self._w.add_metadata(
                    "warpdem.index",
                    {"steps": json.dumps(self._steps), "times_s": json.dumps(self._times)},
                )
                self._w.finish()
        finally:
            self._w = None
            self._fox = None
            if self._fh is not None:
                try:
                    self._fh.flush()
                finally:
                    self._fh.close()
                    self._fh = None


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT/SIGTERM while a frame is written and deliver them after it: a
    KeyboardInterrupt raised inside the mcap writer can leave a chunk half written that the
    summary written by ``close`` then indexes (a damaged file). Main thread only (elsewhere
    Python delivers no signals)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[tuple[int, Any]] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda signum, frame: held.append((signum, frame))) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        for signum, frame in held:
            h = old[signum]
            if callable(h):
                h(signum, frame)  # e.g. Python's default SIGINT handler: KeyboardInterrupt now
            elif h == signal.SIG_DFL:
                signal.raise_signal(signum)


class _FoxgloveChannels:
    """``foxglove.PointCloud`` (particles) and ``foxglove.SceneUpdate`` (force chains as LineList
    primitives in K thickness classes), protobuf-encoded with foxglove-sdk's message classes."""

    K = 8

    def __init__(self, w: Any, m: Any) -> None:
        self.w = w
        self.m = m
        pc = m.PointCloud.get_schema()
        su = m.SceneUpdate.get_schema()
        sid = w.register_schema(pc.name, pc.encoding, bytes(pc.data))
        self.ch_pc = w.register_channel(TOPIC_FOX_PARTICLES, "protobuf", sid)
        sid = w.register_schema(su.name, su.encoding, bytes(su.data))
        self.ch_su = w.register_channel(TOPIC_FOX_CHAINS, "protobuf", sid)

    @classmethod
    def create(cls, w: Any) -> _FoxgloveChannels | None:
        try:
            import foxglove.messages as m
        except ImportError:
            warnings.warn(
                "output.mcap.foxglove = true but the foxglove-sdk package is not installed: "
                "Foxglove channels are not written",
                RuntimeWarning,
                stacklevel=3,
            )
            return None
        return cls(w, m)

    def write(self, fr: Frame, t_ns: int) -> None:
        from .base import speed_colors

        m = self.m
        if fr.position is None:
            return
        ts = m.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
        pose = m.Pose(position=m.Vector3(x=0, y=0, z=0), orientation=m.Quaternion(x=0, y=0, z=0, w=1))
        n = fr.position.shape[0]
        xyz = np.zeros((n, 3), dtype=np.float32)
        xyz[:, : fr.dim] = fr.position
        rec = np.zeros(n, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
        rec["xyz"] = xyz
        rec["rgba"] = speed_colors(fr.velocity) if fr.velocity is not None else (150, 150, 150, 255)
        T = m.PackedElementFieldNumericType
        flds = [m.PackedElementField(name=c, offset=4 * k, type=T.Float32) for k, c in enumerate("xyz")]
        flds += [
            m.PackedElementField(name=c, offset=12 + k, type=T.Uint8)
            for k, c in enumerate(("red", "green", "blue", "alpha"))
        ]
        msg = m.PointCloud(
            timestamp=ts, frame_id="world", pose=pose, point_stride=16, fields=flds, data=rec.tobytes()
        )
        self.w.add_message(self.ch_pc, log_time=t_ns, publish_time=t_ns, data=msg.encode())
        if fr.fn is None or fr.i is None or fr.j is None or fr.id is None:
            return
        # shared point list: particle centres, then wall contact points; LineList index pairs
        wall = fr.j < 0
        keep = ~wall if fr.point is None else np.ones(fr.j.shape[0], dtype=bool)
        i_, j_, fn = fr.i[keep], fr.j[keep], fr.fn[keep]
        wall = wall[keep]
        order = np.argsort(fr.id, kind="stable")
        sid = fr.id[order]
        pi = order[np.clip(np.searchsorted(sid, i_), 0, n - 1)]
        pj = order[np.clip(np.searchsorted(sid, np.where(wall, i_, j_)), 0, n - 1)]
        extra = fr.point[keep][wall] if wall.any() else np.zeros((0, fr.dim))
        pts = np.zeros((n + extra.shape[0], 3))
        pts[:n, : fr.dim] = fr.position
        pts[n:, : fr.dim] = extra
        pj[wall] = n + np.arange(int(wall.sum()))
        points = [m.Point3(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
        fmax = float(fn.max()) if fn.size else 0.0
        r_mean = float(np.mean(fr.radius)) if fr.radius is not None and fr.radius.size else 1.0
        lines = []
        if fmax > 0:
            b = np.minimum((fn / fmax * self.K).astype(int), self.K - 1)
            for k in range(self.K):
                sel = np.flatnonzero(b == k)
                if sel.size == 0:
                    continue
                idx = np.empty(2 * sel.size, dtype=np.int64)
                idx[0::2] = pi[sel]
                idx[1::2] = pj[sel]
                shade = 0.6 * (1 - (k + 1) / self.K)
                lines.append(
                    m.LinePrimitive(
                        type=m.LinePrimitiveLineType.LineList,
                        pose=pose,
                        thickness=float(r_mean * (k + 1) / self.K),
                        scale_invariant=False,
                        points=points,
                        color=m.Color(r=shade, g=shade, b=shade, a=1.0),
                        indices=idx.tolist(),
                    )
                )
        ent = m.SceneEntity(id="force_chains", frame_id="world", timestamp=ts, lines=lines)
        msg = m.SceneUpdate(entities=[ent])
        self.w.add_message(self.ch_su, log_time=t_ns, publish_time=t_ns, data=msg.encode())


# ------------------------------------------------------------------------------------------------
# reader


def _parse_slice(frames: slice | str | None) -> tuple[int | None, int | None]:
    if frames is None:
        return None, None
    if isinstance(frames, slice):
        if frames.step not in (None, 1):
            raise ValueError("use every= for a stride, not a slice step")
        return frames.start, frames.stop
    s = str(frames).strip()
    if ":" not in s:
        try:
            k = int(s)
        except ValueError:
            raise ValueError(f"frames must look like A:B, A: or :B (integers), got {frames!r}") from None
        return k, k + 1
    a, b = s.split(":", 1)
    try:
        return (int(a) if a.strip() else None, int(b) if b.strip() else None)
    except ValueError:
        raise ValueError(f"frames must look like A:B, A: or :B (integers), got {frames!r}") from None


class McapRun:
    """A warpdem MCAP recording opened for reading.

    ``meta`` holds the metadata records (name -> dict of str); ``dim``, ``dt``, ``streams``,
    ``options``, ``config``, ``scene`` (orifice, walls, ... as parsed JSON), ``versions`` and
    ``units`` are parsed from them. ``complete`` is False for a file cut short; ``warnings`` lists
    what was lost. ``frames(...)`` yields :class:`Frame` objects. Raises :class:`RecordingError` for
    a missing, non-MCAP, foreign or unreadable file.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        if not self.path.exists():
            raise RecordingError("no such file")
        if self.path.is_dir():
            raise RecordingError("is a directory, not an MCAP file")
        size = self.path.stat().st_size
        with open(self.path, "rb") as fh:
            magic = fh.read(8)
        if size == 0:
            raise RecordingError("empty file")
        if magic != MCAP_MAGIC:
            raise RecordingError("not an MCAP file (bad magic bytes)")
        self.size_bytes = size
        self._limit = min(RECORD_SIZE_LIMIT, size)  # no record can be longer than the file
        self.meta: dict[str, dict[str, str]] = {}
        self.complete = False
        self.summary_state = "none"
        self._summary_channels: dict[int, Any] = {}
        self._summary_schemas: dict[int, Any] = {}
        self._chunk_ends: list[int] = []
        self.message_counts: dict[str, int] = {}
        self._read_summary()
        if not self.complete:
            self._scan_front_metadata()
        self._parse_meta()

    # -- opening ------------------------------------------------------------------------------
    def _summary_state(self) -> str:
        """``"ok"`` (summary present, CRC matches or not recorded), ``"none"`` (no footer, or a
        footer without summary) or ``"damaged"`` (footer or summary bytes do not check out).
        mcap's reader does not check the summary CRC itself; a damaged summary is not trusted."""
        import zlib

        size = self.size_bytes
        if size < 8 + FOOTER.size + 8:
            return "none"
        with open(self.path, "rb") as fh:
            fh.seek(size - FOOTER.size - 8)
            tail = fh.read(FOOTER.size + 8)
            if tail[-8:] != MCAP_MAGIC:
                return "none"  # cut short (or the closing magic damaged): read sequentially
            opcode, length, start, _offsets, crc = FOOTER.unpack_from(tail, 0)
            if opcode != 0x02 or length != 20:
                return "damaged"
            if start == 0:
                return "none"
            if not 8 <= start <= size - FOOTER.size - 8:
                return "damaged"
            if crc == 0:  # written without CRCs
                return "ok"
            fh.seek(start)
            got, left = 0, size - 8 - 4 - start  # summary bytes + the footer up to its CRC field
            while left > 0:
                block = fh.read(min(left, 1 << 20))
                if not block:
                    return "damaged"
                got = zlib.crc32(block, got)
                left -= len(block)
        return "ok" if got == crc else "damaged"

    def _read_summary(self) -> None:
        from mcap.reader import SeekingReader

        state = self.summary_state = self._summary_state()
        if state != "ok":
            if state == "damaged":
                self._warn("summary section damaged (CRC mismatch): reading the file sequentially")
            return
        try:
            with open(self.path, "rb") as raw:
                r = SeekingReader(_CappedReader(raw, self.size_bytes), record_size_limit=self._limit)
                summary = r.get_summary()
                if summary is None:
                    return
                self._summary_channels = dict(summary.channels)
                self._summary_schemas = dict(summary.schemas)
                self._chunk_ends = sorted(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes)
                if summary.statistics is not None:
                    for cid, cnt in summary.statistics.channel_message_counts.items():
                        ch = summary.channels.get(cid)
                        if ch is not None:
                            self.message_counts[ch.topic] = cnt
                for rec in r.iter_metadata():
                    self.meta[rec.name] = dict(rec.metadata)
                self.complete = True
        except Exception:  # noqa: BLE001 - no usable summary: fall back to a sequential scan
            self.meta = {}
            self._summary_channels = {}
            self._summary_schemas = {}
            self._chunk_ends = []
            self.complete = False

    def _scan_front_metadata(self) -> None:
        """Metadata records of a file without summary: they precede the first chunk."""
        from mcap.records import Chunk, Message, Metadata

        with open(self.path, "rb") as raw:
            sr = _strict_stream_reader()(
                _CappedReader(raw, self.size_bytes), emit_chunks=True, record_size_limit=self._limit
            )
            try:
                for rec in sr.records:
                    if isinstance(rec, Metadata):
                        self.meta[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Chunk | Message):
                        break
            except Exception:  # noqa: BLE001 - cut short inside the metadata: judged below
                pass

    def _parse_meta(self) -> None:
        rec = self.meta.get("warpdem.recording")
        if rec is None or rec.get("format") != FORMAT:
            topics = sorted({c.topic for c in self._summary_channels.values()})
            what = f"topics: {', '.join(topics)}" if topics else "no warpdem metadata"
            raise RecordingError(f"not a warpdem recording ({what})")
        try:
            version = int(rec.get("format_version", "0"))
            self.dim = int(rec["dim"])
            self.dt = float(rec["dt_s"])
            self.streams: tuple[str, ...] = tuple(json.loads(rec["streams"]))
            self.options: dict[str, Any] = json.loads(rec.get("options", "{}"))
        except (KeyError, ValueError) as e:
            raise RecordingError(f"damaged warpdem.recording metadata ({e})") from None
        bad = [s for s in self.streams if s not in STREAM_TOPICS]
        if self.dim not in (2, 3) or not (math.isfinite(self.dt) and self.dt > 0) or bad:
            raise RecordingError(
                f"damaged warpdem.recording metadata (dim {self.dim}, dt_s {self.dt!r}, streams {self.streams!r})"
            )
        if version > FORMAT_VERSION:
            raise RecordingError(
                f"recording format version {version} is newer than this warpdem reads ({FORMAT_VERSION})"
            )
        self.run_id = rec.get("run_id", "")
        self.versions = dict(self.meta.get("warpdem.versions", {}))
        self.units = dict(self.meta.get("warpdem.units", {}))
        self.config: Any = None
        cfg = self.meta.get("warpdem.config", {}).get("json")
        try:
            self.config = json.loads(cfg) if cfg else None
        except ValueError:
            self._warn("damaged warpdem.config metadata (not JSON): config ignored")
        self.scene: dict[str, Any] = {}
        for k, v in self.meta.get("warpdem.scene", {}).items():
            try:
                self.scene[k] = json.loads(v)
            except ValueError:
                self._warn(f"damaged warpdem.scene metadata ({k!r} is not JSON): ignored")
        idx = self.meta.get("warpdem.index")
        self.index: list[tuple[int, float]] | None = None
        if idx is not None:
            try:
                self.index = list(zip(json.loads(idx["steps"]), json.loads(idx["times_s"]), strict=True))
            except (KeyError, ValueError):
                self.index = None
        if not self.complete and self.summary_state != "damaged":
            self._warn("file has no summary (cut short or not closed): reading the complete chunks only")

    def _warn(self, msg: str) -> None:
        if msg not in self.warnings:
            self.warnings.append(msg)
            warnings.warn(f"{self.path}: {msg}", RecordingWarning, stacklevel=3)

    @property
    def float_dtype(self) -> np.dtype | None:
        fd = self.meta.get("warpdem.recording", {}).get("float_dtype")
        if fd:
            return np.dtype(fd)
        for s in self._summary_schemas.values():
            if s.encoding == LAYOUT_ENCODING:
                return np.dtype(json.loads(s.data)["float_dtype"])
        return None

    def __len__(self) -> int:
        if self.index is not None:
            return len(self.index)
        return sum(1 for _ in self.frames(streams=("scalars",) if "scalars" in self.streams else None))

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    # -- reading ------------------------------------------------------------------------------
    def _messages(
        self, topics: set[str], lo_ns: int | None, hi_ns: int | None
    ) -> Iterator[tuple[str, Any, bytes]]:
        """(topic, schema, data) of the wanted messages in file order; stops at the first damage
        with a warning (what was read before stays valid)."""
        from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
        from mcap.stream_reader import breakup_chunk

        schemas: dict[int, Any] = dict(self._summary_schemas)
        channels: dict[int, Any] = dict(self._summary_channels)
        known = self.complete and {c.topic for c in channels.values()} >= topics
        ours = set(STREAM_TOPICS.values())
        ends = self._chunk_ends  # from the (CRC-checked) summary; empty without one
        k_end = 0
        last_seq: int | None = None

        def handle(rec: Any) -> Iterator[tuple[str, Any, bytes]]:
            nonlocal last_seq
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is not None and ch.topic in ours:
                    # all messages of a frame share its sequence number, +1 per frame: a jump
                    # means frames were lost in between (a damaged record skipped as unknown)
                    if last_seq is not None and rec.sequence not in (last_seq, (last_seq + 1) & 0xFFFFFFFF):
                        raise RecordingError(f"frame sequence jumps from {last_seq} to {rec.sequence}")
                    last_seq = rec.sequence
                if ch is None or ch.topic not in topics:
                    return
                if (lo_ns is not None and rec.log_time < lo_ns) or (
                    hi_ns is not None and rec.log_time > hi_ns
                ):
                    return
                yield ch.topic, schemas.get(ch.schema_id), rec.data

        with open(self.path, "rb") as raw:
            fh = _CappedReader(raw, self.size_bytes)
            sr = _strict_stream_reader()(
                fh, emit_chunks=True, record_size_limit=self._limit, validate_crcs=True
            )
            pos = "start"
            try:
                for rec in sr.records:
                    if isinstance(rec, Chunk):
                        end = fh.tell()
                        if ends:  # every chunk the index lists must come, in order
                            if k_end >= len(ends) or ends[k_end] != end:
                                where = ends[k_end] if k_end < len(ends) else end
                                raise RecordingError(f"the chunk ending at byte {where} is missing (damaged)")
                            k_end += 1
                        if known and (
                            (lo_ns is not None and rec.message_end_time < lo_ns)
                            or (hi_ns is not None and rec.message_start_time > hi_ns)
                        ):
                            last_seq = None  # frames skipped on purpose
                            continue
                        if rec.uncompressed_size > UNCOMPRESSED_LIMIT:
                            raise RecordingError(f"chunk claims {rec.uncompressed_size} bytes uncompressed")
                        for inner in breakup_chunk(rec, validate_crc=True):
                            yield from handle(inner)
                        pos = f"chunk ending at byte {fh.tell()}"
                    elif isinstance(rec, DataEnd | Footer):
                        return
                    else:
                        yield from handle(rec)
            except GeneratorExit:
                raise
            except Exception as e:  # noqa: BLE001 - damage: keep what was read
                if type(e).__name__ == "EndOfFile":
                    self._warn(f"file ends inside a record after the {pos}; later frames are lost")
                else:
                    why = type(e).__name__ if not str(e) else f"{type(e).__name__}: {e}"
                    self._warn(f"unreadable after the {pos} ({why}); later frames are lost")
                raise _Damaged() from None

    def frames(
        self,
        frames: slice | str | None = None,
        every: int = 1,
        t_start: float | None = None,
        t_end: float | None = None,
        streams: tuple[str, ...] | None = None,
    ) -> Iterator[Frame]:
        """Frames in file order; the arguments are those of :meth:`iter_indexed`."""
        for _k, fr in self.iter_indexed(frames, every, t_start, t_end, streams):
            yield fr

    def iter_indexed(
        self,
        frames: slice | str | None = None,
        every: int = 1,
        t_start: float | None = None,
        t_end: float | None = None,
        streams: tuple[str, ...] | None = None,
    ) -> Iterator[tuple[int, Frame]]:
        """``(frame number, Frame)`` in file order. ``frames``: ``"A:B"`` (or a slice) of frame
        numbers (0-based, end excluded, Python slice semantics for negative numbers when the file has
        an index);
        ``t_start``/``t_end``: simulation-time window [s], inclusive; ``every``: every N-th of the
        frames selected so far; ``streams``: which recorded streams to decode (default all)."""
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        a, b = _parse_slice(frames)
        want = tuple(s for s in (streams or self.streams) if s in self.streams)
        topics = {STREAM_TOPICS[s] for s in want}
        lo_ns = None if t_start is None else int(math.ceil(t_start * 1e9 - 0.5))
        hi_ns = None if t_end is None else int(math.floor(t_end * 1e9 + 0.5))
        ordinals: dict[int, int] | None = None
        if self.index is not None:
            ordinals = {s: k for k, (s, _t) in enumerate(self.index)}
            n = len(self.index)
            a2, b2, _ = slice(a, b).indices(n)
            if a is not None or b is not None:
                if a2 >= b2:
                    return
                t_a = int(round(self.index[a2][1] * 1e9))
                t_b = int(round(self.index[b2 - 1][1] * 1e9))
                lo_ns = t_a if lo_ns is None else max(lo_ns, t_a)
                hi_ns = t_b if hi_ns is None else min(hi_ns, t_b)
            a, b = a2, b2
        elif (a is not None and a < 0) or (b is not None and b < 0):
            raise ValueError("negative frame numbers need a complete file (with its frame index)")
        layouts: dict[int, dict[str, Any]] = {}
        topic_stream = {v: k for k, v in STREAM_TOPICS.items()}

        def build(step: int, parts: dict[str, Any]) -> Frame:
            fr = Frame(step=step, time=parts.pop("__time__"), dim=self.dim)
            for k, v in parts.items():
                setattr(fr, k, v)
            return fr

        counter = -1
        selected = 0
        cur_step: int | None = None
        cur: dict[str, Any] = {}
        have: set[str] = set()

        def emit() -> Iterator[tuple[int, Frame]]:
            nonlocal counter, selected
            if cur_step is None:
                return
            counter = ordinals.get(cur_step, counter + 1) if ordinals is not None else counter + 1
            if a is not None and counter < a:
                return
            if b is not None and counter >= b:
                return
            selected += 1
            if (selected - 1) % every == 0:
                yield counter, build(cur_step, cur)

        damaged = False
        try:
            for topic, schema, data in self._messages(topics, lo_ns, hi_ns):
                stream = topic_stream[topic]
                try:
                    step, time, arrays = _decode_message(stream, topic, schema, data, layouts)
                except (ValueError, KeyError, TypeError, AttributeError, struct.error) as e:
                    # CRC-valid bytes that still do not decode (a foreign writer on our topic)
                    raise RecordingError(f"{topic}: {type(e).__name__}: {e}") from None
                if step != cur_step:
                    yield from emit()
                    cur_step, cur, have = step, {"__time__": time}, set()
                    if b is not None and ordinals is None and counter + 1 >= b:
                        return
                cur.update(arrays)
                have.add(stream)
        except _Damaged:
            damaged = True
        except RecordingError as e:
            self._warn(f"damaged message ({e}); later frames are lost")
            damaged = True
        if damaged or not self.complete:
            if have != set(want):
                return  # the last frame may be partial: drop it
        yield from emit()


class _Damaged(Exception):
    pass


def _strict_stream_reader() -> type:
    """mcap's StreamReader, except that a record of unknown opcode is an error (mcap skips them, as
    the spec allows; a warpdem file has none, so one is a damaged record header)."""
    from mcap.stream_reader import StreamReader

    class _Strict(StreamReader):
        def _read_record(self, opcode: int, length: int) -> Any:
            rec = super()._read_record(opcode, length)
            if rec is None:
                raise RecordingError(f"record of unknown opcode 0x{opcode:02x} (damaged record header)")
            return rec

    return _Strict if hasattr(StreamReader, "_read_record") else StreamReader


class _CappedReader:
    """A binary file whose ``read(n)`` never asks for more than the bytes left: a corrupt length
    field inside a record (a string, a chunk's data) then costs at most the file's size, not the
    up to 4 GiB it claims (Python allocates the requested size before reading)."""

    def __init__(self, fh: Any, size: int) -> None:
        self._fh = fh
        self._size = size

    def read(self, n: int | None = -1) -> bytes:
        left = max(0, self._size - self._fh.tell())
        return self._fh.read(left if n is None or n < 0 or n > left else n)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._fh.seek(offset, whence)

    def tell(self) -> int:
        return self._fh.tell()

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True


def _decode_message(
    stream: str, topic: str, schema: Any, data: bytes, layouts: dict[int, dict[str, Any]]
) -> tuple[int, float, dict[str, Any]]:
    """``(step, time, arrays)`` of one message; ``arrays`` holds ``scalars`` (a dict) for the
    scalars stream. ``layouts`` caches the parsed layout of each schema id."""
    if stream == "scalars":
        d = json.loads(data)
        values = {str(k): (float("nan") if v is None else float(v)) for k, v in d["scalars"].items()}
        return int(d["step"]), float(d["time_s"]), {"scalars": values}
    if schema is None or schema.encoding != LAYOUT_ENCODING:
        raise RecordingError(f"{topic} has no warpdem layout schema")
    lay = layouts.get(schema.id)
    if lay is None:
        lay = layouts[schema.id] = json.loads(schema.data)
    step, time, _dim, arrays = decode_soa(lay, data)
    return step, time, arrays
