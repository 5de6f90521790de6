"""The writer protocol, its schedule, contact/particle thinning and :class:`WriterSet`.

A writer says which :class:`~warpdem.frame.Frame` fields it needs (``fields``) and at which step it
next needs them (``next_step``); the run loop advances to the earliest step any writer needs,
copies the union of the fields of the writers due off the device once, and hands the same Frame
to each of them. Nothing is imported, allocated or opened for a writer that is not configured.

How the loop drives writers (see :class:`WriterSet`)::

    ws = WriterSet(writers)                 # e.g. make_writers(mcap_opts, rerun_opts)
    ws.open(meta, dt, dim)                  # meta: see WriterSet.open
    try:
        while not done:
            target = ws.next_step           # None: no writer wants anything more
            ... advance the simulation to min(target, whatever else the loop needs) ...
            if ws.due(step):
                ws.write(state.to_frame(step, time, fields=ws.fields(step)))
    finally:
        ws.close()                          # idempotent; also fine from a SIGINT handler

Steps are counted from step 0 at t = 0 with the constant ``dt`` passed to ``open``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from warpdem.frame import ALL_FIELDS, CONTACT_FIELDS, PARTICLE_FIELDS, Frame

from .options import _CommonOptions


@runtime_checkable
class Writer(Protocol):
    """What the run loop needs from a recorder."""

    #: Frame fields this writer reads (subset of ``frame.ALL_FIELDS``).
    fields: frozenset[str]

    def open(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:
        """Start recording: ``meta`` describes the run (see :meth:`WriterSet.open`), ``dt`` is the
        time step [s], ``dim`` 2 or 3."""
        ...

    def next_step(self, after_step: int) -> int | None:
        """The smallest step ``> after_step`` this writer wants a frame of, or ``None`` for none
        (``after_step=-1`` asks whether step 0 is wanted)."""
        ...

    def write(self, frame: Frame) -> None:
        """Record one frame (its arrays are not modified and not kept after return)."""
        ...

    def close(self) -> None:
        """Finish the file. Idempotent; safe from ``finally`` and from a SIGINT handler."""
        ...


# ------------------------------------------------------------------------------------------------
# schedule


def step_at_or_after(t: float, dt: float) -> int:
    """The first step whose time ``step * dt`` is at or after ``t`` (within rounding)."""
    x = t / dt
    r = round(x)
    if abs(x - r) <= 1e-6 + 1e-12 * abs(x):
        return int(r)
    return int(math.ceil(x))


class Schedule:
    """When a writer records: every ``every_steps`` steps (multiples of it, from step 0) or every
    ``every_s`` seconds (output times ``t_start_s + k * every_s``, each at the first step at or
    after it), inside the window ``[t_start_s, t_end_s]``."""

    def __init__(self, options: _CommonOptions, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number of seconds > 0, got {dt!r}")
        self.dt = float(dt)
        self.every_steps = options.every_steps
        self.every_s = options.every_s
        self.t_start = options.t_start_s
        self.t_end = options.t_end_s
        self.first = step_at_or_after(self.t_start, self.dt)

    def _past_end(self, t: float) -> bool:
        return self.t_end is not None and t > self.t_end + 1e-12 * max(1.0, abs(self.t_end))

    def next_step(self, after_step: int) -> int | None:
        lo = max(int(after_step) + 1, self.first)
        if self.every_steps is not None:
            n = self.every_steps
            s = -(-lo // n) * n
            return None if self._past_end(s * self.dt) else s
        every = self.every_s
        assert every is not None
        if every <= self.dt:  # every step in the window
            return None if self._past_end(lo * self.dt) else lo
        k = max(0, int(math.floor(((lo - 1) * self.dt - self.t_start) / every)) - 1)
        while True:
            t_k = self.t_start + k * every
            if self._past_end(t_k):
                return None
            s = step_at_or_after(t_k, self.dt)
            if s >= lo:
                return s
            k += 1


# ------------------------------------------------------------------------------------------------
# thinning


def _inside(x: np.ndarray, lo: tuple[float, ...], hi: tuple[float, ...]) -> np.ndarray:
    d = x.shape[1]
    if len(lo) != d:
        raise ValueError(f"region of interest has {len(lo)} coordinates but the frame is {d}D")
    return np.all((x >= np.asarray(lo)) & (x <= np.asarray(hi)), axis=1)


def contact_keep_mask(frame: Frame, options: _CommonOptions) -> np.ndarray | None:
    """Boolean mask of the contacts kept by the options, in the frame's order (``None``: all kept).

    Order of the rules: region of interest (contact point inside, inclusive), then
    ``fn >= contact_min_force_N``, then the ``ceil(fraction * remaining)`` strongest of what is
    left (ties broken by position in the list, so the result is deterministic)."""
    if frame.fn is None or not options.thinning:
        return None
    m = frame.fn.shape[0]
    keep = np.ones(m, dtype=bool)
    if options.roi_lo_m is not None:
        if frame.point is None:
            raise ValueError("contact thinning by region of interest needs the contact 'point' field")
        keep &= _inside(frame.point, options.roi_lo_m, options.roi_hi_m)
    if options.contact_min_force_N > 0:
        keep &= frame.fn >= options.contact_min_force_N
    if options.contact_top_fraction < 1:
        idx = np.flatnonzero(keep)
        n_keep = int(math.ceil(options.contact_top_fraction * idx.size))
        if n_keep < idx.size:
            order = np.argsort(-frame.fn[idx], kind="stable")
            keep = np.zeros(m, dtype=bool)
            keep[idx[order[:n_keep]]] = True
    return keep


def particle_keep_mask(frame: Frame, options: _CommonOptions) -> np.ndarray | None:
    """Particles whose centre lies inside the region of interest (``None``: all kept)."""
    if options.roi_lo_m is None or frame.position is None:
        return None
    return _inside(frame.position, options.roi_lo_m, options.roi_hi_m)


def thin_frame(frame: Frame, options: _CommonOptions) -> Frame:
    """The frame with the options' region of interest and contact thinning applied (a new Frame
    sharing unchanged arrays; the input is not modified). Without thinning the frame itself."""
    if not options.thinning:
        return frame
    changes: dict[str, Any] = {}
    pk = particle_keep_mask(frame, options)
    if pk is not None and not pk.all():
        for name in PARTICLE_FIELDS:
            a = getattr(frame, name)
            if a is not None:
                changes[name] = a[pk]
    ck = contact_keep_mask(frame, options)
    if ck is not None and not ck.all():
        for name in CONTACT_FIELDS:
            a = getattr(frame, name)
            if a is not None:
                changes[name] = a[ck]
    return replace(frame, **changes) if changes else frame


# ------------------------------------------------------------------------------------------------
# base class for the recorders

STREAM_FIELDS: dict[str, frozenset[str]] = {
    "particles": frozenset(PARTICLE_FIELDS),
    "contacts": frozenset(CONTACT_FIELDS),
    "scalars": frozenset({"scalars"}),
}


class ScheduledWriter:
    """Common part of the recorders: schedule from the options, thinning, and a close() that is
    idempotent and safe to call re-entrantly (from a signal handler that interrupts ``write``: the
    close then happens as soon as that write returns)."""

    fields: frozenset[str] = frozenset()

    def __init__(self, options: _CommonOptions) -> None:
        self.options = options
        self._schedule: Schedule | None = None
        self._busy = False
        self._close_pending = False
        self._closed = False
        self._opened = False
        f: set[str] = set()
        for s in options.streams:
            f |= STREAM_FIELDS[s]
        if options.roi_lo_m is not None and "contacts" in options.streams:
            f.add("point")
        self.fields = frozenset(f) & ALL_FIELDS

    # subclasses implement these three
    def _open(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:  # pragma: no cover
        raise NotImplementedError

    def _write(self, frame: Frame) -> None:  # pragma: no cover
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover
        raise NotImplementedError

    @property
    def closed(self) -> bool:
        return self._closed

    def open(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:
        if self._opened:
            raise RuntimeError(f"{type(self).__name__} is already open")
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        if self.options.roi_lo_m is not None and len(self.options.roi_lo_m) != dim:
            raise ValueError(
                f"region of interest has {len(self.options.roi_lo_m)} coordinates, the run is {dim}D"
            )
        self._schedule = Schedule(self.options, dt)
        self.dt = float(dt)
        self.dim = int(dim)
        self._opened = True
        self._open(meta, float(dt), int(dim))

    def next_step(self, after_step: int) -> int | None:
        if self._schedule is None or self._closed:
            return None
        return self._schedule.next_step(after_step)

    def write(self, frame: Frame) -> None:
        if self._closed or self._close_pending or not self._opened:
            return
        self._busy = True
        try:
            self._write(frame)
        finally:
            self._busy = False
            if self._close_pending:
                self._close_pending = False
                self.close()

    def close(self) -> None:
        if self._closed:
            return
        if self._busy:  # called from a signal handler in the middle of write()
            self._close_pending = True
            return
        self._closed = True
        if self._opened:
            self._close()

    def __enter__(self) -> ScheduledWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class WriterSet:
    """The writers of one run, driven together by the loop (see the module docstring)."""

    def __init__(self, writers: Iterable[Writer] = ()) -> None:
        self.writers: list[Writer] = list(writers)
        self._next: list[int | None] = [None] * len(self.writers)
        self._closed = False

    def __len__(self) -> int:
        return len(self.writers)

    def open(self, meta: Mapping[str, Any], dt: float, dim: int) -> None:
        """Open every writer. ``meta`` (all keys optional): ``config`` (the resolved config, a dict
        or dataclass, stored as JSON), ``run_id`` (str), ``run_dir`` (default output folder),
        ``orifice`` (:class:`warpdem.measure.arch.Orifice` or its dict), ``arch_params``
        (:class:`warpdem.measure.arch.ArchParams` or dict), ``walls`` (list of walls.Segment/Rect/
        Plane), ``domain`` (walls.Domain), ``precision`` ("float32"/"float64")."""
        try:
            for w in self.writers:
                w.open(meta, dt, dim)
        except BaseException:
            self.close()
            raise
        self._next = [w.next_step(-1) for w in self.writers]

    @property
    def next_step(self) -> int | None:
        """The earliest step any writer needs, or ``None``."""
        pending = [s for s in self._next if s is not None]
        return min(pending) if pending else None

    def _due(self, step: int) -> list[int]:
        return [k for k, s in enumerate(self._next) if s is not None and s <= step]

    def due(self, step: int) -> bool:
        """Whether some writer wants the frame of ``step`` (or one it has passed)."""
        return bool(self._due(step))

    def fields(self, step: int) -> frozenset[str]:
        """Union of the fields of the writers due at ``step``: what the loop copies off the device."""
        out: frozenset[str] = frozenset()
        for k in self._due(step):
            out |= self.writers[k].fields
        return out

    def write(self, frame: Frame) -> None:
        """Hand the frame to the writers due at ``frame.step`` and advance their schedules."""
        for k in self._due(frame.step):
            w = self.writers[k]
            w.write(frame)
            self._next[k] = w.next_step(frame.step)

    def close(self) -> None:
        """Close every writer (each even if another fails; the first error is re-raised)."""
        if self._closed:
            return
        self._closed = True
        self._next = [None] * len(self.writers)
        first: BaseException | None = None
        for w in self.writers:
            try:
                w.close()
            except BaseException as e:  # noqa: BLE001 - keep closing the others
                first = first or e
        if first is not None:
            raise first

    def __enter__(self) -> WriterSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------------------------
# colours shared by the viewers' channels

# a perceptually ordered ramp (dark blue -> teal -> yellow), 5 stops, RGB 0-255
_RAMP = np.array([[48, 18, 59], [40, 110, 190], [30, 180, 160], [160, 220, 60], [250, 230, 40]], dtype=float)


def ramp_colors(x: np.ndarray) -> np.ndarray:
    """RGBA uint8 colours, shape (n, 4), for values ``x`` in [0, 1] (clipped)."""
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=float)), 0.0, 1.0) * (len(_RAMP) - 1)
    k = np.minimum(x.astype(int), len(_RAMP) - 2)
    f = (x - k)[:, None]
    rgb = _RAMP[k] * (1 - f) + _RAMP[k + 1] * f
    out = np.empty((x.shape[0], 4), dtype=np.uint8)
    out[:, :3] = np.rint(rgb)
    out[:, 3] = 255
    return out


def speed_colors(velocity: np.ndarray) -> np.ndarray:
    """Particle colours by speed, scaled to the frame's 99th percentile."""
    v = np.linalg.norm(np.asarray(velocity, dtype=float).reshape(velocity.shape[0], -1), axis=1)
    ref = float(np.percentile(v, 99)) if v.size else 0.0
    return ramp_colors(v / ref if ref > 0 else np.zeros_like(v))


