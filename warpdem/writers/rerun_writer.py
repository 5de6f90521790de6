"""rerun recorder: an ``.rrd`` recording (and optionally a live viewer) of a run.

One :class:`rerun.RecordingStream` per writer (never rerun's global stream), with the wall-clock
``log_time`` timeline switched off and two timelines: ``step`` (sequence) and ``sim_time``
(duration, seconds). Entities:

``world``               static ``ViewCoordinates.RIGHT_HAND_Y_UP`` (y up, like the simulation)
``world/walls``         static line strips of the walls (2D segments, 3D rectangles), when known
``world/orifice``       static red segment across the aperture, when known
``world/particles``     ``Points3D`` per frame: centres, true radii, colour by speed
``world/force_chains``  ``LineStrips3D`` per frame: one 2-point strip per contact (centre to centre;
                        centre to contact point for a wall contact), radius proportional to |fn|
                        (``0.25 * mean particle radius * fn / mean fn``, clipped at one particle
                        radius), colour ramp by ``fn / 99th percentile``
``scalars/<name>``      ``Scalars`` on both timelines, sent in columns (``send_columns``) every
                        1,000 rows and at close

2D runs are logged in the z = 0 plane with the 3D archetypes: rerun's 2D view draws y downwards
(rerun issue #1387), so the 3D view (looking along -z) is the one that shows a hopper upright.
``rerun`` is imported only inside this module's functions.

Live view (``spawn`` / ``connect``): the stream is teed into the ``.rrd`` file (when there is one)
and a ``rerun.GrpcSink``. ``spawn`` finds the ``rerun`` executable on PATH, starts it with
``rerun.spawn(port=viewer_port, connect=False, ...)`` and streams to
``rerun+http://127.0.0.1:<viewer_port>/proxy``; ``connect`` streams to a viewer or server already
listening at the URL (e.g. one started with ``rerun`` or ``rerun --serve-grpc`` on another
machine). Both are checked before the first frame: no rerun-sdk, no executable, no display or
nothing listening is a :class:`ViewerError` (a :class:`warpdem.config.ConfigError`: one line from
``warpdem run`` and ``warpdem replay``, exit status 2), never a traceback or a silent hang.
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
import time
import uuid
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.config import ConfigError
from warpdem.frame import Frame
from warpdem.writers.base import ScheduledWriter, chain_segments, ramp_colors, speed_colors, thin_frame
from warpdem.writers.options import RerunOptions

SCALAR_FLUSH_ROWS = 1000
LINE_RADIUS_PER_MEAN_FORCE = 0.25  # line radius / mean particle radius at fn = mean fn
VIEWER_EXECUTABLE = "rerun"
LISTEN_TIMEOUT_S = 5.0  # how long a spawned viewer / the connect URL may take to accept a connection
FLUSH_TIMEOUT_S = 60.0  # at close: how long to wait for a viewer to take the buffered frames
#: the option names used in messages; ``warpdem replay`` passes its flags instead
CONFIG_KEYS = {"rerun": "output.rerun", "spawn": "output.rerun.spawn", "connect": "output.rerun.connect"}


class ViewerError(ConfigError):
    """A rerun recording or live view that cannot be had here (no rerun-sdk, no viewer executable,
    no display, nothing listening at the URL). The message names the option and what to do."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(problem, source=key)


