"""Particle sizes and overlap-free initial positions for deposition, and reinjection at the top.

Sizes: :func:`sample_diameters` draws i.i.d. diameters from a :class:`SizeDistribution` with a
numpy Generator; :func:`sample_radii` does it for a scene with the scene seed (stream "radii").

Positions: :func:`layout` builds a loose *jittered shelf lattice* inside a :class:`FillRegion`:
particles, in their (random) sampling order, are laid left to right in rows. Along a row the
centre distance of neighbours is at least ``r_i + r_j + gap``; the row's spare length is spread
over the gaps at random (Dirichlet weights). A row is ``2 max(r) + 2 gap`` tall and each particle
is jittered vertically by up to ``row_height/2 - r - gap/2``, so any two particles of
neighbouring rows are at least ``r_i + r_j + gap`` apart, and walls at least ``r + gap/2``. In 3D
rows are stacked along the depth (y) into layers, and layers along z, with the same rules (on a
periodic depth the wrap-around distance obeys them too). A row's width limits are taken at its
bottom edge, where a wedge hopper is narrowest, so wedge walls are never touched. No overlaps by
construction, for any size ratio (rows adapt to the sizes they hold: a 1:10 mixture packs at a
solid fraction of about 0.45 in 2D instead of the ~0.08 a d_max lattice would give).

Reinjection: :func:`reinject_positions` draws random candidate positions in a band under the
top of the domain and keeps the first one clear of every current particle (brute force against
the particles near the band, which is few).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from warpdem.config import Config, SizeDistribution

if TYPE_CHECKING:
    from warpdem.hopper import HopperGeometry

__all__ = [
    "FillError",
    "FillRegion",
    "make_rng",
    "sample_diameters",
    "sample_radii",
    "layout",
    "fill_positions",
    "initial_particles",
    "reinject_positions",
]


class FillError(ValueError):
    """The particles do not fit in the fill region (or the region is too narrow for them)."""


def make_rng(seed: int, stream: str) -> np.random.Generator:
    """A Generator for one named random stream of a scene (independent streams, same seed)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(stream.encode())]))


def sample_diameters(size: SizeDistribution, n: int, rng: np.random.Generator, *, dim: int) -> np.ndarray:
    """``n`` i.i.d. diameters [m], shape (n,), float64, number-weighted from ``size``."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if size.kind == "monodisperse":
        return np.full(n, size.d_min_m)
    if size.kind == "uniform":
        return rng.uniform(size.d_min_m, size.d_max_m, n)
    if size.kind == "discrete":
        p = np.asarray(size.number_fractions(dim), dtype=np.float64)
        idx = rng.choice(len(p), size=n, p=p / p.sum())
        return np.asarray(size.diameters_m, dtype=np.float64)[idx]
    if size.kind == "lognormal":
        assert size.median_m is not None and size.sigma is not None
        mu, s = math.log(size.median_m), size.sigma
        out = np.empty(0)
        while out.size < n:  # rejection from the untruncated law (acceptance >= 1e-3, see config)
            m = max(64, 2 * (n - out.size))
            d = np.exp(rng.normal(mu, s, m))
            d = d[(d >= size.d_min_m) & (d <= size.d_max_m)]
            out = np.concatenate([out, d])
        return out[:n]
    raise ValueError(f"unknown size distribution kind {size.kind!r}")


def sample_radii(cfg: Config, n: int | None = None) -> np.ndarray:
    """Radii [m], shape (n,), float64 for the scene (``n`` defaults to ``cfg.particle_count``),
    from the scene seed: the same config always gives the same radii."""
    n = cfg.particle_count if n is None else n
    return 0.5 * sample_diameters(cfg.particles.size, n, make_rng(cfg.scene.seed, "radii"), dim=cfg.dim)


@dataclass(frozen=True)
class FillRegion:
    """Where initial particle centres may go, and the rules that keep them off the walls.

    2D: x in [x_lo_m, x_hi_m] between the side walls, above ``floor_m`` (the orifice plane),
    below ``top_m``; a wedge hopper narrows it to ``|x - center_x_m| <= aperture_m/2 + y tan(a)``.
    3D: also y in [y_lo_m, y_hi_m] (the depth; periodic or walled). All lengths [m]. ``gap_m`` is
    the clearance kept between particles (and, halved, to walls). ``target_height_m`` is the
    expected settled bed height above the orifice plane."""

    dim: int
    x_lo_m: float
    x_hi_m: float
    floor_m: float
    top_m: float
    gap_m: float
    d_max_m: float
    target_height_m: float
    y_lo_m: float | None = None
    y_hi_m: float | None = None
    depth_periodic: bool = False
    center_x_m: float = 0.0
    aperture_m: float = 0.0
    wedge_half_angle_rad: float | None = None

    @property
    def vertical_axis(self) -> int:
        return self.dim - 1

    def x_limits(self, y_bottom: float, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Allowed x range [m] of centres of radii ``r`` (array) anywhere at heights >= ``y_bottom``:
        clearance ``r + gap`` from the side walls (and from the wedge walls' lines)."""
        r = np.asarray(r, dtype=np.float64)
        g = self.gap_m
        lo = self.x_lo_m + r + g
        hi = self.x_hi_m - r - g
        if self.wedge_half_angle_rad is not None:
            t, c = math.tan(self.wedge_half_angle_rad), math.cos(self.wedge_half_angle_rad)
            half = 0.5 * self.aperture_m + max(0.0, y_bottom - self.floor_m) * t
            lo = np.maximum(lo, self.center_x_m - half + (r + g) / c)
            hi = np.minimum(hi, self.center_x_m + half - (r + g) / c)
        return lo, hi