def chain_segments(frame: Frame) -> np.ndarray | None:
    """End points of the force-chain segments, shape (m, 2, dim): particle centre to particle centre,
    or to the contact point for wall contacts and for partners missing from the frame (thinned away).
    ``None`` when the frame lacks the contact list."""
    if frame.i is None or frame.j is None:
        return None
    m = frame.i.shape[0]
    if frame.position is None or frame.id is None:
        if frame.point is None:
            return None
        p = frame.point
        return np.stack([p, p], axis=1)
    order = np.argsort(frame.id, kind="stable")
    sid = frame.id[order]
    n = sid.shape[0]

    def rows(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(sid, ids), 0, max(n - 1, 0))
        ok = (sid[k] == ids) if n else np.zeros(ids.shape, dtype=bool)
        return order[k] if n else k, ok

    ri, oki = rows(frame.i)
    rj, okj = rows(frame.j)
    okj &= frame.j >= 0
    seg = np.empty((m, 2, frame.dim), dtype=frame.position.dtype)
    fallback = (
        frame.point if frame.point is not None else np.zeros((m, frame.dim), dtype=frame.position.dtype)
    )
    seg[:, 0] = np.where(oki[:, None], frame.position[ri] if n else 0.0, fallback)
    seg[:, 1] = np.where(okj[:, None], frame.position[rj] if n else 0.0, fallback)
    return seg