def _listening(host: str, port: int, timeout_s: float) -> bool:
    """Whether something accepts TCP connections at host:port within ``timeout_s`` [s]."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=max(0.1, min(1.0, timeout_s))):
                return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.1)


def _url_host_port(url: str) -> tuple[str, int]:
    from urllib.parse import urlsplit

    u = urlsplit(url)
    return u.hostname or "127.0.0.1", int(u.port or 9876)


def _no_display() -> bool:
    return sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("WAYLAND_SOCKET")
    )


def _to3(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    if x.shape[-1] == 3:
        return x
    out = np.zeros(x.shape[:-1] + (3,), dtype=np.float32)
    out[..., : x.shape[-1]] = x
    return out


class RerunWriter(ScheduledWriter):
    """Records frames into a rerun ``.rrd`` file (see the module docstring for the entities)."""

    def __init__(self, options: RerunOptions | None = None, keys: Mapping[str, str] | None = None) -> None:
        super().__init__(options or RerunOptions())
        self.options: RerunOptions
        self.keys = {**CONFIG_KEYS, **(keys or {})}  # option names for error messages
        self.viewer_url: str | None = None
        streams = self.options.streams
        f: set[str] = set()
        if "particles" in streams:
            f |= {"id", "position", "velocity", "radius"}
        if "contacts" in streams:  # segment end points need the particle centres; widths the radii
            f |= {"i", "j", "fn", "point", "id", "position", "radius"}
        if "scalars" in streams:
            f.add("scalars")
        self.fields = frozenset(f)
        self.rec: Any = None
        self.path: Path | None = None
        self._scalars: dict[str, tuple[list[int], list[float], list[float]]] = {}
        self._rows = 0

    def _open(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise ViewerError(
                self.keys["rerun"], "the rerun-sdk package is not installed (pip install rerun-sdk)"
            ) from None

        opts = self.options
        run_id = str(meta.get("run_id") or uuid.uuid4())
        rec = rr.RecordingStream("warpdem", recording_id=run_id)
        if hasattr(rec, "set_log_time_enabled"):
            rec.set_log_time_enabled(False)
        sinks: list[Any] = []
        try:
            if opts.live:  # the viewer first: a failure leaves no empty .rrd behind
                sinks.append(self._viewer_sink(rr, rec))
            if opts.path is not None or not opts.live or meta.get("run_dir"):
                default = Path(meta.get("run_dir") or ".") / "recording.rrd"
                path = Path(opts.path) if opts.path is not None else default
                path.parent.mkdir(parents=True, exist_ok=True)
                self.path = path
                sinks.insert(0, rr.FileSink(os.fspath(path)))
            rec.set_sinks(*sinks)
        except BaseException:
            rec.disconnect()
            raise
        self.rec = rec
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
        self._log_scene(meta, dim)

    def _viewer_sink(self, rr: Any, rec: Any) -> Any:
        """The gRPC sink of the live view, after checking that a viewer listens there."""
        opts = self.options
        if opts.connect is not None:
            host, port = _url_host_port(opts.connect)
            if not _listening(host, port, LISTEN_TIMEOUT_S):
                raise ViewerError(
                    self.keys["connect"],
                    f"nothing accepts connections at {opts.connect} (start a viewer there with "
                    f"`rerun --port {port}`, or a server with `rerun --serve-grpc --port {port}`)",
                )
            self.viewer_url = opts.connect
            return rr.GrpcSink(opts.connect)
        key = self.keys["spawn"]
        exe = shutil.which(VIEWER_EXECUTABLE)
        if exe is None:
            raise ViewerError(
                key,
                f"no `{VIEWER_EXECUTABLE}` viewer executable on PATH (it comes with `pip install "
                "rerun-sdk`); record to a .rrd file and open it with `rerun FILE.rrd` where a viewer is",
            )
        if _no_display():
            raise ViewerError(
                key,
                "no display here (DISPLAY and WAYLAND_DISPLAY unset): a viewer cannot open a window; record "
                "to a .rrd file, or stream to a viewer elsewhere with a connect URL",
            )
        port = opts.viewer_port
        try:
            rr.spawn(
                port=port,
                connect=False,
                hide_welcome_screen=True,
                executable_path=exe,
                recording=rec,
            )
        except Exception as e:  # noqa: BLE001 - rerun raises RuntimeError with a long help text
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ViewerError(key, f"could not start the rerun viewer {exe}: {first}") from None
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        if not _listening("127.0.0.1", port, LISTEN_TIMEOUT_S):
            raise ViewerError(
                key,
                f"the rerun viewer {exe} did not listen on port {port} within {LISTEN_TIMEOUT_S:g} s "
                "(see its messages above)",
            )
        self.viewer_url = url
        return rr.GrpcSink(url)

    def _log_scene(self, meta: Mapping[str, Any], dim: int) -> None:
        import rerun as rr

        strips = []
        for w in meta.get("walls") or ():
            get = w.get if isinstance(w, Mapping) else (lambda k, w=w: getattr(w, k, None))
            if get("p0") is not None:
                strips.append(np.stack([np.asarray(get("p0"), float), np.asarray(get("p1"), float)]))
            elif get("half_u") is not None:
                c, u, v = (np.asarray(get(k), float) for k in ("center", "half_u", "half_v"))
                strips.append(np.stack([c - u - v, c + u - v, c + u + v, c - u + v, c - u - v]))
        if strips:
            self.rec.log(
                "world/walls",
                rr.LineStrips3D(
                    [_to3(s) for s in strips], colors=[[90, 90, 90]], radii=rr.Radius.ui_points(1.5)
                ),
                static=True,
            )
        o = meta.get("orifice")
        if o is not None:
            get = o.get if isinstance(o, Mapping) else (lambda k, d=None: getattr(o, k, d))
            x0, y0, width = float(get("x0")), float(get("y0")), float(get("width"))
            z0 = float(get("z0", 0.0) or 0.0)
            seg = np.array([[x0 - width / 2, y0, z0], [x0 + width / 2, y0, z0]], dtype=np.float32)
            self.rec.log(
                "world/orifice",
                rr.LineStrips3D([seg], colors=[[220, 30, 30]], radii=rr.Radius.ui_points(3.0)),
                static=True,
            )

    def _write(self, frame: Frame) -> None:
        import rerun as rr

        fr = thin_frame(frame, self.options)
        rec = self.rec
        rec.set_time("step", sequence=int(frame.step))
        rec.set_time("sim_time", duration=float(frame.time))
        streams = self.options.streams
        if "particles" in streams and fr.position is not None:
            kw: dict[str, Any] = {}
            if fr.radius is not None:
                kw["radii"] = np.asarray(fr.radius, dtype=np.float32)
            if fr.velocity is not None:
                kw["colors"] = speed_colors(fr.velocity)
            rec.log("world/particles", rr.Points3D(_to3(fr.position), **kw))
        if "contacts" in streams and fr.fn is not None:
            seg = chain_segments(fr)
            if seg is not None:
                fn = np.asarray(fr.fn, dtype=np.float64)
                mean = float(fn.mean()) if fn.size else 0.0
                r_mean = float(np.mean(fr.radius)) if fr.radius is not None and fr.radius.size else 1.0
                if mean > 0:
                    radii = np.minimum(LINE_RADIUS_PER_MEAN_FORCE * r_mean * fn / mean, r_mean)
                else:
                    radii = np.zeros_like(fn)
                p99 = float(np.percentile(fn, 99)) if fn.size else 0.0
                colors = ramp_colors(fn / p99 if p99 > 0 else np.zeros_like(fn))
                rec.log(
                    "world/force_chains",
                    rr.LineStrips3D(_to3(seg), radii=radii.astype(np.float32), colors=colors),
                )
        if "scalars" in streams and fr.scalars:
            for name, v in fr.scalars.items():
                steps, times, vals = self._scalars.setdefault(str(name), ([], [], []))
                steps.append(int(frame.step))
                times.append(float(frame.time))
                vals.append(float("nan") if v is None else float(v))
            self._rows += 1
            if self._rows >= SCALAR_FLUSH_ROWS:
                self._flush_scalars()

    def log_arch(self, frame: Frame, arch: Any) -> None:
        """Log an arch measurement (:class:`warpdem.measure.arch.ArchResult`) at the frame's time:
        ``world/arch`` (the arch's particles joined, orange) and ``scalars/arch_height_m``."""
        import rerun as rr

        if self.rec is None or self.closed:
            return
        self.rec.set_time("step", sequence=int(frame.step))
        self.rec.set_time("sim_time", duration=float(frame.time))
        if arch.found and frame.position is not None and frame.id is not None:
            order = np.argsort(frame.id, kind="stable")
            k = order[np.searchsorted(frame.id[order], np.asarray(arch.particle_ids, dtype=np.int64))]
            strip = rr.LineStrips3D(
                [_to3(frame.position[k])], colors=[[255, 140, 0]], radii=rr.Radius.ui_points(4.0)
            )
            self.rec.log("world/arch", strip)
            self.rec.log("scalars/arch_height_m", rr.Scalars(float(arch.height_m)))
        else:
            self.rec.log("world/arch", rr.Clear(recursive=False))

    def _flush_scalars(self) -> None:
        import rerun as rr

        for name, (steps, times, vals) in self._scalars.items():
            if not steps:
                continue
            self.rec.send_columns(
                f"scalars/{name}",
                indexes=[
                    rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64)),
                    rr.TimeColumn("sim_time", duration=np.asarray(times, dtype=np.float64)),
                ],
                columns=rr.Scalars.columns(scalars=np.asarray(vals, dtype=np.float64)),
            )
            steps.clear()
            times.clear()
            vals.clear()
        self._rows = 0

    def _close(self) -> None:
        if self.rec is None:
            return
        try:
            self._flush_scalars()
            try:
                self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            except RuntimeError as e:  # the viewer went away: the file sink is unaffected
                if self.viewer_url is None:
                    raise
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                warnings.warn(
                    f"rerun viewer at {self.viewer_url} stopped taking frames ({first})", RuntimeWarning, stacklevel=3
                )
        finally:
            try:
                self.rec.disconnect()
            finally:
                self.rec = None
