"""Options of the recorders, as the ``[output.mcap]`` and ``[output.rerun]`` tables give them.

Both are frozen dataclasses, validated on construction (``ValueError`` naming the field, the bad
value and what is allowed). :meth:`McapOptions.from_table` / :meth:`RerunOptions.from_table` build
one from a TOML table and reject unknown keys with their key path.

Common fields (SI units):
    streams               which streams to record: any of ``"particles"``, ``"contacts"``, ``"scalars"``
    every_steps           record every N steps (counted from step 0) ...
    every_s               ... or every so many seconds of simulated time (default 0.01 s when neither)
    t_start_s, t_end_s    time window [s] (inclusive); ``t_end_s=None``: to the end of the run
    contact_min_force_N   keep only contacts with ``fn >= contact_min_force_N`` [N]
    contact_top_fraction  then keep only this fraction of the contacts, the strongest (0 < f <= 1)
    roi_lo_m, roi_hi_m    region of interest [m] (both or neither, ``dim`` numbers each): particles whose
                          centre and contacts whose contact point lies inside are kept
    path                  output file (``None``: ``<run_dir>/recording.mcap`` / ``recording.rrd``)
MCAP only: ``compression`` (``"zstd"``, ``"lz4"``, ``"none"``), ``chunk_size_bytes`` (a file cut short
loses at most the last chunk), ``foxglove`` (also write Foxglove-viewable channels).
rerun only: ``spawn`` (start a local rerun viewer, listening on ``viewer_port``, and stream to it
besides writing ``path``), ``connect`` (stream to a viewer or gRPC server already listening at this
URL, ``rerun+http://HOST:PORT/proxy``, instead of spawning one). The config file has ``spawn``;
``connect`` and ``viewer_port`` are config keys too (``output.rerun.connect``, ``output.rerun.viewer_port``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

STREAMS = ("particles", "contacts", "scalars")
DEFAULT_EVERY_S = 0.01
COMPRESSIONS = ("zstd", "lz4", "none")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return (isinstance(v, int | float)) and not isinstance(v, bool) and math.isfinite(v)


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class _CommonOptions:
    streams: tuple[str, ...] = STREAMS
    every_steps: int | None = None
    every_s: float | None = None
    t_start_s: float = 0.0
    t_end_s: float | None = None
    contact_min_force_N: float = 0.0
    contact_top_fraction: float = 1.0
    roi_lo_m: tuple[float, ...] | None = None
    roi_hi_m: tuple[float, ...] | None = None
    path: str | None = None

    def __post_init__(self) -> None:
        streams = self.streams
        if isinstance(streams, str):
            streams = (streams,)
        try:
            streams = tuple(streams)
        except TypeError:
            raise ValueError(f"streams must be a list of {list(STREAMS)}, got {self.streams!r}") from None
        bad = [s for s in streams if s not in STREAMS]
        if not streams or bad or len(set(streams)) != len(streams):
            raise ValueError(
                f"streams must be a non-empty list of distinct names from {list(STREAMS)}, "
                f"got {self.streams!r}"
            )
        _set(self, "streams", tuple(s for s in STREAMS if s in streams))  # canonical order

        if self.every_steps is not None and self.every_s is not None:
            raise ValueError(
                f"give every_steps or every_s, not both (got every_steps={self.every_steps!r}, "
                f"every_s={self.every_s!r})"
            )
        if self.every_steps is not None and not (_is_int(self.every_steps) and self.every_steps >= 1):
            raise ValueError(f"every_steps must be an integer >= 1, got {self.every_steps!r}")
        if self.every_steps is None:
            if self.every_s is None:
                _set(self, "every_s", DEFAULT_EVERY_S)
            elif not (_is_real(self.every_s) and self.every_s > 0):
                raise ValueError(f"every_s must be a finite number of seconds > 0, got {self.every_s!r}")
            _set(self, "every_s", float(self.every_s))

        if not (_is_real(self.t_start_s) and self.t_start_s >= 0):
            raise ValueError(f"t_start_s must be a finite number of seconds >= 0, got {self.t_start_s!r}")
        _set(self, "t_start_s", float(self.t_start_s))
        if self.t_end_s is not None:
            if not (_is_real(self.t_end_s) and self.t_end_s >= self.t_start_s):
                raise ValueError(
                    f"t_end_s must be a finite number of seconds >= t_start_s ({self.t_start_s}), "
                    f"got {self.t_end_s!r}"
                )
            _set(self, "t_end_s", float(self.t_end_s))

        if not (_is_real(self.contact_min_force_N) and self.contact_min_force_N >= 0):
            raise ValueError(
                f"contact_min_force_N must be a finite force >= 0 [N], got {self.contact_min_force_N!r}"
            )
        _set(self, "contact_min_force_N", float(self.contact_min_force_N))
        f = self.contact_top_fraction
        if not (_is_real(f) and 0 < f <= 1):
            raise ValueError(f"contact_top_fraction must be in (0, 1], got {f!r}")
        _set(self, "contact_top_fraction", float(f))

        lo, hi = self.roi_lo_m, self.roi_hi_m
        if (lo is None) != (hi is None):
            raise ValueError(f"give both roi_lo_m and roi_hi_m or neither, got {lo!r} and {hi!r}")
        if lo is not None:
            try:
                lo_t, hi_t = tuple(lo), tuple(hi)
            except TypeError:
                raise ValueError(
                    f"roi_lo_m/roi_hi_m must be lists of 2 or 3 numbers, got {lo!r}, {hi!r}"
                ) from None
            if (
                len(lo_t) not in (2, 3)
                or len(lo_t) != len(hi_t)
                or not all(_is_real(v) for v in lo_t + hi_t)
                or not all(a < b for a, b in zip(lo_t, hi_t, strict=True))
            ):
                raise ValueError(
                    "roi_lo_m and roi_hi_m must be 2 or 3 finite numbers each [m], with lo < hi on every "
                    f"axis, got {lo!r} and {hi!r}"
                )
            _set(self, "roi_lo_m", tuple(float(v) for v in lo_t))
            _set(self, "roi_hi_m", tuple(float(v) for v in hi_t))

        if self.path is not None:
            import os

            if not isinstance(self.path, str | os.PathLike) or str(self.path) == "":
                raise ValueError(f"path must be a file path (string), got {self.path!r}")
            _set(self, "path", os.fspath(self.path))

    @property
    def thinning(self) -> bool:
        """Whether any contact or particle thinning is configured."""
        return self.contact_min_force_N > 0 or self.contact_top_fraction < 1 or self.roi_lo_m is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists for tuples), as stored in the recording's metadata."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_config(cls, cfg: Any) -> _CommonOptions:
        """Build from any object (e.g. the config's recorder dataclass) with attributes of these
        names; attributes it lacks take the defaults. ``every_steps`` wins over ``every_s``."""
        kw = {f.name: getattr(cfg, f.name) for f in fields(cls) if hasattr(cfg, f.name)}
        if kw.get("every_steps") is not None:
            kw["every_s"] = None
        return cls(**kw)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "output") -> _CommonOptions:
        """Build from a TOML table; errors say ``where.key: problem``."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - names)
        if unknown:
            raise ValueError(f"{where}.{unknown[0]}: unknown key (allowed: {', '.join(sorted(names))})")
        try:
            return cls(**dict(table))
        except ValueError as e:
            msg = str(e)
            key, _, rest = msg.partition(" ")
            if key in names:
                raise ValueError(f"{where}.{key}: {rest}") from None
            raise ValueError(f"{where}: {msg}") from None


@dataclass(frozen=True)
class McapOptions(_CommonOptions):
    """Options of the MCAP recorder (``[output.mcap]``)."""

    compression: str = "zstd"
    chunk_size_bytes: int = 1 << 20
    foxglove: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {list(COMPRESSIONS)}, got {self.compression!r}")
        if not (_is_int(self.chunk_size_bytes) and 1024 <= self.chunk_size_bytes <= 1 << 30):
            raise ValueError(
                f"chunk_size_bytes must be an integer between 1024 and {1 << 30}, "
                f"got {self.chunk_size_bytes!r}"
            )
        if not isinstance(self.foxglove, bool):
            raise ValueError(f"foxglove must be true or false, got {self.foxglove!r}")


DEFAULT_VIEWER_PORT = 9876  # rerun's own default
VIEWER_URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")


@dataclass(frozen=True)
class RerunOptions(_CommonOptions):
    """Options of the rerun recorder (``[output.rerun]``)."""

    spawn: bool = False
    connect: str | None = None
    viewer_port: int = DEFAULT_VIEWER_PORT

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.spawn, bool):
            raise ValueError(f"spawn must be true or false, got {self.spawn!r}")
        if self.connect is not None:
            from urllib.parse import urlsplit

            u = urlsplit(self.connect) if isinstance(self.connect, str) else None
            try:
                ok = u is not None and u.scheme in VIEWER_URL_SCHEMES and bool(u.hostname) and u.port is not None
            except ValueError:  # port not a number or out of range
                ok = False
            if not ok:
                raise ValueError(
                    f"connect must be a rerun gRPC URL like rerun+http://127.0.0.1:9876/proxy "
                    f"(scheme {' / '.join(VIEWER_URL_SCHEMES)}, host and port), got {self.connect!r}"
                )
            if self.spawn:
                raise ValueError(f"give spawn or connect, not both (got connect={self.connect!r})")
        if not (_is_int(self.viewer_port) and 1 <= self.viewer_port <= 65535):
            raise ValueError(f"viewer_port must be an integer in 1..65535, got {self.viewer_port!r}")

    @property
    def live(self) -> bool:
        """Whether frames also go to a viewer (spawned or connected to)."""
        return self.spawn or self.connect is not None
