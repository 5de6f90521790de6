"""Sweep files: a base scene, the parameters to vary and the repeats per point, validated once.

A sweep file is TOML (paths relative to the file)::

    name = "ci_sweep"                  # [the file's stem]; names the default output dir
    base = "../hopper2d_ci.toml"       # the scene every point starts from (required)
    repeats = 3                        # one of repeats [1] | seeds: repeat k runs with
    # seeds = [7, 8, 9]                #   scene.seed = base seed + k, or the listed seeds

    [set]                              # fixed overrides for every point (key path = value)
    "run.discharge_max_s" = 0.3

    # exactly one of [grid] | [[points]] | [random]:
    [grid]                             # the Cartesian product of the axes, first key slowest
    "geometry.aperture_m" = [0.016, 0.02]               # a list, or a range:
    "material.friction" = { start = 0.1, stop = 0.9, num = 5 }   # num values, both ends in
    # "particles.count" = { start = 100, stop = 400, step = 100 } # stop included if reached

    # [[points]]                       # explicit points, one table each
    # "material.friction" = 0.3

    # [random]                         # n points drawn with numpy's default_rng(seed)
    # n = 20
    # seed = 1
    # [random.params]
    # "material.friction" = { low = 0.1, high = 0.9 }             # uniform
    # "geometry.aperture_m" = { low = 0.01, high = 0.05, log = true }  # log-uniform
    # "contact.damping_ratio" = { choices = [0.05, 0.1, 0.3] }

    [link]                             # parameters that follow a swept one: target =
    "contact.wall.friction" = "material.friction"        # offset + scale * source
    # "geometry.width_m" = { from = "geometry.aperture_m", scale = 8.0, offset = 0.0 }

Parameter names are the scene's key paths (``warpdem run --set`` syntax; quoted dotted keys or
nested tables both work). ``scene.seed`` belongs to ``repeats``/``seeds`` and ``output.dir`` to
the sweep (each run gets ``OUT/runs/<point>``), so neither may be swept or set. Every point's
overrides are validated against the base scene with the scene validator (``config_from_dict``)
before anything runs: an unknown key path, a bad value, an empty range or an unknown top-level
key is refused with :class:`SweepError`, naming the sweep file, the key path and what is allowed.

Point names (the run directories) are ``p<index>-s<seed>``: ``index`` counts parameter points
in sweep order, ``seed`` is the scene seed of the repeat.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warpdem.config import Config, ConfigError, config_from_dict

__all__ = ["SweepError", "Point", "Sweep", "load_sweep", "toml_literal"]

TOP_KEYS = ("name", "base", "repeats", "seeds", "set", "grid", "points", "random", "link")
MODES = ("grid", "points", "random")
#: keys the sweep owns: never swept, set or linked
RESERVED = {"scene.seed": "use repeats or seeds", "output.dir": "the sweep sets each run's directory"}
_RANGE_KEYS = {"start", "stop", "num", "step"}
_RANDOM_KEYS = {"low", "high", "log", "choices"}


class SweepError(ConfigError):
    """A sweep file is invalid (message: the file, the key path, the value, what is allowed)."""


@dataclass(frozen=True)
class Point:
    """One run of the sweep: a parameter point and a repeat."""

    index: int
    """Parameter point index (0-based, sweep order)."""
    repeat: int
    """Repeat number (0-based)."""
    seed: int
    """``scene.seed`` of this run."""
    params: dict[str, Any]
    """Swept and linked values by key path (no fixed ``[set]`` values)."""
    overrides: tuple[str, ...]
    """Every ``key=value`` override of this run against the base scene ([set], params, seed)."""

    @property
    def name(self) -> str:
        """The run directory name, ``p<index>-s<seed>``."""
        return f"p{self.index:04d}-s{self.seed}"

    @property
    def digest(self) -> str:
        """A short hash of the overrides: a finished run only counts for the same overrides."""
        return hashlib.sha1("\n".join(self.overrides).encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "index": self.index,
            "repeat": self.repeat,
            "seed": self.seed,
            "params": self.params,
            "overrides": list(self.overrides),
            "digest": self.digest,
        }


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scene and every run (``points``, repeat-major within a point)."""

    source: Path
    name: str
    base: Path
    mode: str
    parameters: tuple[str, ...]
    """Swept key paths, then linked ones, in file order (the table's parameter columns)."""
    fixed: dict[str, Any]
    seeds: tuple[int, ...]
    points: tuple[Point, ...]
    base_config: Config = field(repr=False)

    @property
    def point_count(self) -> int:
        """Number of parameter points (runs = point_count * len(seeds))."""
        return len({p.index for p in self.points})

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": str(self.source),
            "name": self.name,
            "base": str(self.base),
            "mode": self.mode,
            "parameters": list(self.parameters),
            "fixed": self.fixed,
            "seeds": list(self.seeds),
            "points": [p.to_dict() for p in self.points],
        }


