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
"""

from __future__ import annotations

import os
import shutil
import uuid
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from warpdem.frame import Frame
from warpdem.writers.base import ScheduledWriter, chain_segments, ramp_colors, speed_colors, thin_frame
from warpdem.writers.options import RerunOptions

SCALAR_FLUSH_ROWS = 1000
LINE_RADIUS_PER_MEAN_FORCE = 0.25  # line radius / mean particle radius at fn = mean fn


def _to3(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    if x.shape[-1] == 3:
        return x
    out = np.zeros(x.shape[:-1] + (3,), dtype=np.float32)
    out[..., : x.shape[-1]] = x
    return out


class RerunWriter(ScheduledWriter):
    """Records frames into a rerun ``.rrd`` file (see the module docstring for the entities)."""

    def __init__(self, options: RerunOptions | None = None) -> None:
        super().__init__(options or RerunOptions())
        self.options: RerunOptions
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
        import rerun as rr

        opts = self.options
        run_id = str(meta.get("run_id") or uuid.uuid4())
        self.rec = rr.RecordingStream("warpdem", recording_id=run_id)
        if hasattr(self.rec, "set_log_time_enabled"):
            self.rec.set_log_time_enabled(False)
        sinks: list[Any] = []
        if opts.path is not None or not opts.spawn or meta.get("run_dir"):
            default = Path(meta.get("run_dir") or ".") / "recording.rrd"
            path = Path(opts.path) if opts.path is not None else default
            path.parent.mkdir(parents=True, exist_ok=True)
            self.path = path
            sinks.append(rr.FileSink(os.fspath(path)))
        if opts.spawn:
            if shutil.which("rerun") is None:
                warnings.warn("output.rerun.spawn: no rerun viewer on PATH; not shown live", stacklevel=3)
            else:
                try:
                    self.rec.spawn(connect=False)
                    sinks.append(rr.GrpcSink())
                except Exception as e:  # noqa: BLE001 - a viewer is a convenience, never fatal
                    warnings.warn(f"output.rerun.spawn: could not start the viewer ({e})", stacklevel=3)
        if not sinks:
            raise RuntimeError("rerun writer: no viewer could be started and no output path was given")
        self.rec.set_sinks(*sinks)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
        self._log_scene(meta, dim)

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
            self.rec.flush()
        finally:
            try:
                self.rec.disconnect()
            finally:
                self.rec = None