def _place_row(
    r: np.ndarray, lo: np.ndarray, hi: np.ndarray, gap: float, rng: np.random.Generator
) -> tuple[int, np.ndarray]:
    """Greedy row: how many of ``r`` (in order) fit between their limits, and their x [m]."""
    m = r.shape[0]
    adv = np.zeros(m)
    adv[1:] = r[:-1] + r[1:] + gap
    s = np.cumsum(adv)
    x = s + np.maximum.accumulate(lo - s)  # x_k >= lo_k and x_k - x_{k-1} >= adv_k
    bad = x > hi
    k = int(np.argmax(bad)) if bad.any() else m
    if k == 0:
        return 0, x[:0]
    x = x[:k]
    slack = float(np.min(hi[:k] - x))
    x = x + slack * np.cumsum(rng.dirichlet(np.ones(k + 1))[:k])  # spread the spare length
    return k, x


def layout(region: FillRegion, radii: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Overlap-free positions [m], shape (n, dim), float64, for ``radii`` in ``region`` (module
    doc). Raises :class:`FillError` if they do not fit below ``region.top_m``."""
    radii = np.asarray(radii, dtype=np.float64)
    if radii.ndim != 1 or radii.size == 0 or not np.all(radii > 0):
        raise ValueError("radii must be a non-empty 1D array of positive numbers")
    if region.dim == 2:
        return _layout_2d(region, radii, rng)
    return _layout_3d(region, radii, rng)


def _cap(region: FillRegion, radii: np.ndarray) -> int:
    return int((region.x_hi_m - region.x_lo_m) / (2.0 * float(radii.min()) + region.gap_m)) + 2


def _layout_2d(region: FillRegion, radii: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n, g = radii.shape[0], region.gap_m
    pos = np.empty((n, 2))
    cap = _cap(region, radii)
    step = 0.25 * (2.0 * float(radii.min()) + g)
    i, yb = 0, region.floor_m
    while i < n:
        r = radii[i : i + cap]
        lo, hi = region.x_limits(yb, r)
        k, x = _place_row(r, lo, hi, g, rng)
        if k == 0:  # too narrow here (wedge bottom): try a little higher
            yb += step
            if yb > region.top_m:
                raise FillError("the fill region is too narrow for the particles")
            continue
        rr = r[:k]
        h = 2.0 * float(rr.max()) + 2.0 * g
        pos[i : i + k, 0] = x
        pos[i : i + k, 1] = yb + 0.5 * h + (0.5 * h - rr - 0.5 * g) * rng.uniform(-1.0, 1.0, k)
        if float(np.max(pos[i : i + k, 1] + rr)) + g > region.top_m:
            raise FillError(f"{n} particles do not fit below y = {region.top_m:.6g} m ({i} placed)")
        yb += h
        i += k
    return pos


def _layout_3d(region: FillRegion, radii: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    assert region.y_lo_m is not None and region.y_hi_m is not None
    n, g = radii.shape[0], region.gap_m
    pos = np.empty((n, 3))
    cap = _cap(region, radii)
    i, zb = 0, region.floor_m
    while i < n:
        rows: list[tuple[int, int, np.ndarray, float, float]] = []
        j, yb = i, region.y_lo_m
        while j < n:
            r = radii[j : j + cap]
            lo, hi = region.x_limits(zb, r)
            k, x = _place_row(r, lo, hi, g, rng)
            if k == 0:
                raise FillError("the fill region is too narrow for the particles")
            h = 2.0 * float(r[:k].max()) + 2.0 * g
            if yb + h > region.y_hi_m:
                break
            rows.append((j, k, x, h, yb))
            yb += h
            j += k
        if not rows:
            raise FillError("the depth is too small for the particles")
        shifts = (region.y_hi_m - yb) * np.cumsum(rng.dirichlet(np.ones(len(rows) + 1))[: len(rows)])
        hz = max(row[3] for row in rows)
        for (j0, k, x, h, yb0), s in zip(rows, shifts, strict=True):
            rr = radii[j0 : j0 + k]
            pos[j0 : j0 + k, 0] = x
            pos[j0 : j0 + k, 1] = yb0 + s + 0.5 * h + (0.5 * h - rr - 0.5 * g) * rng.uniform(-1.0, 1.0, k)
            pos[j0 : j0 + k, 2] = zb + 0.5 * hz + (0.5 * hz - rr - 0.5 * g) * rng.uniform(-1.0, 1.0, k)
        if float(np.max(pos[i:j, 2] + radii[i:j])) + g > region.top_m:
            raise FillError(f"{n} particles do not fit below z = {region.top_m:.6g} m ({i} placed)")
        zb += hz
        i = j
    return pos


def fill_positions(geom: HopperGeometry, radii: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Initial overlap-free positions [m], shape (n, dim), in the hopper's fill region."""
    return layout(geom.fill, radii, rng)


def initial_particles(cfg: Config, geom: HopperGeometry) -> tuple[np.ndarray, np.ndarray]:
    """``(positions (n, dim) [m], radii (n,) [m])`` for the scene, deterministic by scene seed."""
    radii = sample_radii(cfg)
    return fill_positions(geom, radii, make_rng(cfg.scene.seed, "fill")), radii


def reinject_positions(
    geom: HopperGeometry,
    radii_new: np.ndarray,
    positions: np.ndarray,
    radii: np.ndarray,
    rng: np.random.Generator,
    *,
    band: tuple[float, float] | None = None,
    attempts: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] at the top for particles of radii ``radii_new`` (m,) that clear the current
    particles (``positions`` (n, dim) [m], ``radii`` (n,) [m]), each other and the walls by the
    fill gap. ``band``: (low, high) vertical range [m] for the new particles; default the 3 d_max
    below ``top - d_max/2``. Returns ``(pos (m, dim), placed (m,) bool)``; a particle that found
    no free spot in ``attempts`` random tries has ``placed = False`` and NaN position (retry later)."""
    reg = geom.fill
    dim, ax, g = reg.dim, reg.dim - 1, reg.gap_m
    radii_new = np.asarray(radii_new, dtype=np.float64).reshape(-1)
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, dim)
    rad = np.asarray(radii, dtype=np.float64).reshape(-1)
    if band is None:
        hi_b = reg.top_m - 0.5 * reg.d_max_m
        band = (max(reg.floor_m, hi_b - 3.0 * reg.d_max_m), hi_b)
    b_lo, b_hi = float(band[0]), float(band[1])
    m = radii_new.shape[0]
    out = np.full((m, dim), np.nan)
    placed = np.zeros(m, dtype=bool)
    if m == 0:
        return out, placed
    reach = float(radii_new.max()) + (float(rad.max()) if rad.size else 0.0) + g
    near = (pos[:, ax] >= b_lo - reach) & (pos[:, ax] <= b_hi + reach) if rad.size else np.zeros(0, bool)
    other_p, other_r = [pos[near]], [rad[near]]
    period = None
    if dim == 3 and reg.depth_periodic:
        assert reg.y_lo_m is not None and reg.y_hi_m is not None
        period = reg.y_hi_m - reg.y_lo_m
    for k, r in enumerate(radii_new):
        v_lo, v_hi = b_lo + r + g, b_hi - r - g
        xl, xh = reg.x_limits(b_lo, np.array([r]))
        if v_hi < v_lo or xh[0] < xl[0]:
            continue
        cand = np.empty((attempts, dim))
        cand[:, 0] = rng.uniform(xl[0], xh[0], attempts)
        cand[:, ax] = rng.uniform(v_lo, v_hi, attempts)
        if dim == 3:
            assert reg.y_lo_m is not None and reg.y_hi_m is not None
            if period is not None:
                cand[:, 1] = rng.uniform(reg.y_lo_m, reg.y_hi_m, attempts)
            else:
                cand[:, 1] = rng.uniform(reg.y_lo_m + r + g, reg.y_hi_m - r - g, attempts)
        p_all, r_all = np.concatenate(other_p), np.concatenate(other_r)
        if p_all.shape[0]:
            d = cand[:, None, :] - p_all[None, :, :]
            if period is not None:
                d[..., 1] -= period * np.round(d[..., 1] / period)
            ok = np.all(np.einsum("ijk,ijk->ij", d, d) >= (r + r_all[None, :] + g) ** 2, axis=1)
        else:
            ok = np.ones(attempts, dtype=bool)
        if ok.any():
            c = cand[int(np.argmax(ok))]
            out[k] = c
            placed[k] = True
            other_p.append(c[None, :])
            other_r.append(np.array([r]))
    return out, placed