# ------------------------------------------------------------------ values
def toml_literal(v: Any) -> str:
    """A Python value as a TOML literal for ``key=value`` overrides (floats exact: ``repr``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_string(str(k))} = {toml_literal(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML literal for {type(v).__name__}")


def _toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for c in text:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _tidy(v: float) -> float:
    """Round to 12 significant digits (0.30000000000000004 -> 0.3) for floats made by arithmetic."""
    return float(f"{v:.12g}")


def _flatten(table: Mapping[str, Any], *, leaf=lambda v: not isinstance(v, Mapping), prefix: str = "") -> dict:
    """Nested tables -> dotted key paths; ``leaf(value)`` says where to stop."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if leaf(v):
            out[path] = v
        else:
            out.update(_flatten(v, leaf=leaf, prefix=path))
    return out


# ------------------------------------------------------------------ parsing
class _Ctx:
    def __init__(self, source: Path) -> None:
        self.source = str(source)

    def err(self, key: str, problem: str, *, value: Any = ..., allowed: str = "") -> SweepError:
        kw: dict[str, Any] = {"source": self.source, "key": key, "allowed": allowed}
        if value is not ...:
            kw["value"] = value
        return SweepError(problem, **kw)


def _range_values(ctx: _Ctx, key: str, spec: Mapping[str, Any]) -> list[Any]:
    extra = set(spec) - _RANGE_KEYS
    if extra:
        raise ctx.err(
            f"{key}.{sorted(extra)[0]}", "unknown key in a range", allowed="start, stop and one of num | step"
        )
    for k in ("start", "stop"):
        if k not in spec:
            raise ctx.err(f"{key}.{k}", "missing", allowed="start, stop and one of num | step")
        if not isinstance(spec[k], int | float) or isinstance(spec[k], bool):
            raise ctx.err(f"{key}.{k}", "not a number", value=spec[k], allowed="a number")
    if ("num" in spec) == ("step" in spec):
        raise ctx.err(
            key, "give exactly one of num | step", value=dict(spec), allowed="{start, stop, num} | {start, stop, step}"
        )
    a, b = spec["start"], spec["stop"]
    if "num" in spec:
        n = spec["num"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ctx.err(f"{key}.num", "not a count", value=n, allowed="an integer >= 1")
        if n == 0:
            raise ctx.err(f"{key}.num", "empty range", value=n, allowed="an integer >= 1")
        if n == 1:
            return [a]
        return [_tidy(a + (b - a) * i / (n - 1)) for i in range(n)]
    s = spec["step"]
    if not isinstance(s, int | float) or isinstance(s, bool) or s == 0 or not math.isfinite(s):
        raise ctx.err(f"{key}.step", "not a non-zero number", value=s, allowed="a finite number != 0")
    n = math.floor((b - a) / s + 1e-9) + 1
    if n < 1:
        raise ctx.err(
            key, "empty range: step points away from stop", value=dict(spec), allowed="sign(step) = sign(stop - start)"
        )
    if all(isinstance(x, int) for x in (a, b, s)):
        return [a + i * s for i in range(n)]
    return [_tidy(a + i * s) for i in range(n)]


def _is_range(v: Any) -> bool:
    return isinstance(v, Mapping) and bool(set(v) & _RANGE_KEYS)


def _grid(ctx: _Ctx, raw: Any) -> tuple[list[str], list[dict[str, Any]]]:
    if not isinstance(raw, Mapping):
        raise ctx.err("grid", "not a table", value=raw, allowed="[grid] key.path = [values] | {start, stop, num|step}")
    axes = _flatten(raw, leaf=lambda v: not isinstance(v, Mapping) or _is_range(v))
    if not axes:
        raise ctx.err("grid", "empty: no parameter to vary", allowed="[grid] key.path = [values]")
    values: dict[str, list[Any]] = {}
    for key, v in axes.items():
        if isinstance(v, list):
            if not v:
                raise ctx.err(f"grid.{key}", "empty range", value=v, allowed="a non-empty list of values")
            values[key] = v
        elif _is_range(v):
            values[key] = _range_values(ctx, f"grid.{key}", v)
        else:
            raise ctx.err(f"grid.{key}", "not a list or range", value=v, allowed="[values] | {start, stop, num|step}")
    keys = list(values)
    return keys, [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values.values())]


def _points(ctx: _Ctx, raw: Any) -> tuple[list[str], list[dict[str, Any]]]:
    if not isinstance(raw, list) or not all(isinstance(p, Mapping) for p in raw):
        raise ctx.err("points", "not an array of tables", value=raw, allowed="[[points]] blocks of key.path = value")
    if not raw:
        raise ctx.err("points", "empty range: no points", allowed="one or more [[points]] blocks")
    pts = []
    keys: list[str] = []
    for i, p in enumerate(raw):
        flat = _flatten(p)
        if not flat:
            raise ctx.err(f"points[{i}]", "empty point", allowed="key.path = value")
        pts.append(flat)
        keys.extend(k for k in flat if k not in keys)
    return keys, pts


def _random(ctx: _Ctx, raw: Any) -> tuple[list[str], list[dict[str, Any]]]:
    import numpy as np

    if not isinstance(raw, Mapping):
        raise ctx.err("random", "not a table", value=raw, allowed="[random] n, seed, [random.params]")
    extra = set(raw) - {"n", "seed", "params"}
    if extra:
        raise ctx.err(f"random.{sorted(extra)[0]}", "unknown key", allowed="n, seed, params")
    for k in ("n", "seed"):
        v = raw.get(k)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise ctx.err(f"random.{k}", "missing or not an integer >= 0", value=v, allowed="an integer >= 0")
    if raw["n"] == 0:
        raise ctx.err("random.n", "empty range", value=0, allowed="an integer >= 1")
    params = _flatten(raw.get("params", {}), leaf=lambda v: not isinstance(v, Mapping) or bool(set(v) & _RANDOM_KEYS))
    if not params:
        raise ctx.err("random.params", "empty: no parameter to vary", allowed="key.path = {low, high} | {choices}")
    for key, spec in params.items():
        where = f"random.params.{key}"
        if not isinstance(spec, Mapping) or set(spec) - _RANDOM_KEYS:
            raise ctx.err(
                where, "not a distribution", value=spec, allowed="{low, high, log = false} | {choices = [...]}"
            )
        if "choices" in spec:
            if set(spec) != {"choices"} or not isinstance(spec["choices"], list):
                raise ctx.err(where, "choices is a list, alone", value=spec, allowed="{choices = [...]}")
            if not spec["choices"]:
                raise ctx.err(f"{where}.choices", "empty range", value=[], allowed="a non-empty list")
            continue
        lo, hi = spec.get("low"), spec.get("high")
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in (lo, hi)):
            raise ctx.err(where, "low and high must be numbers", value=spec, allowed="{low, high, log = false}")
        if not lo < hi:
            raise ctx.err(where, "empty range: low >= high", value=spec, allowed="low < high")
        if spec.get("log", False) and lo <= 0:
            raise ctx.err(f"{where}.low", "a log-uniform range needs low > 0", value=lo, allowed="low > 0")
    rng = np.random.default_rng(raw["seed"])
    pts = []
    for _ in range(raw["n"]):
        pt: dict[str, Any] = {}
        for key, spec in params.items():
            if "choices" in spec:
                pt[key] = spec["choices"][int(rng.integers(len(spec["choices"])))]
            elif spec.get("log", False):
                pt[key] = _tidy(math.exp(rng.uniform(math.log(spec["low"]), math.log(spec["high"]))))
            else:
                pt[key] = _tidy(float(rng.uniform(spec["low"], spec["high"])))
        pts.append(pt)
    return list(params), pts


def _links(ctx: _Ctx, raw: Any, swept: list[str]) -> dict[str, tuple[str, float, float]]:
    if not isinstance(raw, Mapping):
        raise ctx.err("link", "not a table", value=raw, allowed='[link] target.key = "source.key"')
    flat = _flatten(raw, leaf=lambda v: not isinstance(v, Mapping) or "from" in v)
    out = {}
    for target, spec in flat.items():
        where = f"link.{target}"
        if isinstance(spec, str):
            spec = {"from": spec}
        if not isinstance(spec, Mapping) or set(spec) - {"from", "scale", "offset"}:
            raise ctx.err(where, "not a link", value=spec, allowed='"source.key" | {from, scale = 1, offset = 0}')
        src = spec.get("from")
        if src not in swept:
            raise ctx.err(f"{where}.from", "not a swept parameter", value=src, allowed=", ".join(swept))
        scale, offset = spec.get("scale", 1.0), spec.get("offset", 0.0)
        for k, x in (("scale", scale), ("offset", offset)):
            if not isinstance(x, int | float) or isinstance(x, bool):
                raise ctx.err(f"{where}.{k}", "not a number", value=x, allowed="a number")
        if target in swept:
            raise ctx.err(where, "already a swept parameter", allowed="a key path not in grid/points/random")
        out[target] = (src, float(scale), float(offset))
    return out


def _apply_link(ctx: _Ctx, target: str, link: tuple[str, float, float], value: Any) -> Any:
    src, scale, offset = link
    if scale == 1.0 and offset == 0.0:
        return value
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ctx.err(f"link.{target}", f"scales a non-number from {src}", value=value, allowed="numeric sources")
    return _tidy(offset + scale * value)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file; every point's overrides are checked against the base scene."""
    path = Path(path)
    ctx = _Ctx(path)
    try:
        raw = tomllib.loads(path.read_bytes().decode("utf-8"))
    except OSError as e:
        raise SweepError(f"cannot read the file: {e.strerror or e}", source=str(path)) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise SweepError(f"not valid TOML: {e}", source=str(path)) from None
    for k in raw:
        if k not in TOP_KEYS:
            raise ctx.err(k, "unknown top-level key", allowed=", ".join(TOP_KEYS))
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name or "/" in name:
        raise ctx.err("name", "not a plain name", value=name, allowed="a non-empty string without '/'")
    if not isinstance(raw.get("base"), str):
        raise ctx.err("base", "missing or not a path", value=raw.get("base", ...), allowed="a scene TOML path")
    base = (path.parent / raw["base"]).resolve()
    try:
        base_data = tomllib.loads(base.read_bytes().decode("utf-8"))
    except OSError as e:
        raise ctx.err("base", f"cannot read the base scene: {e.strerror or e}", value=raw["base"]) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ctx.err("base", f"the base scene is not valid TOML: {e}", value=raw["base"]) from None
    base_cfg = config_from_dict(base_data, source=str(base))

    # repeats / seeds
    if "repeats" in raw and "seeds" in raw:
        raise ctx.err("seeds", "given together with repeats", allowed="one of repeats | seeds")
    if "seeds" in raw:
        seeds = raw["seeds"]
        ok = isinstance(seeds, list) and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
        if not ok:
            raise ctx.err("seeds", "not a list of integers >= 0", value=seeds, allowed="[int, ...]")
        if not seeds:
            raise ctx.err("seeds", "empty range", value=seeds, allowed="one or more seeds")
        if len(set(seeds)) != len(seeds):
            raise ctx.err("seeds", "repeated seed", value=seeds, allowed="distinct seeds")
        seeds = tuple(seeds)
    else:
        n = raw.get("repeats", 1)
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ctx.err("repeats", "not a count", value=n, allowed="an integer >= 1")
        if n == 0:
            raise ctx.err("repeats", "empty range", value=n, allowed="an integer >= 1")
        seeds = tuple(base_cfg.scene.seed + k for k in range(n))

    # fixed values
    fixed_raw = raw.get("set", {})
    if not isinstance(fixed_raw, Mapping):
        raise ctx.err("set", "not a table", value=fixed_raw, allowed="[set] key.path = value")
    fixed = _flatten(fixed_raw)

    # the swept parameters
    modes = [m for m in MODES if m in raw]
    if len(modes) != 1:
        raise ctx.err(
            modes[1] if modes else "grid",
            "give exactly one way to choose the points" + (f" (found {', '.join(modes)})" if modes else ""),
            allowed="one of [grid] | [[points]] | [random]",
        )
    mode = modes[0]
    keys, raw_points = {"grid": _grid, "points": _points, "random": _random}[mode](ctx, raw[mode])
    links = _links(ctx, raw.get("link", {}), keys)
    params = keys + list(links)
    for key in params + list(fixed):
        if key in RESERVED:
            section = "set" if key in fixed else ("link" if key in links else mode)
            raise ctx.err(f"{section}.{key}", "reserved for the sweep", allowed=RESERVED[key])
    for key in fixed:
        if key in params:
            raise ctx.err(f"set.{key}", "also a swept or linked parameter", allowed="each key in one place")

    section_of = {k: f"set.{k}" for k in fixed} | {k: f"{mode}.{k}" for k in keys} | {k: f"link.{k}" for k in links}
    points: list[Point] = []
    for index, pt in enumerate(raw_points):
        values = dict(pt)
        for target, link in links.items():
            values[target] = _apply_link(ctx, target, link, pt[link[0]]) if link[0] in pt else None
        values = {k: v for k, v in values.items() if v is not None}
        ov = [f"{k}={toml_literal(v)}" for k, v in (fixed | values).items()]
        for repeat, seed in enumerate(seeds):
            overrides = (*ov, f"scene.seed={seed}")
            try:
                config_from_dict(base_data, source=str(base), overrides=overrides)
            except ConfigError as exc:
                where = section_of.get(exc.key) or next(
                    (section_of[k] for k in section_of if exc.key.startswith(k + ".")), exc.key or mode
                )
                raise SweepError(
                    f"point {index} {values}, seed {seed}: refused by the base scene {base.name}: {exc}",
                    source=str(path),
                    key=where,
                ) from None
            points.append(Point(index=index, repeat=repeat, seed=seed, params=values, overrides=overrides))
    return Sweep(
        source=path.resolve(),
        name=name,
        base=base,
        mode=mode,
        parameters=tuple(params),
        fixed=fixed,
        seeds=seeds,
        points=tuple(points),
        base_config=base_cfg,
    )
